"""Plugin families (docs/extending.md): register_family, the sweep-file key, IAES_PLUGINS, the entry
point group, and the worked example examples/mu_plus_one.py (the (mu+1)-online EA)."""
from __future__ import annotations

import json
import re
import sys
import textwrap
import types
from importlib.metadata import EntryPoint
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import iaes_jax
from iaes_jax import algos
from iaes_jax.algos import (ALGORITHMS, ALIASES, ENTRY_POINT_GROUP, FAMILIES, PLUGINS, ConfigError, PluginWarning,
                            configure, register_family)
from iaes_jax.algos.common import generation_keys, mutate
from iaes_jax.algos.family import FUNCTIONS, TABLES, TYPES, problems
from iaes_jax.algos.params import family_keys
from iaes_jax.cli import main
from iaes_jax.schema import SpecError
from iaes_jax.sweep import load_sweep, open_store, parse_sweep
from iaes_jax.sweep.runner import rerun, run_sweep

from examples import mu_plus_one as mpo

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE_SWEEP = ROOT / "examples" / "mu_plus_one_vs_iaes.toml"
GENERATIONS, STEPS, MU = 12, 5, 3  # one compiled shape for the runs below (mu 3: offspring from generation 3)


@pytest.fixture(autouse=True)
def registry():
    """Every test starts from the built-in registry and leaves it as it found it."""
    saved = (dict(FAMILIES), dict(ALGORITHMS), dict(ALIASES), dict(PLUGINS), algos._LOADED)
    algos._LOADED = True  # no installed plugins or IAES_PLUGINS of the machine in these tests
    yield
    for table, before in zip((FAMILIES, ALGORITHMS, ALIASES, PLUGINS), saved):
        table.clear()
        table.update(before)
    algos._LOADED = saved[4]


def _copy(module, **changes):
    """A namespace with the protocol members of ``module``, some replaced (None: removed)."""
    members = {name: getattr(module, name) for name in TABLES + TYPES + FUNCTIONS}
    members.update(changes)
    return types.SimpleNamespace(**{k: v for k, v in members.items() if v is not None})


# ----------------------------------------------------------------------------
# the example follows the protocol


def test_the_example_follows_the_protocol():
    assert problems(mpo) == []
    assert mpo.Params._fields == family_keys(mpo.PARAMS) and set(mpo.PARAMS).isdisjoint(mpo.CAPACITIES)
    static = mpo.make_static([], {"mu": 7}, 42, 4, 20)
    assert static == mpo.Static(genome_size=42, mu=7) and hash(static) == hash(mpo.Static(42, 7))
    assert mpo.FAMILY == "mu_plus_one" and mpo.ALGORITHMS == {"mu-plus-one": {}}


def test_register_then_configure():
    assert register_family("mu_plus_one", mpo) == ("mu-plus-one",)
    assert FAMILIES["mu_plus_one"] is mpo and ALGORITHMS["mu-plus-one"] == ("mu_plus_one", {})
    assert PLUGINS["mu_plus_one"].module == "examples.mu_plus_one"
    config = iaes_jax.configure("mu-plus-one", {"mu": 4, "parent_selection": "uniform", "p_reeval": 0.5})
    assert config.family == "mu_plus_one" and dict(config.capacities) == {"mu": 4}
    assert config.params["parent_selection"] == "uniform" and config.params["p_reeval"] == 0.5
    assert register_family("mu_plus_one", "examples.mu_plus_one") == ("mu-plus-one",)  # again: a no-op
    with pytest.raises(ConfigError, match="mu-plus-one: parameter 'parent_selection': expected one of "
                                          "tournament, uniform, got 'best'"):
        configure("mu-plus-one", {"parent_selection": "best"})
    with pytest.raises(ConfigError, match="mu-plus-one: parameter 'mu': expected an integer >= 1, got 0"):
        configure("mu-plus-one", {"mu": 0})


