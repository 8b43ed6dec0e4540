"""Sweep files, result stores, resume, rerun, devices, chunking and two processes."""
from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from iaes_jax.cli import main
from iaes_jax.lifelong import Record
from iaes_jax.schema import SpecError
from iaes_jax.sweep import StoreError, load_sweep, open_store, parse_sweep
from iaes_jax.sweep.runner import dry_run_report, rerun, run_sweep

from .conftest import TINY

ROOT = Path(__file__).resolve().parents[1]

def tiny(text: str = TINY, **replace) -> str:
    for old, new in replace.items():
        text = text.replace(old, new)
    return text


def write(tmp_path, text, name="sweep.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def error(tmp_path, text) -> str:
    with pytest.raises(SpecError) as info:
        load_sweep(write(tmp_path, text))
    return str(info.value)


# ----------------------------------------------------------------------------
# validation and expansion


def test_shipped_sweeps_validate():
    for path in sorted((ROOT / "sweeps").glob("*.toml")):
        spec = load_sweep(path)
        assert spec.runs, path


def test_thesis_pt_oa_expands_to_the_thesis_design():
    spec = load_sweep(ROOT / "sweeps" / "thesis_pt_oa.toml")
    assert (spec.generations, spec.replicates, spec.task) == (600, 30, "pt-oa")
    assert len(spec.runs) == (4 + 4 + 1) * 30
    assert [c.name for c in spec.configs] == ["iaes"] * 4 + ["iaes-hof"] * 4 + ["one-plus-one"]
    assert [p.get("epsilon") for p in spec.points] == [0.3, 0.45, 0.6, 0.65] * 2 + [None]


def test_grid_expansion_order_and_ids(tmp_path):
    spec = load_sweep(write(tmp_path, tiny()))
    assert [(spec.entries[spec.config_entry[c]].name, spec.points[c]["epsilon"]) for c in range(4)] == [
        ("iaes", 0.3), ("iaes", 0.6), ("hof", 0.3), ("hof", 0.6)]
    runs = spec.runs
    assert [r["id"] for r in runs] == list(range(12))
    assert [(r["config"], r["replicate"]) for r in runs[:4]] == [(0, 0), (0, 1), (0, 2), (1, 0)]
    assert spec.configs[2].params["hof_size"] == 4 and spec.configs[3].params["epsilon"] == 0.6


def test_grid_applies_only_to_entries_that_have_the_key(tmp_path):
    text = tiny() + '\n[[algorithms]]\nname = "base"\nalgorithm = "one-plus-one"\n'
    spec = load_sweep(write(tmp_path, text))
    assert len(spec.configs) == 5 and spec.points[4] == {}


@pytest.mark.parametrize("change, message", [
    ({'seed = 5': 'seed = 5\nsede = 1'}, "sweep.toml: unknown key 'sede': expected one of"),
    ({'algorithm = "iaes"\n': 'algorithm = "iaes"\nparms = {}\n'}, "unknown key 'algorithms[0].parms'"),
    ({'algorithm = "iaes"\n': 'algorithm = "iAES"\n'},
     "sweep.toml: key 'algorithms[0].algorithm': unknown algorithm 'iAES': expected one of"),
    ({'epsilon = [0.3, 0.6]': 'epsilon = []'}, "sweep.toml: key 'grid.epsilon': expected a non-empty list"),
    ({'epsilon = [0.3, 0.6]': 'epsilon = [0.3, 0.6, 0.30]'},
     "sweep.toml: key 'grid.epsilon': expected distinct values, got [0.3, 0.6, 0.3]"),
    ({'epsilon = [0.3, 0.6]': 'epsilon = [0.3, -0.6]'},
     "sweep.toml: key 'grid.epsilon' for algorithms[0] 'iaes': parameter 'epsilon': expected a number > 0"),
    ({'epsilon = [0.3, 0.6]': 'espilon = [0.3]'},
     "sweep.toml: key 'grid.espilon': expected a parameter of at least one algorithm entry"),
    ({'hof_size = 4': 'hof_size = 40'},
     "sweep.toml: key 'algorithms[1].params': parameter 'hof_size': expected an integer <= hof_capacity (8)"),
    ({'generations = 12': 'generations = 0'}, "sweep.toml: key 'generations': expected an integer >= 1, got 0"),
    ({'replicates = 3\n': ''}, "sweep.toml: missing key 'replicates'"),
    ({'task = "pt-oa"': 'task = "pt"'}, "sweep.toml: key 'task': expected one of oa, pt-oa"),
    ({'seed = 5': 'seed = 5\nspeed_source = "gps"'},
     "sweep.toml: key 'speed_source': expected one of commanded, wheels, body, got 'gps'"),
    ({'arena = "webots_epuck"': 'arena = "nowhere"'}, "sweep.toml: key 'arena': expected one of"),
    ({'name = "hof"': 'name = "iaes"'}, "key 'algorithms[1].name': expected a name no other entry has"),
])
def test_validation_errors(tmp_path, change, message):
    assert message in error(tmp_path, tiny(**change))


def test_phases_must_add_up(tmp_path):
    text = tiny() + "\n[[phases]]\ngenerations = 5\n\n[[phases]]\ngenerations = 4\ntask = \"oa\"\n"
    assert ("key 'phases': expected phases whose generations add up to generations (12), got 5 + 4 = 9"
            in error(tmp_path, text))


def test_phase_keys_are_checked(tmp_path):
    text = tiny() + "\n[[phases]]\ngenerations = 12\nlight = \"dim\"\n"
    assert "sweep.toml: phases[0]: key 'light': expected on or off, got 'dim'" in error(tmp_path, text)
    text = tiny() + "\n[[phases]]\ngenerations = 12\nwind = 3\n"
    assert "phases[0]: unknown key 'wind'" in error(tmp_path, text)
    text = tiny() + "\n[[phases]]\ngenerations = 12\nbox_pose = [[1.49, 0.5, 0.0], [0.7, 0.5, 0], [0.3, 0.5, 0]]\n"
    assert "phases[0]: key 'box_pose': expected one [x, y, angle_deg] per box of the arena" in error(tmp_path, text)


def test_errors_come_before_any_compute(tmp_path, capsys):
    bad = write(tmp_path, tiny(**{'epsilon = [0.3, 0.6]': 'epsilon = [0.3, 0]'}))
    assert main(["sweep", str(bad), "--out", str(tmp_path / "store")]) == 2
    assert "key 'grid.epsilon'" in capsys.readouterr().err
    assert not (tmp_path / "store").exists()


def test_dry_run(tmp_path, capsys, measured_rate):
    assert main(["sweep", str(ROOT / "sweeps" / "thesis_pt_oa.toml"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "runs: 270" in out and "compile groups: 2" in out and "estimate" in out and "MiB" in out
    spec = load_sweep(write(tmp_path, tiny()))
    assert "3 chunk(s) of 4 runs" in dry_run_report(spec, 4, 1)
    assert "warning" not in dry_run_report(spec, 4, 1)  # epsilon acts


def test_the_dry_run_counts_groups_kept_whole_as_loaded_not_compiled(tmp_path, monkeypatch, measured_rate):
    from iaes_jax.sweep import runner

    spec = load_sweep(write(tmp_path, tiny()))
    real = runner._group_programs
    monkeypatch.setattr(runner, "_group_programs", lambda spec, group: {**real(spec, group), "stored": None})
    assert "including ~8 s compile per group;" in dry_run_report(spec, 4, 1)
    monkeypatch.setattr(runner, "_group_programs", lambda spec, group: {**real(spec, group), "stored": {}})
    assert "including ~0.5 s per group kept whole in the compile cache (1 of 1);" in dry_run_report(spec, 4, 1)


def test_sweep_files_take_the_switches(tmp_path):
    text = tiny(**{"params = { hof_size = 4 }": 'params = { hof_size = 4, reselect = "window_mean", '
                                                 'degrade_min_window = 3, promoted_concentration = "parent" }'})
    hof = load_sweep(write(tmp_path, text)).configs[-1].params
    assert (hof["reselect"], hof["degrade_min_window"], hof["promoted_concentration"]) == ("window_mean", 3, "parent")
    text = tiny(**{"params = { hof_size = 4 }": "params = { hof_size = 4, degrade_min_window = 3.0 }"})
    assert "parameter 'degrade_min_window': expected an integer >= 2, got 3.0" in error(tmp_path, text)


@pytest.mark.slow
def test_dry_run_warns_of_a_grid_key_that_cannot_act(tmp_path, capsys):
    """An alpha grid for iaes (hof_size 1, select nearest) acts only through region eviction, which
    12 generations cannot reach with 32 slots; reselect cannot act without a Hall of Fame; for the
    HoF entry both act."""
    text = tiny(**{"epsilon = [0.3, 0.6]": 'alpha = [0.1, 0.3, 0.5]\nreselect = ["concentration", "newest"]'})
    assert main(["sweep", str(write(tmp_path, text)), "--dry-run"]) == 0
    warnings = [line for line in capsys.readouterr().out.splitlines() if line.startswith("warning")]
    assert warnings == [
        "warning: entry 'iaes', grid key 'alpha': cannot act (at all 6 grid points): with hof_size = 1 and "
        "select = nearest C is read only by region eviction, and 12 generations create at most 12 regions: all "
        "fit in 32 slots",
        "warning: entry 'iaes', grid key 'reselect': cannot act (at all 6 grid points): hof_size = 1: a "
        "re-selection has no other antibody to choose"]
    text = tiny(**{"epsilon = [0.3, 0.6]": "p_reeval = [0.0, 0.2]\neta = [-0.6, -0.3]",
                   "params = { hof_size = 4 }": "params = { hof_size = 4, use_resource = false }"})
    report = dry_run_report(load_sweep(write(tmp_path, text)), 4, 1).splitlines()
    assert [line for line in report if line.startswith("warning")] == [
        "warning: entry 'iaes', grid key 'eta': cannot act (at 2 of 4 grid points): p_reeval = 0: a champion "
        "window never holds two values: degradation never fires",
        "warning: entry 'hof', grid key 'eta': cannot act (at 2 of 4 grid points): p_reeval = 0: a champion "
        "window never holds two values: degradation never fires"]


# ----------------------------------------------------------------------------
# stores


def test_store_layout_readable_with_numpy_and_json(reference_store):
    manifest = json.loads((reference_store / "manifest.json").read_text())
    assert manifest["format"] == "iaes-store/1" and len(manifest["runs"]) == 12 and len(manifest["chunks"]) == 3
    run = manifest["runs"][7]
    assert run["entry"] == "hof" and run["point"] == {"epsilon": 0.3} and run["params"]["hof_size"] == 4
    assert {"iaes_jax", "jax", "numpy"} <= set(manifest["versions"])
    assert manifest["processes"][0]["sessions"][0]["devices"]
    assert manifest["timings"]["compile_s"] > 0
    with np.load(reference_store / "chunks" / "chunk-00001.npz") as chunk:
        assert list(chunk["run_ids"]) == [4, 5, 6, 7]
        assert chunk["fitness"].shape == (4, 12) and chunk["epitope"].shape == (4, 12, 4)


def test_json_text_indents_objects_and_writes_each_array_item_on_one_line(reference_store):
    from iaes_jax.store import json_text

    value = {"a": 1, "runs": [{"id": 0, "params": {"x": 0.5}}, {"id": 1}], "empty": [], "nested": {"b": [1, None]},
             "by_int": {3: "c"}, "nan": float("nan"), "path": Path("p")}
    assert json_text(value) == (
        '{\n "a": 1,\n "runs": [\n  {"id": 0, "params": {"x": 0.5}},\n  {"id": 1}\n ],\n "empty": [],\n'
        ' "nested": {\n  "b": [\n   1,\n   null\n  ]\n },\n "by_int": {"3": "c"},\n "nan": NaN,\n "path": "p"\n}')
    manifest = json.loads((reference_store / "manifest.json").read_text())
    assert json.loads(json_text(manifest)) == manifest
    assert json_text([]) == "[]" and json_text(2.5) == "2.5"


def test_open_store(reference_store):
    store = open_store(reference_store)
    assert [r["id"] for r in store.runs] == list(range(12))
    assert set(store.records) == set(Record._fields) and store.records["fitness"].shape == (12, 12)
    np.testing.assert_array_equal(store.select(entry="hof", epsilon=0.6), [9, 10, 11])
    import iaes_jax
    assert iaes_jax.open_store(reference_store).records["fitness"].shape == (12, 12)


def test_open_store_errors(tmp_path):
    with pytest.raises(StoreError, match="no such result store"):
        open_store(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(StoreError, match="not a result store"):
        open_store(tmp_path / "empty")


def _same_records(a, b):
    sa, sb = open_store(a), open_store(b)
    assert [r["id"] for r in sa.runs] == [r["id"] for r in sb.runs]
    for key in sa.records:
        assert np.array_equal(sa.records[key], sb.records[key], equal_nan=True), key


def test_resume_after_a_kill_computes_exactly_the_missing_chunks(reference_store, tmp_path):
    root = tmp_path / "killed"
    spec = parse_sweep(TINY, "tiny.toml")
    partial = run_sweep(spec, root, chunk_runs=4, progress=False, stop_after=1)
    assert partial["status"] == "incomplete" and partial["missing_chunks"] == [1, 2]
    with pytest.raises(StoreError, match="incomplete store: 2 of 3 chunks missing"):
        open_store(root)
    (root / "chunks" / ".chunk-00001.npz.tmp-999").write_bytes(b"half a chunk")  # in flight at the kill
    final = run_sweep(spec, root, chunk_runs=4, progress=False)
    sessions = final["processes"][0]["sessions"]
    assert [s["chunks"] for s in sessions] == [[0], [1, 2]]
    assert sessions[1]["state"] == "resume" and final["status"] == "complete"
    assert not list((root / "chunks").glob(".*"))
    _same_records(root, reference_store)


def test_a_store_is_never_overwritten_by_a_different_sweep(reference_store, tmp_path, capsys):
    root = tmp_path / "copy"
    shutil.copytree(reference_store, root)
    other = write(tmp_path, tiny(**{"seed = 5": "seed = 6"}))
    assert main(["sweep", str(other), "--out", str(root), "--no-progress"]) == 2
    assert "holds a different sweep ('tiny'" in capsys.readouterr().err
    _same_records(root, reference_store)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    assert main(["sweep", str(other), "--out", str(foreign), "--no-progress"]) == 2
    assert "exists and is not a result store" in capsys.readouterr().err
    assert main(["sweep", str(other), "--out", str(root), "--force", "--no-progress", "--chunk-runs", "4"]) == 0
    assert open_store(root).manifest["sweep"]["seed"] == 6


@pytest.mark.slow
def test_chunk_size_does_not_change_records(reference_store, tmp_path):
    root = tmp_path / "big-chunks"
    run_sweep(parse_sweep(TINY, "tiny.toml"), root, chunk_runs=100, progress=False)
    assert len(open_store(root).manifest["chunks"]) == 1
    _same_records(root, reference_store)


def test_rerun_reproduces_stored_runs(reference_store, capsys):
    for run_id in (0, 5, 11):
        identical, fields, run = rerun(reference_store, run_id)
        assert identical and all(fields.values()) and run["id"] == run_id
    assert main(["rerun", str(reference_store), "7"]) == 0
    assert f"identical: all {len(Record._fields)} record fields match" in capsys.readouterr().out
    assert main(["rerun", str(reference_store), "12"]) == 2
    assert "no run 12: expected an id in 0..11" in capsys.readouterr().err


def _as_compute_one(reference_store, root: Path) -> Path:
    """A copy of the reference store whose manifest does not say its compute version (compute 1)."""
    shutil.copytree(reference_store, root)
    manifest = json.loads((root / "manifest.json").read_text())
    assert manifest.pop("compute") == 2
    (root / "manifest.json").write_text(json.dumps(manifest))
    return root


def test_another_compute_version_is_said_not_rerun_resumed_or_grown(reference_store, tmp_path, capsys):
    from iaes_jax.store import COMPUTE, ComputeVersionError

    assert COMPUTE == 2 and json.loads((reference_store / "manifest.json").read_text())["compute"] == COMPUTE
    root = _as_compute_one(reference_store, tmp_path / "old")
    assert main(["rerun", str(root), "3"]) == 4  # neither identical (0), different (1) nor an error (2)
    err = capsys.readouterr().err
    assert "made by compute version 1; this iaes-jax computes version 2, whose records differ by design" in err
    assert run_sweep(parse_sweep(TINY, "tiny.toml"), root, chunk_runs=4, progress=False)["status"] == "complete"
    (root / "chunks" / "chunk-00001.sha256").unlink()  # an unfinished chunk: not computed by this version
    with pytest.raises(ComputeVersionError, match="its unfinished chunks cannot be computed by this version"):
        run_sweep(parse_sweep(TINY, "tiny.toml"), root, chunk_runs=4, progress=False)
    grown = TINY.replace("replicates = 3", "replicates = 4")
    assert grown != TINY
    with pytest.raises(StoreError, match="compute: store has version 1, this iaes-jax computes version 2"):
        run_sweep(parse_sweep(grown, "tiny.toml"), _as_compute_one(reference_store, tmp_path / "grow"),
                  chunk_runs=4, progress=False)


@pytest.fixture(scope="module")
def chunk_one(reference_store):
    """The 4 runs of the reference store's chunk 1, as the sweep ran them, and ``lifelong_run`` on
    them as one scan over all G generations: ``(spec, static, keys, params, (carry, records))``."""
    import jax

    from iaes_jax.batch import run_inputs, run_static
    from iaes_jax.lifelong import lifelong_run
    from iaes_jax.sweep.runner import spec_from_manifest

    manifest = open_store(reference_store).manifest
    spec = spec_from_manifest(manifest)
    runs = [manifest["runs"][i] for i in manifest["chunks"][1]["runs"]]
    static = run_static([spec.configs[c] for c in manifest["groups"][runs[0]["group"]]["configs"]], spec.arena,
                        spec.steps)
    keys, params = run_inputs([spec.configs[r["config"]] for r in runs], [r["replicate"] for r in runs], spec.seed)
    schedule = spec.schedule()
    whole = jax.jit(jax.vmap(lambda k, p: lifelong_run(k, p, schedule, static)))(keys, params)
    return spec, static, keys, params, whole


@pytest.mark.slow
def test_blocks_give_the_bits_of_one_scan(chunk_one):
    """Blocks of 5 generations (12 = 5 + 5 + 2: the last block runs 3 generations past G, which
    change nothing) give the records and final state of one scan over the 12 generations."""
    from iaes_jax.batch import execute, flat_state

    spec, static, keys, params, (carry, whole) = chunk_one
    calls = []
    records, final, timings = execute(static, keys, params, spec.schedule(), block=5, on_block=calls.append)
    assert timings["blocks"] == 3 and calls == [0, 5, 10, 12]
    for key, value in whole._asdict().items():
        assert np.array_equal(records[key], np.asarray(value), equal_nan=True), key
    expected = flat_state(carry)
    assert set(final) == set(expected) and {"pose", "regions.genome", "regions.paratope"} <= set(final)
    for key, value in expected.items():
        assert np.array_equal(final[key], np.asarray(value)), key


@pytest.mark.slow
def test_final_state_of_a_stored_run_is_its_state_after_the_run(reference_store, chunk_one):
    from iaes_jax.batch import flat_state

    *_, (carry, _) = chunk_one
    expected = flat_state(carry)
    store = open_store(reference_store)
    assert (reference_store / "chunks" / "state-00001.npz").is_file()
    for row, run_id in enumerate([4, 5, 6, 7]):
        state = store.final_state(run_id)
        assert set(state) == set(expected)
        for key, value in expected.items():
            assert state[key].dtype == value.dtype and np.array_equal(state[key], np.asarray(value)[row]), key
    state = store.final_state(7)
    k = store.manifest["runs"][7]["capacities"]["max_regions"]
    assert state["pose"].shape == (3,) and state["regions.genome"].shape == (k, 8, 42)
    assert state["regions.active"].dtype == bool and 1 <= state["regions.active"].sum() <= k
    assert store.family(7) == store.manifest["groups"][store.runs[7]["group"]]["family"] == "iaes"


def test_final_state_errors(reference_store, tmp_path):
    store = open_store(reference_store)
    with pytest.raises(StoreError, match="no run 12: expected an id in 0..11"):
        store.final_state(12)
    old = tmp_path / "old"
    shutil.copytree(reference_store, old)
    (old / "chunks" / "state-00002.npz").unlink()  # a store of an iaes-jax that kept no final states
    store = open_store(old)  # the records load without reading any state file
    assert store.final_state(0)["pose"].shape == (3,)
    with pytest.raises(StoreError, match="no final state for run 9: state-00002.npz is missing"):
        store.final_state(9)


def _env():
    return {k: v for k, v in os.environ.items() if not k.startswith(("XLA_FLAGS", "JAX_"))}


@pytest.mark.slow
def test_two_host_devices_give_identical_records(reference_store, tmp_path):
    sweep = write(tmp_path, TINY)
    root = tmp_path / "two-devices"
    done = subprocess.run([sys.executable, "-m", "iaes_jax", "sweep", str(sweep), "--out", str(root),
                           "--devices", "2", "--chunk-runs", "4", "--no-progress"],
                          capture_output=True, text=True, env=_env(), timeout=600)
    assert done.returncode == 0, done.stderr
    assert "| iaes epsilon=0.3 |" in done.stdout and (root / "curves.png").stat().st_size > 10_000
    assert len(open_store(root).manifest["processes"][0]["sessions"][0]["devices"]) == 2
    _same_records(root, reference_store)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_on_loopback_write_one_complete_store(reference_store, tmp_path):
    sweep = write(tmp_path, TINY)
    root = tmp_path / "two-processes"
    address = f"127.0.0.1:{_free_port()}"
    procs = [subprocess.Popen([sys.executable, "-m", "iaes_jax", "sweep", str(sweep), "--out", str(root),
                               "--chunk-runs", "4", "--devices", "1", "--no-progress", "--process-id", str(i),
                               "--num-processes", "2", "--coordinator", address],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
             for i in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
    manifest = open_store(root).manifest
    assert manifest["status"] == "complete" and manifest["num_processes"] == 2
    done_by = {p["process"]: p["sessions"][0]["chunks"] for p in manifest["processes"]}
    assert done_by == {0: [0, 2], 1: [1]}
    _same_records(root, reference_store)


# ----------------------------------------------------------------------------
# lifelong phases


@pytest.mark.slow
def test_phases_change_the_world_inside_the_run(tmp_path):
    text = tiny(**{"replicates = 3": "replicates = 2"}) + (
        "\n[[phases]]\ngenerations = 6\n\n[[phases]]\ngenerations = 6\ntask = \"oa\"\nwheel_gain = [0.5, 1.0]\n")
    spec = load_sweep(write(tmp_path, text))
    root = tmp_path / "phased"
    run_sweep(spec, root, chunk_runs=8, progress=False)
    store = open_store(root)
    assert store.phase_starts == [6]
    light = store.records["light"]
    assert np.all(light[:, 6:] == 0.0)  # OA: no light term once the light is off
    assert np.any(light[:, :6] > 0.0)
    # the light sensor reads dark: 4095 less its 1 % noise, so L stays within a few hundredths of 0
    assert store.records["epitope"][:, 7:, 3].max() < 0.05 < store.records["epitope"][:, :6, 3].max()


# ----------------------------------------------------------------------------
# growing a store

FIVE = tiny(**{"replicates = 3": "replicates = 5"})
THREE_EPSILONS = tiny(**{"epsilon = [0.3, 0.6]": "epsilon = [0.3, 0.6, 0.9]"})


def _grown_copy(reference_store, tmp_path, name="grown"):
    root = tmp_path / name
    shutil.copytree(reference_store, root)
    return root, {p.name: p.read_bytes() for p in (root / "chunks").glob("chunk-*.npz")}


def _identity(run):
    return run["entry"], json.dumps(run["point"], sort_keys=True), run["replicate"]


def _same_runs(a, b):
    """Stores ``a`` and ``b`` hold the same runs (by entry, grid point, replicate) with the same
    parameters and bit-identical records, whatever their run ids."""
    sa, sb = open_store(a), open_store(b)
    rows = {_identity(r): i for i, r in enumerate(sb.runs)}
    assert sorted(rows) == sorted(_identity(r) for r in sa.runs)
    for i, run in enumerate(sa.runs):
        j = rows[_identity(run)]
        assert run["params"] == sb.runs[j]["params"], run
        for key in sa.records:
            assert np.array_equal(sa.records[key][i], sb.records[key][j], equal_nan=True), (run["id"], key)


@pytest.fixture(scope="module")
def fresh_five(tmp_path_factory):
    """The tiny sweep with 5 replicates, run fresh."""
    root = tmp_path_factory.mktemp("stores") / "five"
    assert run_sweep(parse_sweep(FIVE, "tiny.toml"), root, chunk_runs=4, progress=False)["status"] == "complete"
    return root


def test_more_replicates_grow_the_store_with_exactly_the_new_runs(reference_store, fresh_five, tmp_path, capsys):
    root, chunks_before = _grown_copy(reference_store, tmp_path)
    final = run_sweep(parse_sweep(FIVE, "tiny.toml"), root, chunk_runs=4, progress=False)
    session = final["processes"][0]["sessions"][-1]
    assert session["state"] == "grown" and session["chunks"] == [3, 4] and final["status"] == "complete"
    for name, data in chunks_before.items():  # the stored chunks are untouched
        assert (root / "chunks" / name).read_bytes() == data
    old = json.loads((reference_store / "manifest.json").read_text())
    assert final["runs"][:12] == old["runs"]  # same ids, groups, chunks (the configs did not move)
    new = final["runs"][12:]
    assert [r["id"] for r in new] == list(range(12, 20))
    assert sorted((r["entry"], r["point"]["epsilon"], r["replicate"]) for r in new) == sorted(
        (e, eps, rep) for e in ("iaes", "hof") for eps in (0.3, 0.6) for rep in (3, 4))
    assert final["fingerprint"] == open_store(fresh_five).manifest["fingerprint"]
    assert final["sweep"]["replicates"] == 5 and final["sweep_text"] == FIVE
    assert final["growth"][0]["runs"] == 12 and final["growth"][0]["fingerprint"] == old["fingerprint"]
    _same_runs(root, fresh_five)
    # the same command again only reports
    assert main(["sweep", str(write(tmp_path, FIVE)), "--out", str(root), "--no-progress"]) == 0
    assert "| hof epsilon=0.6 | 5 |" in capsys.readouterr().out
    again = open_store(root).manifest["processes"][0]["sessions"][-1]
    assert again["state"] == "resume" and again["chunks"] == []
    for run_id in (4, 13, 19):
        identical, _, run = rerun(root, run_id)
        assert identical and run["id"] == run_id


@pytest.mark.slow
def test_a_new_grid_value_grows_the_store(reference_store, tmp_path, capsys):
    root, chunks_before = _grown_copy(reference_store, tmp_path)
    spec = parse_sweep(THREE_EPSILONS, "tiny.toml")
    final = run_sweep(spec, root, chunk_runs=4)
    assert "growing the store: 6 new run(s) in 2 new chunk(s) after its 12 run(s)" in capsys.readouterr().err
    assert final["processes"][0]["sessions"][-1]["chunks"] == [3, 4]
    for name, data in chunks_before.items():
        assert (root / "chunks" / name).read_bytes() == data
    # the stored runs keep their ids; their configs are renumbered to the grown sweep's
    assert [(r["entry"], r["point"], r["config"]) for r in final["runs"][6:12:3]] == [
        ("hof", {"epsilon": 0.3}, 3), ("hof", {"epsilon": 0.6}, 4)]
    assert [spec.points[r["config"]] for r in final["runs"]] == [r["point"] for r in final["runs"]]
    assert {(r["entry"], r["point"]["epsilon"]) for r in final["runs"][12:]} == {("iaes", 0.9), ("hof", 0.9)}
    fresh = tmp_path / "fresh"
    run_sweep(spec, fresh, chunk_runs=4, progress=False)
    _same_runs(root, fresh)
    for run_id in (7, 11, 14, 17):
        assert rerun(root, run_id)[0]
    assert main(["compare", str(root), "--by", "epsilon", "--within", "algorithm", "--last", "5"]) == 0
    out = capsys.readouterr().out
    assert "epsilon=0.9" in out and "epsilon=0.3" in out
    assert main(["plot", str(root), "--by", "epsilon", "--out", str(tmp_path / "curves.png")]) == 0
    from iaes_jax.analysis.replay import replay
    assert replay(root, 9).matches_store


@pytest.mark.parametrize("change, reason", [
    ({"generations = 12": "generations = 14"}, "generations: store has 12, file has 14"),
    ({"seed = 5": "seed = 6"}, "seed: store has 5, file has 6"),
    ({"steps = 5": "steps = 6"}, "steps: store has 5, file has 6"),
    ({'task = "pt-oa"': 'task = "oa"'}, "task: store has 'pt-oa', file has 'oa'"),
    ({"seed = 5": "seed = 5\nnoise = false"}, "noise: store has true, file has false"),
    ({"seed = 5": "seed = 5\nspeed_source = \"body\""}, "speed_source: store has 'wheels', file has 'body'"),
    ({"replicates = 3": "replicates = 2"}, "replicates: store has 3, file has 2 (a store does not shrink)"),
    ({"epsilon = [0.3, 0.6]": "epsilon = [0.3, 0.9]"}, "grid.epsilon: the store's value(s) 0.6 are not in the file"),
    ({"hof_size = 4": "hof_size = 3"}, "algorithms 'hof': params: store has {\"hof_size\": 4}, file has "),
    ({"hof_size = 4": "hof_size = 4, max_regions = 16"}, "algorithms 'hof': params: store has"),
    ({'name = "hof"': 'name = "hall"'}, "algorithms: the store's entry 'hof' is not in the file"),
    ({"[grid]": "[grid]\nlambda_ch = [5, 6]"}, "grid.lambda_ch: a new grid key, which changes the grid points"),
    ({"steps = 5\n": "steps = 5\n[[phases]]\ngenerations = 6\n[[phases]]\ngenerations = 6\ntask = \"oa\"\n"},
     "phases: store has [], file has "),
])
def test_a_store_grows_by_nothing_else(reference_store, tmp_path, capsys, change, reason):
    root = tmp_path / "copy"
    shutil.copytree(reference_store, root)
    before = (root / "manifest.json").read_bytes()
    text = tiny(**change)
    if "replicates" not in next(iter(change)):  # growing alongside does not make it growable
        text = text.replace("replicates = 3", "replicates = 4")
    other = write(tmp_path, text)
    assert main(["sweep", str(other), "--out", str(root), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert reason in err and "a store grows only by more replicates" in err and "--force" in err, err
    assert (root / "manifest.json").read_bytes() == before


def test_growth_problems_name_the_runs_and_offline_configs():
    from iaes_jax.sweep.runner import build_manifest
    from iaes_jax.store import grow, growth_problems

    def manifest(text):
        return json.loads(json.dumps(build_manifest(parse_sweep(text, "tiny.toml"), 4)))

    old = manifest(TINY)
    changed = manifest(TINY)  # as if this version of the package had other defaults
    for run in changed["runs"]:
        run["params"]["lambda_ch"] += 1
    problems = growth_problems(old, changed)
    assert problems[0].startswith("run 0 ('iaes' epsilon=0.3, replicate 0): params.lambda_ch: store has ")
    assert problems[-1] == "and 9 more"
    assert growth_problems(old, manifest(FIVE)) == []
    base = manifest(TINY + '\n[[algorithms]]\nname = "base"\nalgorithm = "one-plus-one"\n')
    grown = grow(old, base)  # a new entry: its runs in a group of their own (another family)
    assert [(r["id"], r["entry"], r["config"], r["group"], r["chunk"]) for r in grown["runs"][12:]] == [
        (12, "base", 4, 1, 3), (13, "base", 4, 1, 3), (14, "base", 4, 1, 3)]
    assert grown["groups"][1]["family"] == "one_plus_one" and grown["chunks"][3]["runs"] == [12, 13, 14]
    pytest.importorskip("brax")
    es = tiny(**{'algorithm = "iaes-hof"\nparams = { hof_size = 4 }': 'algorithm = "offline-es"'},
              **{"epsilon = [0.3, 0.6]": "epsilon = [0.3, 0.6]\nbudget = [1, 2]"})
    old = manifest(es)
    assert growth_problems(old, manifest(es.replace("budget = [1, 2]", "budget = [1, 2, 4]"))) == []
    problems = growth_problems(old, manifest(es.replace("epsilon = [0.3, 0.6]", "epsilon = [0.3, 0.6, 0.9]")))
    assert ("an offline-es run's training key uses its configuration index, which would change from 2 to 3"
            in problems[0])


def test_a_grow_stopped_midway_resumes_with_only_the_missing_chunks(reference_store, fresh_five, tmp_path):
    root, chunks_before = _grown_copy(reference_store, tmp_path)
    spec = parse_sweep(FIVE, "tiny.toml")
    partial = run_sweep(spec, root, chunk_runs=4, progress=False, stop_after=1)
    assert partial["status"] == "incomplete" and partial["missing_chunks"] == [4]
    with pytest.raises(StoreError, match="incomplete store: 1 of 5 chunks missing"):
        open_store(root)
    final = run_sweep(spec, root, chunk_runs=100, progress=False)  # the store's chunking wins
    sessions = final["processes"][0]["sessions"][-2:]
    assert [(s["state"], s["chunks"]) for s in sessions] == [("grown", [3]), ("resume", [4])]
    for name, data in chunks_before.items():
        assert (root / "chunks" / name).read_bytes() == data
    _same_runs(root, fresh_five)


def test_a_grow_shared_by_two_processes(reference_store, fresh_five, tmp_path):
    root, _ = _grown_copy(reference_store, tmp_path)
    spec = parse_sweep(FIVE, "tiny.toml")
    first = run_sweep(spec, root, chunk_runs=4, progress=False, num_processes=2, wait_timeout=0.0)
    assert first["missing_chunks"] == [3]  # new chunks are dealt by id: 3 -> process 1, 4 -> process 0
    assert run_sweep(spec, root, chunk_runs=4, progress=False, process_id=1, num_processes=2)["chunks"] == [3]
    final = run_sweep(spec, root, chunk_runs=4, progress=False, num_processes=2)
    assert final["status"] == "complete"
    _same_runs(root, fresh_five)


MOVED = """
name = "moved"
arena = "webots_epuck"
task = "oa"
generations = {generations}
replicates = 4
seed = 3
steps = 5

[[algorithms]]
name = "one-plus-one"
algorithm = "one-plus-one"
"""


@pytest.mark.slow
def test_a_box_moved_onto_the_robot_never_holds_it(tmp_path):
    """Finding: a phase that moved a box onto the robot left it inside (up to 4.9 cm deep, for good).
    Now the robot is placed at the nearest free position at the change, and the records say so."""
    from iaes_jax.arena.geometry import box_signed_distance
    from iaes_jax.arena.model import arena_params
    import jax.numpy as jnp

    before = run_sweep(parse_sweep(MOVED.format(generations=10), "a.toml"), tmp_path / "a", progress=False)
    first = open_store(tmp_path / "a")
    xy = np.stack([first.records["x"][:, -1], first.records["y"][:, -1]], 1)  # at generation 9
    i = int(np.argmax(np.minimum(xy, 1.5 - xy).min(axis=1)))  # the replicate farthest from the walls
    x, y = (round(float(v), 4) for v in xy[i])  # as written into the sweep file below
    assert min(x, y, 1.5 - x, 1.5 - y) > 0.1
    boxes = f"[[{x}, {y}, 30.0], [0.7688, 0.5589, 0.0], [0.2711, 0.5337, 0.0]]"
    text = MOVED.format(generations=20) + f"\n[[phases]]\ngenerations = 10\n\n[[phases]]\ngenerations = 10\n" \
                                          f"box_pose = {boxes}\n"
    run_sweep(parse_sweep(text, "b.toml"), tmp_path / "b", progress=False)
    moved = open_store(tmp_path / "b")
    assert before["status"] == "complete"
    for name in first.records:  # the first phase is the run without phases, bit for bit
        np.testing.assert_array_equal(moved.records[name][:, :10], first.records[name], err_msg=name)
    relocated = moved.records["relocated"]
    assert relocated[i].tolist() == [False] * 10 + [True] + [False] * 9 and not relocated[:, :10].any()
    spec = parse_sweep(text, "b.toml").arena
    params = arena_params(spec)._replace(box_pose=jnp.array([[x, y, np.radians(30.0)], [0.7688, 0.5589, 0.0],
                                                             [0.2711, 0.5337, 0.0]], jnp.float32))
    for run in range(4):
        for g in range(10, 20):
            position = jnp.array([moved.records["x"][run, g], moved.records["y"][run, g]])
            distance, _ = box_signed_distance(position, params.box_pose, params.box_half)
            assert float(distance.min()) >= spec.robot_radius - 1e-6, (run, g)


def test_a_sweep_too_big_for_memory_is_refused_before_anything_is_written(tmp_path, monkeypatch, measured_rate):
    """Finding: huge replicates or generations grew memory until the process was killed."""
    from iaes_jax import sizes

    spec = parse_sweep(TINY, "tiny.toml")
    monkeypatch.setattr(sizes, "available_bytes", lambda: sizes.JAX_OVERHEAD + 1000)
    with pytest.raises(sizes.UsageError, match=r"sweep 'tiny': needs about .* GiB .* but .* is available"):
        run_sweep(spec, tmp_path / "s", progress=False)
    assert not (tmp_path / "s").exists()
    monkeypatch.setattr("iaes_jax.sweep.runner.available_bytes", lambda: sizes.JAX_OVERHEAD + 1000)
    assert "TOO MUCH: the sweep would be refused" in dry_run_report(spec, 4, 1)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim")
def test_freed_compiler_memory_is_given_back_on_linux():
    """Finding: a cold 10,000-run bench peaked at 1,740 MiB, the compiler's freed heap under the
    runs' state; given back after compiling, 1,430 MiB."""
    from iaes_jax.sizes import return_freed_memory

    assert return_freed_memory() is True


def test_record_and_state_sizes_come_from_the_run_itself():
    from iaes_jax.sweep.runner import memory_needed, build_manifest

    spec = parse_sweep(TINY, "tiny.toml")
    needed, sizes = memory_needed(spec, build_manifest(spec, 4))
    (state, records), = set(sizes.values())  # both groups: iaes family, the same capacities
    # fitness, light (f4), contacts (i4), ran_champion (b), region, n_regions, n_antibodies (i2), estimate,
    # sigma (f4), promoted .. antibody_evicted (6 b), epitope (4 f4), x, y (f4), relocated (b)
    assert records == 12 * (4 + 4 + 4 + 1 + 3 * 2 + 2 * 4 + 6 + 16 + 2 * 4 + 1) == 12 * 58
    assert state > 32 * 8 * 42 * 4  # at least the genomes of the archive
    assert needed == max(4 * (2 * state + records), 12 * records)


def test_the_memory_check_traces_the_programs_the_sweep_compiles(tmp_path, monkeypatch):
    """Issue 11: a program is traced (or found whole in the compile cache) once per process; the
    memory check's trace (or entry) is the one compiled (or loaded)."""
    from iaes_jax import batch
    from iaes_jax.sweep.runner import build_manifest, memory_needed

    monkeypatch.setattr(batch, "_PROGRAMS", {})
    spec = parse_sweep(TINY, "tiny.toml")
    memory_needed(spec, build_manifest(spec, 4))
    traced = {signature: programs["traced"] for signature, programs in batch._PROGRAMS.items()}
    assert traced and all(programs["compiled"] is None for programs in batch._PROGRAMS.values())
    assert all((programs["traced"] is None) != (programs["stored"] is None) for programs in batch._PROGRAMS.values())
    run_sweep(spec, tmp_path / "s", chunk_runs=4, progress=False)
    assert {signature: programs["traced"] for signature, programs in batch._PROGRAMS.items()} == traced
    assert all(programs["compiled"] is not None for programs in batch._PROGRAMS.values())


# ----------------------------------------------------------------------------
# store reliability: one writer, checksums, damaged manifests and chunks (issue 14)

from iaes_jax import store as st  # noqa: E402


def _copy(reference_store, tmp_path, name="copy"):
    root = tmp_path / name
    shutil.copytree(reference_store, root)
    return root


HOLD = ("import sys\nfrom iaes_jax.store import store_lock\n"
        "with store_lock(sys.argv[1]):\n    print('held', flush=True)\n    sys.stdin.read()\n")


@pytest.mark.slow
def test_a_second_writer_is_refused_with_the_holders_pid_and_host(reference_store, tmp_path, capsys):
    root = _copy(reference_store, tmp_path)
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(root)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True, env={**_env(), "PYTHONPATH": str(ROOT)})
    try:
        assert holder.stdout.readline() == "held\n"
        who = f"pid {holder.pid} on host {socket.gethostname()}"
        with pytest.raises(StoreError, match=f"in use: another process holds its lock .lock \\({who}, since "):
            run_sweep(parse_sweep(TINY, "tiny.toml"), root, chunk_runs=4, progress=False)
        other = write(tmp_path, tiny(**{"seed = 5": "seed = 6"}))
        assert main(["sweep", str(other), "--out", str(root), "--force", "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and who in err and "iaes sweep: error:" in err
        _same_records(root, reference_store)  # not replaced
    finally:
        holder.kill()  # like a kill -9: the operating system releases the lock
        holder.wait()
    assert json.loads((root / ".lock").read_text())["pid"] == holder.pid  # a stale lock file does not block
    assert main(["sweep", str(write(tmp_path, TINY)), "--out", str(root), "--chunk-runs", "4", "--no-progress"]) == 0
    assert json.loads((root / ".lock").read_text())["pid"] == os.getpid()


def test_force_never_replaces_a_store_another_process_writes(reference_store, tmp_path, capsys):
    root = _copy(reference_store, tmp_path)
    other = write(tmp_path, tiny(**{"seed = 5": "seed = 6"}))
    with st.store_lock(root, st.process_lock(1)):  # as process 1 of a two-process sweep holds it
        assert main(["sweep", str(other), "--out", str(root), "--force", "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert f"--force: another process is writing into this store (.lock-process-1: pid {os.getpid()}" in err
        with pytest.raises(StoreError, match="in use: another process holds its lock .lock-process-1"):
            run_sweep(parse_sweep(TINY, "tiny.toml"), root, chunk_runs=4, progress=False, process_id=1,
                      num_processes=2)
    _same_records(root, reference_store)
    with st.store_lock(root):  # and process 0's lock: a second process 0 is refused
        with pytest.raises(StoreError, match=f"holds its lock .lock \\(pid {os.getpid()} on host "):
            run_sweep(parse_sweep(TINY, "tiny.toml"), root, chunk_runs=4, progress=False)


def test_a_directory_with_only_our_leftovers_is_usable(tmp_path):
    root = tmp_path / "killed-at-the-first-write"
    root.mkdir()
    (root / ".manifest.json.tmp-4242").write_text('{"format": "iaes-st')  # killed in the first manifest write
    (root / ".lock").write_text("")
    manifest = run_sweep(parse_sweep(TINY, "tiny.toml"), root, chunk_runs=4, progress=False, stop_after=0)
    assert manifest["processes"][0]["sessions"][0]["state"] == "new"
    assert sorted(p.name for p in root.iterdir()) == [".lock", "manifest.json", "processes"]
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / ".manifest.json.tmp-1").write_text("")
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(StoreError, match="exists and is not a result store; refusing to write into it"):
        run_sweep(parse_sweep(TINY, "tiny.toml"), foreign, chunk_runs=4, progress=False)
    assert sorted(p.name for p in foreign.iterdir()) == [".manifest.json.tmp-1", "notes.txt"]  # no lock file


def _truncate(root):
    path = root / "chunks" / "chunk-00001.npz"
    path.write_bytes(path.read_bytes()[:1000])
    return 1, "chunk-00001.npz: its sha256 is not the one in chunk-00001.sha256"


def _empty(root):
    (root / "chunks" / "chunk-00002.npz").write_bytes(b"")
    return 2, "chunk-00002.npz: its sha256 is not the one in chunk-00002.sha256"


def _swap(root):  # another valid chunk in its place
    shutil.copy(root / "chunks" / "chunk-00000.npz", root / "chunks" / "chunk-00001.npz")
    return 1, "chunk-00001.npz: its sha256 is not the one in chunk-00001.sha256"


def _swap_with_checksum(root):  # ... with its checksum file too: the run ids tell
    for suffix in ("npz", "sha256"):
        shutil.copy(root / "chunks" / f"chunk-00000.{suffix}", root / "chunks" / f"chunk-00002.{suffix}")
    (root / "chunks" / "chunk-00002.sha256").write_text(
        (root / "chunks" / "chunk-00000.sha256").read_text().replace("-00000.", "-00002."))
    return 2, "chunk-00002.npz: holds runs 0..3, but chunk 2 of the manifest has runs 8..11"


def _no_fitness(root):  # re-checksummed: only the manifest's expectations tell
    with np.load(root / "chunks" / "chunk-00001.npz") as data:
        records = {k: data[k] for k in data.files if k not in ("run_ids", "meta", "fitness")}
    st.finish_chunk(root, 1, [4, 5, 6, 7], records, {"process": 0})
    return 1, "chunk-00001.npz: has no 'fitness' records"


def _state_changed(root):  # found on resume (and by final_state); compare reads records only
    path = root / "chunks" / "state-00000.npz"
    path.write_bytes(path.read_bytes()[:-10])
    return 0, "state-00000.npz: its sha256 is not the one in chunk-00000.sha256"


@pytest.mark.parametrize("damage", [_truncate, _empty, _swap, _swap_with_checksum, _no_fitness, _state_changed])
def test_a_damaged_chunk_is_named_on_open_and_computed_again_on_resume(reference_store, tmp_path, capsys, damage):
    root = _copy(reference_store, tmp_path)
    chunk, message = damage(root)
    if damage is _state_changed:
        with pytest.raises(StoreError, match=message):
            open_store(root).final_state(0)
    else:
        with pytest.raises(StoreError, match=f"{message}.*: a damaged chunk; re-run the same `iaes sweep` command"):
            open_store(root)
        with pytest.raises(StoreError, match=message):
            open_store(root, allow_partial=True)
        assert main(["compare", str(root), "--by", "epsilon"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err and err.startswith("iaes compare: error: ")
        assert main(["plot", str(root), "--out", str(tmp_path / "c.png")]) == 2
        assert message in capsys.readouterr().err
    final = run_sweep(parse_sweep(TINY, "tiny.toml"), root, chunk_runs=4, progress=False)
    err = capsys.readouterr().err
    assert f"{message}" in err and f"chunk {chunk} is damaged; computing it again" in err
    assert final["status"] == "complete" and final["processes"][0]["sessions"][-1]["chunks"] == [chunk]
    _same_records(root, reference_store)
    assert open_store(root).final_state(chunk * 4)["pose"].shape == (3,)
    assert final["chunks"][chunk]["sha256"] == st.chunk_digests(root, chunk)  # collected into the manifest


def test_a_chunk_without_its_checksum_file_is_not_finished(reference_store, tmp_path):
    """A kill between the records file's rename and the checksum file's: computed again."""
    root = _copy(reference_store, tmp_path)
    (root / "chunks" / "chunk-00001.sha256").unlink()
    with pytest.raises(StoreError, match="incomplete store: 1 of 3 chunks missing"):
        open_store(root)
    final = run_sweep(parse_sweep(TINY, "tiny.toml"), root, chunk_runs=4, progress=False)
    assert final["processes"][0]["sessions"][-1]["chunks"] == [1]
    _same_records(root, reference_store)


def test_a_store_written_before_checksums_opens_unverified(reference_store, tmp_path, capsys):
    root = _copy(reference_store, tmp_path)
    manifest = json.loads((root / "manifest.json").read_text())
    del manifest["checksums"]
    for chunk in manifest["chunks"]:
        del chunk["sha256"]
    (root / "manifest.json").write_text(json.dumps(manifest))
    for path in (root / "chunks").glob("*.sha256"):
        path.unlink()
    store = open_store(root)
    assert store.unverified == [root / "chunks" / f"chunk-{i:05d}.npz" for i in range(3)]
    assert store.final_state(5)["pose"].shape == (3,)
    _same_records(root, reference_store)
    _empty(root)
    with pytest.raises(StoreError, match="chunk-00002.npz: cannot be read \\(EOFError"):
        open_store(root)
    final = run_sweep(parse_sweep(TINY, "tiny.toml"), root, chunk_runs=4, progress=False)
    assert "chunk 2 is damaged; computing it again" in capsys.readouterr().err
    assert final["processes"][0]["sessions"][-1]["chunks"] == [2] and "checksums" not in final
    store = open_store(root)
    assert store.unverified == [root / "chunks" / f"chunk-{i:05d}.npz" for i in range(2)]  # chunk 2 has one now
    _same_records(root, reference_store)


@pytest.mark.parametrize("text, message", [
    ("[1, 2]", "manifest.json: expected a JSON object, got a list; the store's manifest is damaged"),
    ('{"format": "iaes-st', "manifest.json: not valid JSON (Unterminated string"),
    (None, "manifest.json: missing key 'chunks'; the store's manifest is damaged"),
    ("chunk-runs", "manifest.json: chunks[1]: run 3 is not a run of this chunk"),
])
def test_a_damaged_manifest_is_a_one_line_error(reference_store, tmp_path, capsys, text, message):
    root = _copy(reference_store, tmp_path)
    manifest = json.loads((root / "manifest.json").read_text())
    if text is None:
        del manifest["chunks"]
    elif text == "chunk-runs":
        manifest["chunks"][1]["runs"][0] = 3
    if text in (None, "chunk-runs"):
        text = json.dumps(manifest)
    (root / "manifest.json").write_text(text)
    with pytest.raises(StoreError, match=re.escape(message)):
        open_store(root)
    for argv in (["compare", str(root), "--by", "epsilon"], ["replay", str(root), "1", "--out", str(tmp_path / "r.png")],
                 ["sweep", str(write(tmp_path, TINY)), "--out", str(root), "--no-progress"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err


def test_replay_of_a_run_whose_chunk_is_not_finished(reference_store, tmp_path, capsys):
    from iaes_jax.analysis.replay import replay

    root = _copy(reference_store, tmp_path)
    (root / "chunks" / "chunk-00002.sha256").unlink()
    with pytest.raises(StoreError, match="run 9 is in chunk 2, which is not finished yet; re-run the same `iaes sweep`"):
        replay(root, 9)
    assert main(["replay", str(root), "9", "--out", str(tmp_path / "r.png")]) == 2
    assert "which is not finished yet" in capsys.readouterr().err
    assert not (tmp_path / "r.png").exists()


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_runs_with_nan_or_inf_records_are_named_and_the_sweep_exits_3(reference_store, tmp_path, monkeypatch, capsys):
    from iaes_jax.sweep import runner

    calls = []

    def poisoned(*args, **kwargs):  # what a numerical blow-up inside the jitted run would record
        records, final, t = real(*args, **kwargs)
        records = {k: np.array(v) for k, v in records.items()}
        calls.append(len(calls))
        if len(calls) == 2:  # chunk 1: runs 4..7
            records["x"][1, 3] = np.nan
        if len(calls) == 3:  # chunk 2: runs 8..11
            records["fitness"][0, -1] = np.inf
            records["y"][0, 0] = np.nan
        return records, final, t

    real = runner.execute
    monkeypatch.setattr(runner, "execute", poisoned)
    root = tmp_path / "nan"
    argv = ["sweep", str(write(tmp_path, TINY)), "--out", str(root), "--chunk-runs", "4", "--no-progress"]
    assert main(argv) == 3
    out, err = capsys.readouterr()
    assert "| iaes epsilon=0.3 |" in out  # the report still comes
    assert err == f"iaes sweep: {root}: NaN or inf in the records of 2 run(s): run 5 (x), 8 (fitness, y)\n"
    assert main(argv) == 3  # and again on the complete store
    monkeypatch.undo()
    assert main(["sweep", str(write(tmp_path, TINY)), "--out", str(tmp_path / "fine"), "--chunk-runs", "4",
                 "--no-progress"]) == 0


def test_nan_by_design_is_not_flagged(reference_store):
    """An offline baseline records fitness only: its x and y are NaN in a merged store, by design."""
    store = open_store(reference_store)
    baseline = st.Store(reference_store, {**store.manifest, "runs": store.runs[:2]}, store.runs[:2],
                        {"fitness": store.records["fitness"][:2]})
    merged = st.merge_stores([store, baseline])
    assert np.isnan(merged.records["x"][12:]).all() and not merged.has("x")[12:].any()
    assert st.nonfinite_runs(merged) == {}
    merged.records["fitness"][13, 4] = np.nan
    assert st.nonfinite_runs(merged) == {13: ["fitness"]}


def test_a_store_written_before_checksums_grows_and_keeps_its_chunks(reference_store, fresh_five, tmp_path):
    root = _copy(reference_store, tmp_path)
    manifest = json.loads((root / "manifest.json").read_text())
    del manifest["checksums"]
    (root / "manifest.json").write_text(json.dumps(manifest))
    for path in (root / "chunks").glob("*.sha256"):
        path.unlink()
    before = {p.name: p.read_bytes() for p in (root / "chunks").glob("chunk-*.npz")}
    final = run_sweep(parse_sweep(FIVE, "tiny.toml"), root, chunk_runs=4, progress=False)
    assert final["processes"][0]["sessions"][-1]["chunks"] == [3, 4] and "checksums" not in final
    assert {p.name: p.read_bytes() for p in (root / "chunks").glob("chunk-0000[012].npz")} == before
    assert sorted(p.name for p in (root / "chunks").glob("*.sha256")) == ["chunk-00003.sha256", "chunk-00004.sha256"]
    assert len(open_store(root).unverified) == 3
    _same_runs(root, fresh_five)


@pytest.mark.slow
def test_a_sweep_shorter_than_the_smoothing_window_draws_its_curves(tmp_path, capsys):
    """Finding: a sweep of < 10 generations computed everything, then failed drawing its curves."""
    path = write(tmp_path, tiny(**{"generations = 12": "generations = 4", "replicates = 3": "replicates = 2"}))
    root = tmp_path / "short"
    assert main(["sweep", str(path), "--out", str(root), "--no-progress"]) == 0
    assert (root / "curves.png").stat().st_size > 10_000
    assert main(["plot", str(root), "--out", str(tmp_path / "p.png")]) == 0  # default --window 10
