"""`iaes export`: a run's champions as JSON and as a standalone Webots controller, checked
against the simulator's own sensors, recognition and network."""
from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import types
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from iaes_jax.algos import configure, iaes
from iaes_jax.arena.placement import random_free_pose
from iaes_jax.arena.sensors import ir_distances, irradiance, lookup, sense
from iaes_jax.batch import run_inputs, run_static
from iaes_jax.cli import main
from iaes_jax.controller import NetSpec, act
from iaes_jax.export import (EXPORT_FILE, FORMAT, ExportError, champions, export_document, export_json,
                             export_webots, flatten_state)
from iaes_jax.schedule import constant_schedule


pytestmark = pytest.mark.slow  # every test reads a learned run (module fixtures of lifelong runs)

G, T = 40, 5


@partial(jax.jit, static_argnames=("static",))
def _final(keys, params, schedule, static):
    from iaes_jax.lifelong import lifelong_run

    one = partial(lifelong_run, schedule=schedule, static=static)
    (pose, state), _ = jax.vmap(one)(keys, params)
    return pose, state


def _learned(name, overrides, epuck):
    """A real final state: ``(run dict, family, flat state, jax state of run 0)``."""
    config = configure(name, overrides)
    static = run_static([config], epuck.spec, T)
    keys, params = run_inputs([config] * 2, [0, 0], seed=3)  # two copies, as replay does
    pose, state = _final(keys, params, constant_schedule(epuck.spec, "pt-oa", G), static)
    run = {"id": 7, "entry": name, "algorithm": config.name, "point": dict(overrides), "replicate": 0, "config": 0,
           "params": config.params, "capacities": dict(config.capacities), "group": 0, "chunk": 0}
    return run, config.family, flatten_state(pose, state, index=0), jax.tree.map(lambda x: x[0], state)


@pytest.fixture(scope="module")
def hof(epuck):
    return _learned("iaes-hof", {"epsilon": 0.2, "max_regions": 8, "hof_capacity": 4, "hof_size": 4}, epuck)


@pytest.fixture(scope="module")
def one_plus_one(epuck):
    return _learned("one-plus-one", {}, epuck)