# ----------------------------------------------------------------------------
# the (mu+1) update on hand-built populations

P = 2
STATIC = mpo.Static(genome_size=P, mu=3)
KEYS = generation_keys(jax.random.key(7), 3)


def _params(**overrides):
    register_family("mu_plus_one", mpo)
    return mpo.make_params(configure("mu-plus-one", {"mu": 3, "sigma_init": 0.5, **overrides}).params)


def _state(fitness, evaluated=3, sigma=0.5):
    genomes = jnp.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]], jnp.float32)
    return mpo.State(genomes, jnp.array(fitness, jnp.float32), jnp.int32(evaluated), jnp.float32(sigma))


def _choice(initial=False, reeval=False, member=0, offspring=(0.9, -0.9)):
    return mpo.Choice(jnp.bool_(initial), jnp.bool_(reeval), jnp.int32(member), jnp.array(offspring, jnp.float32))


def _same(a, b):
    """Equal bits: ``b`` (a list of exact values, or an array) in ``a``'s dtype."""
    a = np.asarray(a)
    assert np.array_equal(a, np.asarray(b, a.dtype)), (a, b)


def test_an_offspring_better_than_the_worst_replaces_it():
    params = _params()
    state = _state([1.0, 5.0, 3.0])
    new, d = mpo.tell(state, _choice(), 2.0, KEYS, params, STATIC)
    _same(new.genomes, [[0.9, -0.9], [0.3, 0.4], [0.5, 0.6]])  # member 0 had the lowest estimate
    _same(new.fitness, np.float32([2.0, 5.0, 3.0]))
    _same(new.sigma, np.float32(0.01))  # sigma_min after a success
    assert bool(d.promoted) and not bool(d.ran_champion) and float(d.estimate) == 5.0
    assert int(d.n_antibodies) == 3 and int(new.evaluated) == 3


def test_an_offspring_not_better_than_the_worst_is_dropped():
    params = _params()
    state = _state([1.0, 5.0, 3.0])
    for fitness in (1.0, 0.5):  # strictly higher is needed: a tie is a failure
        new, d = mpo.tell(state, _choice(), fitness, KEYS, params, STATIC)
        _same(new.genomes, state.genomes)
        _same(new.fitness, state.fitness)
        _same(new.sigma, np.float32(1.0))  # the sigma cycle's next step: 0.5 -> 1.0
        assert not bool(d.promoted)
    new, _ = mpo.tell(_state([1.0, 5.0, 3.0], sigma=4.0), _choice(), 0.5, KEYS, params, STATIC)
    _same(new.sigma, np.float32(0.01))  # past sigma_max: back to the bottom


def test_a_re_evaluation_updates_the_estimate_only():
    params = _params()
    state = _state([1.0, 5.0, 3.0])
    new, d = mpo.tell(state, _choice(reeval=True, member=1), 2.0, KEYS, params, STATIC)
    _same(new.fitness, np.float32([1.0, 3.5, 3.0]))  # (5 + 2) / 2
    _same(new.genomes, state.genomes)
    _same(new.sigma, state.sigma)
    assert bool(d.ran_champion) and not bool(d.promoted) and float(d.estimate) == 3.5
    new, d = mpo.tell(state, _choice(reeval=True, member=0), -1.0, KEYS, params, STATIC)
    _same(new.fitness, np.float32([0.0, 5.0, 3.0]))
    assert float(d.estimate) == 5.0


@pytest.mark.slow
def test_the_initial_members_are_evaluated_in_order():
    params = _params()
    state = mpo.init(KEYS, params, STATIC)
    assert state.genomes.shape == (3, P) and float(jnp.min(state.genomes)) >= -1.0
    _same(state.fitness, np.full(3, -np.inf, np.float32))
    for g, fitness in enumerate([2.0, -1.0, 4.0]):
        state, choice, genome = mpo.ask(state, None, generation_keys(jax.random.key(7), g), params, STATIC)
        assert bool(choice.initial) and not bool(choice.reeval) and int(choice.member) == g
        _same(genome, state.genomes[g])
        state, d = mpo.tell(state, choice, fitness, KEYS, params, STATIC)
        assert int(state.evaluated) == g + 1 == int(d.n_antibodies) and bool(d.ran_champion)
    _same(state.fitness, np.float32([2.0, -1.0, 4.0]))
    _same(mpo.champion(state, None, params, STATIC), state.genomes[2])


def test_ask_draws_from_the_generation_keys():
    state = _state([1.0, 5.0, 3.0])
    member, a, b, noise = mpo.draws(KEYS, 3)
    winner = b if float(state.fitness[b]) > float(state.fitness[a]) else a
    for selection, parent in (("tournament", winner), ("uniform", a)):
        params = _params(p_reeval=0.0, parent_selection=selection)
        _, choice, genome = mpo.ask(state, None, KEYS, params, STATIC)
        expected = mutate(state.genomes[parent], jnp.float32(0.5), jnp.float32(4.0), noise)
        _same(genome, expected)
        _same(choice.offspring, expected)
        assert not bool(choice.initial) and not bool(choice.reeval)
    _, choice, genome = mpo.ask(state, None, KEYS, _params(p_reeval=1.0), STATIC)
    assert bool(choice.reeval) and int(choice.member) == int(member)
    _same(genome, state.genomes[member])


# ----------------------------------------------------------------------------
# refusals


def test_a_broken_module_is_refused_with_what_is_missing():
    broken = _copy(mpo, champion=None, Static=None, tell=lambda state, choice, fitness, keys, params: None)
    with pytest.raises(ConfigError) as info:
        register_family("broken", broken)
    message = str(info.value)
    assert message.startswith("register_family('broken'): ")
    assert "does not follow the family protocol (iaes_jax/algos/family.py)" in message
    assert problems(_copy(mpo, archive=lambda run: [])) == ["archive: expected a function with arguments (state)"]
    for what in ("missing Static", "missing champion",
                 "tell: expected arguments (state, choice, fitness, keys, params, static), got (state, choice, "
                 "fitness, keys, params)"):
        assert what in message
    no_recovery = {k: v for k, v in mpo.PARAMS.items() if k != "recovery_steps"}
    with pytest.raises(ConfigError, match="PARAMS: expected the key recovery_steps \\(the evaluation reads it"):
        register_family("broken", _copy(mpo, PARAMS=no_recovery))
    with pytest.raises(ConfigError, match="cannot import 'no_such_plugin_module': No module named"):
        register_family("broken", "no_such_plugin_module")
    with pytest.raises(ConfigError, match="a preset does not configure: mu-bad: parameter 'p_reeval'"):
        register_family("broken", mpo, {"mu-bad": {"p_reeval": 2.0}})
    assert "broken" not in FAMILIES and "mu-bad" not in ALGORITHMS and "broken" not in PLUGINS