def _import(path):
    spec = importlib.util.spec_from_file_location(f"exported_{abs(hash(str(path)))}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _poses(epuck, n=8):
    """Collision-free random poses and a few close to walls and boxes (intermediate IR values)."""
    keys = jax.random.split(jax.random.key(42), n)
    poses = [np.asarray(random_free_pose(k, epuck.quiet, epuck.static)) for k in keys]
    poses += [np.array(p, np.float32) for p in ((0.09, 0.75, np.pi), (0.085, 0.3, np.pi + 0.4), (1.41, 0.6, 0.0),
                                                 (0.75, 1.42, 0.5 * np.pi), (0.2711, 0.44, 0.5 * np.pi),
                                                 (0.7688, 0.455, 0.5 * np.pi - 0.3), (0.3, 1.1, -2.0))]
    return poses


def _net(epuck):
    return NetSpec(n_in=epuck.static.n_inputs)


def _raw_readings(pose, epuck):
    """What the Webots devices return at ``pose``: the lookup tables' raw values, noise-free."""
    params, static = epuck.quiet, epuck.static
    ir_raw, _ = lookup(ir_distances(jnp.asarray(pose), params, static), static.ir_table)
    light_raw, _ = lookup(irradiance(jnp.asarray(pose), params, static), static.light_table)
    return np.asarray(ir_raw, np.float64), float(light_raw)


def test_flatten_state_names_every_leaf(hof, one_plus_one):
    _, _, flat, _ = hof
    assert set(flat) == {"pose"} | {f"regions.{f}" for f in iaes.Regions._fields}
    assert flat["pose"].shape == (3,) and flat["regions.genome"].shape == (8, 4, 42)
    _, _, flat1, _ = one_plus_one
    assert set(flat1) == {"pose", "champion", "champion_fitness", "mutant", "sigma", "reeval"}
    assert flat1["champion"].shape == (42,)


def test_champions_match_the_archive(hof):
    run, family, flat, _ = hof
    found = champions(family, flat)
    active = np.flatnonzero(flat["regions.active"])
    assert len(active) >= 2  # epsilon 0.2 over 40 generations: several regions to choose from
    assert [c["region"] for c in found] == active.tolist()
    for c in found:
        k = c["region"]
        champ = int(flat["regions.champ"][k])
        assert c["champion"]["slot"] == champ
        assert np.array_equal(np.float32(c["champion"]["genome"]), flat["regions.genome"][k, champ])
        assert np.array_equal(np.float32(c["paratope"]), flat["regions.paratope"][k])
        assert c["visits"] == int(flat["regions.visits"][k])
        others = [h for h in np.flatnonzero(flat["regions.valid"][k]) if h != champ]
        assert [a["slot"] for a in c["hall_of_fame"]] == others
        for a in [c["champion"], *c["hall_of_fame"]]:
            h, n = a["slot"], a["evaluations"]
            assert a["concentration"] == float(flat["regions.concentration"][k, h])
            assert a["resource"] == float(flat["regions.resource"][k, h])
            assert a["joined"] == int(flat["regions.joined"][k, h]) <= c["visits"]
            window = flat["regions.champion_window"][k, h]
            assert a["champion_window_mean"] == (pytest.approx(window[len(window) - n:].mean()) if n else None)
    assert sum(1 + len(c["hall_of_fame"]) for c in found) > len(found)  # iAES-HoF keeps more than champions


def test_json_round_trips(hof, epuck, tmp_path):
    run, family, flat, _ = hof
    out = export_json(run, family, flat, epuck.spec, tmp_path / "run7.json", store="results/x")
    document = json.loads(out.read_text())
    assert document == json.loads(json.dumps(export_document(run, family, flat, epuck.spec, "results/x")))
    assert document["format"] == FORMAT
    assert document["run"]["id"] == 7 and document["run"]["store"] == "results/x"
    assert document["run"]["algorithm"] == "iaes-hof" and document["run"]["family"] == "iaes"
    assert document["run"]["params"]["epsilon"] == 0.2 and document["run"]["replicate"] == 0
    assert document["arena"]["name"] == "webots_epuck"
    assert document["sensors"]["ir"]["devices"] == ["ps6", "ps0", "ps1"]
    assert document["sensors"]["light"]["device"] == "ls0" and document["sensors"]["light"]["normalise_invert"]
    assert document["network"]["genome_layout"] == [{"name": "W1", "offset": 0, "shape": [4, 7]},
                                                   {"name": "W2", "offset": 28, "shape": [7, 2]}]
    assert document["champions"] == champions(family, flat)
    with pytest.raises(ExportError, match="exists; choose another path or pass --force"):
        export_json(run, family, flat, epuck.spec, out)
    export_json(run, family, flat, epuck.spec, out, force=True)


def test_one_plus_one_has_one_champion_and_no_paratope(one_plus_one, epuck):
    run, family, flat, _ = one_plus_one
    (entry,) = export_document(run, family, flat, epuck.spec)["champions"]
    assert entry["paratope"] is None and entry["region"] is None and entry["hall_of_fame"] == []
    assert np.array_equal(np.float32(entry["champion"]["genome"]), flat["champion"])


def test_offline_baseline_is_refused(hof, epuck):
    run, _, flat, _ = hof
    with pytest.raises(ExportError, match="offline baseline"):
        export_document({**run, "algorithm": "offline-es"}, "offline_es", flat, epuck.spec)


@pytest.fixture(scope="module")
def webots_dir(hof, epuck, tmp_path_factory):
    run, family, flat, _ = hof
    out = tmp_path_factory.mktemp("controllers") / "iaes_champions"
    path = export_webots(run, family, flat, epuck.spec, out)
    assert path == out / "iaes_champions.py" and (out / EXPORT_FILE).is_file()
    return out


def test_webots_controller_imports_without_webots_or_jax(webots_dir):
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import iaes_champions as c; "
            "p = c.Policy(c.load_export()); print(len(p.genomes), 'jax' in sys.modules, 'controller' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code, str(webots_dir)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    count, has_jax, has_webots = done.stdout.split()
    assert int(count) >= 2 and has_jax == "False" and has_webots == "False"


def test_webots_controller_agrees_with_the_simulator(webots_dir, hof, epuck):
    """Raw readings from the simulator's sensors -> the exported controller's pure functions:
    the same epitope, the nearest region's champion (as ``iaes.champion``) and the same commands."""
    _, _, flat, state = hof
    module = _import(webots_dir / "iaes_champions.py")
    document = module.load_export()
    policy = module.Policy(document)
    regions = [c["region"] for c in document["champions"]]
    zero = jnp.zeros(epuck.static.n_inputs, jnp.float32)
    chosen = set()
    for pose in _poses(epuck):
        ir_raw, light_raw = _raw_readings(pose, epuck)
        simulated = np.asarray(sense(jnp.asarray(pose), zero, epuck.quiet, epuck.static))
        epitope = module.normalise(ir_raw, light_raw, document["sensors"])
        np.testing.assert_allclose(epitope, simulated, atol=1e-5)
        i = policy.choose(epitope)
        distances = np.linalg.norm(flat["regions.paratope"] - simulated[None, :], axis=1)
        distances[~flat["regions.active"]] = np.inf
        assert regions[i] == int(np.argmin(distances))
        genome = np.asarray(iaes.champion(state, jnp.asarray(simulated), None, None))
        assert np.array_equal(np.float32(document["champions"][i]["champion"]["genome"]), genome)
        commands, region, seen = policy.act(ir_raw, light_raw)
        assert region == i and np.allclose(seen, epitope)
        np.testing.assert_allclose(commands, np.asarray(act(jnp.asarray(genome), jnp.asarray(simulated),
                                                            _net(epuck))), atol=1e-5)
        chosen.add(i)
    assert len(chosen) >= 2  # the poses exercise the recognition, not one region only
    assert np.ptp([module.normalise(*_raw_readings(p, epuck), document["sensors"])[3] for p in _poses(epuck)]) > 0.1


class _FakeDevice:
    def __init__(self, robot, name):
        self.robot, self.name, self.period, self.velocity, self.position = robot, name, None, [], None

    def enable(self, period):
        self.period = period

    def getValue(self):
        return self.robot.readings[self.name]

    def setPosition(self, value):
        self.position = value

    def setVelocity(self, value):
        self.velocity.append(value)


class _FakeRobot:
    """Just enough of Webots' ``controller.Robot`` for ``main``: three control steps, then quit."""

    instances: list = []
    readings: dict = {}  # device name -> raw value, for every robot made

    def __init__(self):
        self.devices, self.steps = {}, []
        _FakeRobot.instances.append(self)

    def getBasicTimeStep(self):
        return 30.0

    def getDevice(self, name):
        return self.devices.setdefault(name, _FakeDevice(self, name))

    def step(self, ms):
        self.steps.append(ms)
        return -1 if len(self.steps) > 3 else 0


def test_webots_main_drives_the_wheels(webots_dir, epuck, monkeypatch):
    module = _import(webots_dir / "iaes_champions.py")
    monkeypatch.setitem(sys.modules, "controller", types.SimpleNamespace(Robot=_FakeRobot))
    pose = _poses(epuck)[-3]
    ir_raw, light_raw = _raw_readings(pose, epuck)
    _FakeRobot.instances.clear()
    monkeypatch.setattr(_FakeRobot, "readings", {"ps6": ir_raw[0], "ps0": ir_raw[1], "ps1": ir_raw[2],
                                                 "ls0": light_raw})
    module.main()
    robot = _FakeRobot.instances[0]
    assert robot.steps == [300] * 4  # 0.3 s control period = 10 basic steps of 30 ms
    assert all(robot.devices[n].period == 300 for n in ("ps6", "ps0", "ps1", "ls0"))
    policy = module.Policy(module.load_export())
    commands, _, _ = policy.act(ir_raw, light_raw)
    for side, command in zip(("left wheel motor", "right wheel motor"), commands):
        wheel = robot.devices[side]
        assert wheel.position == float("inf")
        assert wheel.velocity[0] == 0.0 and len(wheel.velocity) == 4
        assert wheel.velocity[1:] == pytest.approx([command * 6.28] * 3)


def test_webots_one_plus_one_always_uses_its_champion(one_plus_one, epuck, tmp_path):
    run, family, flat, _ = one_plus_one
    module = _import(export_webots(run, family, flat, epuck.spec, tmp_path / "one"))
    policy = module.Policy(module.load_export())
    zero = jnp.zeros(epuck.static.n_inputs, jnp.float32)
    for pose in _poses(epuck, 3):
        ir_raw, light_raw = _raw_readings(pose, epuck)
        commands, region, _ = policy.act(ir_raw, light_raw)
        simulated = sense(jnp.asarray(pose), zero, epuck.quiet, epuck.static)
        expected = act(jnp.asarray(flat["champion"]), simulated, _net(epuck))
        assert region == 0
        np.testing.assert_allclose(commands, np.asarray(expected), atol=1e-5)


def test_webots_export_never_replaces_without_force(webots_dir, hof, epuck):
    run, family, flat, _ = hof
    with pytest.raises(ExportError, match="exists"):
        export_webots(run, family, flat, epuck.spec, webots_dir)
    (webots_dir / "stale.txt").write_text("old")
    export_webots(run, family, flat, epuck.spec, webots_dir, force=True)
    assert {p.name for p in webots_dir.iterdir()} == {EXPORT_FILE, "iaes_champions.py"}


# ----------------------------------------------------------------------------
# the command, on a real store (the tiny sweep of conftest)


def test_cli_exports_json_and_webots(reference_store, tmp_path, capsys):
    from iaes_jax.sweep import open_store

    store = open_store(reference_store)
    run_id = next(r["id"] for r in store.runs if r["entry"] == "hof")
    out = tmp_path / "run.json"
    assert main(["export", str(reference_store), str(run_id), "--format", "json", "--out", str(out)]) == 0
    document = json.loads(out.read_text())
    assert document["run"]["id"] == run_id and document["run"]["entry"] == "hof"
    assert document["run"]["store"] == str(reference_store) and document["arena"]["name"] == "webots_epuck"
    state = store.final_state(run_id)
    first = document["champions"][0]
    k = first["region"]
    np.testing.assert_array_equal(np.float32(first["champion"]["genome"]),
                                  state["regions.genome"][k, state["regions.champ"][k]])
    assert len(document["champions"]) == int(state["regions.active"].sum())
    assert f"wrote {out}" in capsys.readouterr().out
    controllers = tmp_path / "controllers" / "hof_run"
    assert main(["export", str(reference_store), str(run_id), "--format", "webots", "--out", str(controllers)]) == 0
    assert (controllers / "hof_run.py").is_file() and (controllers / EXPORT_FILE).is_file()
    assert 'set the e-puck\'s controller to "hof_run"' in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["0", "--format", "csv"], "--format: expected one of json, webots, got 'csv'"),
    (["99"], "no run 99: expected an id in 0..11"),
    (["0", "--exists"], "exists; choose another path or pass --force to replace it"),
])
def test_cli_errors_are_one_line(reference_store, tmp_path, capsys, args, message):
    out = tmp_path / "x.json"
    if "--exists" in args:
        out.write_text("{}")
        args = args[:-1]
    assert main(["export", str(reference_store), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and err.startswith("iaes export: error: ")
    if out.exists():
        assert out.read_text() == "{}"