def test_an_archive_is_checked_and_made_json_ready():
    from iaes_jax.export import ExportError, champions, plugin_champions

    genome = np.arange(3, dtype=np.float32) / 3
    entry = {"region": np.int32(2), "paratope": np.float32([0.5, 1]), "visits": 4, "extra": np.float32(0.1),
             "champion": {"genome": genome, "fitness": np.asarray(np.float32(1.5))}, "hall_of_fame": []}
    (out,) = plugin_champions("p", [entry])
    assert out == {"region": 2, "paratope": [0.5, 1.0], "visits": 4, "extra": float(np.float32(0.1)),
                   "champion": {"genome": [float(g) for g in genome], "fitness": 1.5}, "hall_of_fame": []}
    assert json.loads(json.dumps(out)) == out
    for bad, expected in (
            ({"champions": []}, "family 'p': archive\\(state\\): expected a list of champions \\(dicts\\), got dict"),
            ([{"region": None}], "archive\\(state\\)\\[0\\]: expected the keys region, .*; missing paratope, visits, "
                                 "champion, hall_of_fame"),
            ([{**entry, "champion": {"fitness": 1.0}}], "\\[0\\].champion: expected a dict with a 'genome' \\[P\\]"),
            ([{**entry, "hall_of_fame": [genome]}], "\\[0\\].hall_of_fame\\[0\\]: expected a dict with a 'genome'"),
            ([entry, {**entry, "paratope": None}], "paratope: expected \\[E\\] numbers in every entry or null in every"),
            ([entry, {**entry, "champion": {"genome": genome[:2]}}], "genome: expected one size P in every entry, got "
                                                                      "\\[2, 3\\]"),
            ([{**entry, "extra": object()}], "\\[0\\].extra: expected numbers, arrays, lists, dicts or null, got object")):
        with pytest.raises(ExportError, match=expected):
            plugin_champions("p", bad)
    FAMILIES["no_archive"] = _copy(mpo, archive=None)
    try:
        with pytest.raises(ExportError, match="family 'no_archive': export knows the champions of iaes, one_plus_one "
                                              "and of a plugin family with an archive\\(state\\) function"):
            champions("no_archive", {})
    finally:
        FAMILIES.pop("no_archive")


def test_names_must_not_collide():
    with pytest.raises(ConfigError, match="the family name 'iaes' is taken .a built-in family.: choose another"):
        register_family("iaes", mpo)
    with pytest.raises(ConfigError, match="the family name 'offline_es' is taken"):
        register_family("offline_es", mpo)
    for taken in ("iaes-hof", "1+1"):
        with pytest.raises(ConfigError, match=re.escape(f"the algorithm name '{taken}' is taken (a built-in "
                                                        "algorithm)")):
            register_family("mine", mpo, {taken: {}})
    register_family("mu_plus_one", mpo)
    with pytest.raises(ConfigError, match="the algorithm name 'mu-plus-one' is taken .an algorithm of "
                                          "'mu_plus_one'."):
        register_family("other", mpo)
    with pytest.raises(ConfigError, match="the family name 'mu_plus_one' is taken .registered from "
                                          "examples.mu_plus_one"):
        register_family("mu_plus_one", mpo, {"mu-big": {"mu": 20}})
    with pytest.raises(ConfigError, match="expected a family name of letters"):
        register_family("mu plus one", mpo)
    assert set(FAMILIES) == {"one_plus_one", "iaes", "mu_plus_one"}


# ----------------------------------------------------------------------------
# runs: bit-identical alone and in a batch; sweeps, stores, rerun


@pytest.mark.slow
def test_a_run_is_the_same_alone_and_in_a_batch():
    register_family("mu_plus_one", mpo)
    mine = configure("mu-plus-one", {"mu": MU, "p_reeval": 0.3})
    other = configure("mu-plus-one", {"mu": MU, "p_reeval": 0.0, "parent_selection": "uniform", "sigma_init": 0.5})
    kwargs = dict(arena="webots_epuck", task="pt-oa", generations=GENERATIONS, steps=STEPS, seed=3)
    alone = iaes_jax.run(mine, replicates=2, **kwargs)
    again = iaes_jax.run(mine, replicates=2, **kwargs)
    mixed = iaes_jax.run([other, mine], replicates=3, **kwargs)
    rows = mixed.select(algorithm="mu-plus-one", p_reeval=0.3)[:2]
    for name, value in alone.records.items():
        _same(value, again.records[name])
        _same(value, mixed.records[name][rows])
    ran = alone.records["ran_champion"]
    assert ran[:, :MU].all() and (alone.records["n_antibodies"][:, :MU] == [1, 2, 3]).all()
    assert (alone.records["n_antibodies"][:, MU:] == MU).all() and np.isfinite(alone.records["estimate"]).all()
    state = alone.final_state(1)
    assert state["genomes"].shape == (MU, 42) and state["fitness"].shape == (MU,) and int(state["evaluated"]) == MU
    assert float(state["fitness"].max()) == float(alone.records["estimate"][1, -1])


TINY = f"""
name = "tiny_plugin"
arena = "webots_epuck"
task = "pt-oa"
generations = {GENERATIONS}
replicates = 2
seed = 3
steps = {STEPS}

[[algorithms]]
name = "mu"
algorithm = "mu-plus-one"
params = {{ mu = {MU} }}
"""


@pytest.mark.slow
def test_a_store_rebuilds_its_plugin_from_the_sweep_key(tmp_path, capsys):
    spec = parse_sweep('plugins = ["examples.mu_plus_one"]\n' + TINY, "tiny.toml")
    assert spec.plugins == ["examples.mu_plus_one"] and spec.resolved()["plugins"] == ["examples.mu_plus_one"]
    assert PLUGINS["mu_plus_one"].source == "sweep file tiny.toml"
    manifest = run_sweep(spec, tmp_path / "store", progress=False)
    assert manifest["status"] == "complete" and manifest["groups"][0]["family"] == "mu_plus_one"
    (plugin,) = manifest["plugins"]
    assert plugin["module"] == "examples.mu_plus_one" and plugin["algorithms"] == ["mu-plus-one"]
    assert plugin["sha256"] and Path(plugin["file"]).name == "mu_plus_one.py"
    for table in (FAMILIES, ALGORITHMS, PLUGINS):  # a fresh process: nothing registered yet
        table.pop("mu_plus_one", None), table.pop("mu-plus-one", None)
    identical, fields, run = rerun(tmp_path / "store", 1)
    assert identical and all(fields.values()) and run["algorithm"] == "mu-plus-one"
    store = open_store(tmp_path / "store")
    assert store.family(1) == "mu_plus_one" and store.final_state(1)["genomes"].shape == (MU, 42)
    # `iaes export` of a plugin's run: the family's archive(state)
    assert main(["export", str(tmp_path / "store"), "1", "--out", str(tmp_path / "run1.json")]) == 0
    assert "run 1: mu, replicate 1: 1 entry(ies) of the mu_plus_one family's archive" in capsys.readouterr().out
    document = json.loads((tmp_path / "run1.json").read_text())
    state, best = store.final_state(1), int(np.argmax(store.final_state(1)["fitness"]))
    (entry,) = document["champions"]
    assert document["run"]["family"] == "mu_plus_one" and entry["region"] is None and entry["paratope"] is None
    assert entry["champion"]["slot"] == best and entry["champion"]["sigma"] == float(state["sigma"])
    assert np.float32(entry["champion"]["genome"]).tobytes() == state["genomes"][best].tobytes()
    assert [a["slot"] for a in entry["hall_of_fame"]] == [m for m in range(MU) if m != best]
    assert [a["fitness"] for a in entry["hall_of_fame"]] == [float(state["fitness"][m]) for m in range(MU) if m != best]
    assert main(["export", str(tmp_path / "store"), "1", "--format", "webots", "--out", str(tmp_path / "mu")]) == 0
    assert json.loads((tmp_path / "mu" / "iaes_export.json").read_text())["champions"] == document["champions"]


@pytest.mark.slow
def test_a_store_of_a_python_registration_says_what_to_import(tmp_path, capsys):
    register_family("mu_plus_one", mpo)
    spec = parse_sweep(TINY, "tiny.toml")
    assert spec.plugins == [] and "plugins" not in spec.resolved()  # fingerprints without plugins unchanged
    run_sweep(spec, tmp_path / "store", progress=False)
    for table in (FAMILIES, ALGORITHMS, PLUGINS):
        table.pop("mu_plus_one", None), table.pop("mu-plus-one", None)
    with pytest.raises(SpecError) as info:
        rerun(tmp_path / "store", 0)
    message = str(info.value)
    assert "unknown algorithm 'mu-plus-one'" in message
    assert "plugin families 'mu_plus_one' from module examples.mu_plus_one (registered by python)" in message
    assert "iaes_jax.register_family" in message
    assert main(["rerun", str(tmp_path / "store"), "0"]) == 2
    assert "unknown algorithm 'mu-plus-one'" in capsys.readouterr().err
    register_family("mu_plus_one", mpo)
    assert rerun(tmp_path / "store", 0)[0]


# ----------------------------------------------------------------------------
# the sweep-file key, IAES_PLUGINS and entry points


def test_the_example_sweep_validates():
    spec = load_sweep(EXAMPLE_SWEEP)
    assert spec.plugins == ["examples.mu_plus_one"]
    assert [c.name for c in spec.configs] == ["mu-plus-one", "iaes", "one-plus-one"]
    assert [c.family for c in spec.configs] == ["mu_plus_one", "iaes", "one_plus_one"]
    assert (spec.generations, spec.replicates, len(spec.runs)) == (200, 10, 30)


@pytest.mark.parametrize("value, expected", [
    ('"examples.mu_plus_one"', "key 'plugins': expected a list of module names (strings)"),
    ('["no_such_plugin_module"]', "key 'plugins[0]': cannot import 'no_such_plugin_module'"),
    ('["examples"]', "key 'plugins[0]': register_family('examples'): examples does not follow the family protocol"),
    ('["examples/mu_plus_one.py"]', "key 'plugins[0]': expected a module name such as 'examples.mu_plus_one'"),
])
def test_bad_plugins_keys(value, expected):
    with pytest.raises(SpecError, match=re.escape(expected)):
        parse_sweep(f"plugins = {value}\n" + TINY, "tiny.toml")


def test_a_module_beside_the_command_is_found(tmp_path, monkeypatch):
    """Module names are looked up on sys.path, then in the current folder (as ``python -m`` has it)."""
    package = tmp_path / "my_plugins"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "copied.py").write_text('from examples.mu_plus_one import *  # noqa\n'
                                       'FAMILY = "copied"\nALGORITHMS = {"copied-mu": {"mu": 4}}\n')
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    monkeypatch.delitem(sys.modules, "my_plugins", raising=False)
    assert algos.load_plugin("my_plugins.copied") == ("copied-mu",)
    assert str(tmp_path) == sys.path[-1] and PLUGINS["copied"].module == "my_plugins.copied"
    assert dict(configure("copied-mu").capacities) == {"mu": 4}
    for name in ("my_plugins", "my_plugins.copied"):
        sys.modules.pop(name, None)


def _entry_points(monkeypatch, *points):
    import importlib.metadata

    def entry_points(**select):
        assert select == {"group": ENTRY_POINT_GROUP}
        return [EntryPoint(name, value, ENTRY_POINT_GROUP) for name, value in points]

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    algos._LOADED = False


def test_an_installed_plugin_appears_in_iaes_params(monkeypatch, capsys):
    _entry_points(monkeypatch, ("mu_plus_one", "examples.mu_plus_one"))
    assert main(["params"]) == 0
    out = capsys.readouterr().out
    line = next(line for line in out.splitlines() if line.startswith("mu-plus-one"))
    assert line.split()[:3] == ["mu-plus-one", "mu_plus_one", "-"]
    assert "plugin examples.mu_plus_one (entry point mu_plus_one = examples.mu_plus_one)" in line
    assert main(["params", "mu-plus-one"]) == 0
    out = capsys.readouterr().out
    assert "parent_selection  tournament" in out and "one of tournament, uniform" in out
    assert "mu                10" in out


def test_a_broken_plugin_is_one_warning_and_the_others_load(monkeypatch):
    _entry_points(monkeypatch, ("gone", "no_such_plugin_module"), ("examples", "examples"),
                  ("mu_plus_one", "examples.mu_plus_one"))
    with pytest.warns(PluginWarning) as caught:
        assert configure("mu-plus-one").family == "mu_plus_one"
    messages = [str(w.message) for w in caught]
    assert len(messages) == 2 and all("\n" not in m for m in messages)
    assert messages[0].startswith("iaes_jax: plugin 'gone' not loaded (entry point gone = no_such_plugin_module, "
                                  f"group {ENTRY_POINT_GROUP}): ModuleNotFoundError: No module named")
    assert messages[1].startswith("iaes_jax: plugin 'examples' not loaded") and "missing ask" in messages[1]
    assert "gone" not in FAMILIES and "examples" not in FAMILIES


def test_iaes_plugins_names_modules_to_load(monkeypatch, capsys):
    _entry_points(monkeypatch)
    monkeypatch.setenv("IAES_PLUGINS", " examples.mu_plus_one , ")
    assert main(["params"]) == 0
    assert "plugin examples.mu_plus_one (IAES_PLUGINS)" in capsys.readouterr().out
    algos._LOADED = False
    for table in (FAMILIES, ALGORITHMS, PLUGINS):
        table.pop("mu_plus_one", None), table.pop("mu-plus-one", None)
    monkeypatch.setenv("IAES_PLUGINS", "no_such_plugin_module")
    assert main(["params", "mu-plus-one"]) == 2  # the command line says a plugin warning on one line
    warning, error = capsys.readouterr().err.splitlines()
    assert warning.startswith("iaes params: warning: IAES_PLUGINS: plugin 'no_such_plugin_module': cannot import "
                              "'no_such_plugin_module': No module named")
    assert error.startswith("iaes params: error: unknown algorithm 'mu-plus-one'")
    algos._LOADED = False
    with pytest.warns(PluginWarning, match="IAES_PLUGINS: plugin 'no_such_plugin_module': cannot import"):
        algos.load_plugins()


def test_the_store_manifest_is_plain_json(tmp_path):
    """The provenance a store keeps of its plugins reads back with json alone."""
    spec = parse_sweep('plugins = ["examples.mu_plus_one"]\n' + TINY, "tiny.toml")
    from iaes_jax.sweep.runner import build_manifest

    manifest = json.loads(json.dumps(build_manifest(spec, 4)))
    assert manifest["plugins"][0]["registered_by"] == "sweep file tiny.toml"
    assert manifest["sweep"]["plugins"] == ["examples.mu_plus_one"]


# ----------------------------------------------------------------------------
# the documentation


def _blocks(path: Path, kind: str) -> list[str]:
    return re.findall(rf"```{kind}\n(.*?)```", path.read_text(), re.S)


def test_the_readme_and_the_guide_run_the_example():
    """The README's plugin commands are the guide's, they name the example's files, and the
    guide's Python and TOML blocks are valid."""
    guide = ROOT / "docs" / "extending.md"
    readme = [c for block in _blocks(ROOT / "README.md", "bash") for c in block.splitlines() if "mu_plus_one" in c]
    (commands,) = _blocks(guide, "bash")
    assert readme[:2] == commands.splitlines()
    assert "sweep examples/mu_plus_one_vs_iaes.toml --out results/mu_plus_one" in readme[0]
    assert "compare results/mu_plus_one --by algorithm" in readme[1]
    assert readme[2] == "IAES_PLUGINS=examples.mu_plus_one .venv/bin/python -m iaes_jax params mu-plus-one"
    for block in _blocks(guide, "python"):
        compile(textwrap.dedent(block), str(guide), "exec")
    import tomllib

    (entry_point,) = _blocks(guide, "toml")
    assert tomllib.loads(entry_point)["project"]["entry-points"][ENTRY_POINT_GROUP] == {
        "mu_plus_one": "my_package.mu_plus_one"}
