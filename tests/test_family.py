"""The algorithm family protocol (iaes_jax/algos/family.py): every registered module follows it,
the Params arrays come from the Param table, and the offline baseline is configurable but not a family."""
from __future__ import annotations

import inspect
import types

import jax.numpy as jnp
import numpy as np
import pytest

import iaes_jax
from iaes_jax.algos import ALGORITHMS, BASELINES, FAMILIES, ONLINE, ConfigError, configure, iaes, one_plus_one
from iaes_jax.algos.family import FUNCTIONS, TABLES, TYPES, Configurable, Family, problems
from iaes_jax.algos.params import Param, family_keys
from iaes_jax.lifelong import run_params


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_each_family_follows_the_protocol(name):
    module = FAMILIES[name]
    assert problems(module) == []
    for member in TABLES:
        table = getattr(module, member)
        assert isinstance(table, dict) and all(isinstance(p, Param) for p in table.values()), member
    for member in TYPES:
        assert inspect.isclass(getattr(module, member)), member
    for member in FUNCTIONS:
        assert inspect.isfunction(getattr(module, member)), member
    assert module.Params._fields == family_keys(module.PARAMS)
    assert set(module.PARAMS).isdisjoint(module.CAPACITIES)
    configs = [configure(n) for n, (family, _) in ALGORITHMS.items() if family == name]
    static = module.make_static([c.params for c in configs], dict(configs[0].capacities), 42, 4, 20)
    assert isinstance(static, module.Static) and static.genome_size == 42 and hash(static) == hash(static)


def test_the_registries():
    assert set(FAMILIES) == {"one_plus_one", "iaes"} and ONLINE == tuple(FAMILIES)
    assert set(BASELINES) == {"offline_es"} and set(BASELINES).isdisjoint(FAMILIES)
    assert {family for family, _ in ALGORITHMS.values()} == set(FAMILIES) | set(BASELINES)
    for module in BASELINES.values():
        assert problems(module, Configurable) == []
        assert "missing init" in problems(module)  # not a family
    config = configure("offline-es", {"population": 4})
    assert config.family == "offline_es" and config.params == {"budget": 1.0, "population": 4}
    with pytest.raises(ConfigError, match="'offline-es' is an offline baseline, not an online algorithm"):
        iaes_jax.run(config)


def test_problems_names_what_is_wrong():
    broken = types.SimpleNamespace(**{name: getattr(one_plus_one, name) for name in TABLES + TYPES + FUNCTIONS})
    assert problems(broken) == []
    del broken.champion
    broken.tell = lambda state, choice, fitness, keys, params: None
    broken.Params = one_plus_one.Params(*[0] * 5)
    broken.CAPACITIES = {"k": 1}
    assert problems(broken) == [
        "missing champion", "CAPACITIES: expected a table of Param", "Params: expected a class",
        "tell: expected arguments (state, choice, fitness, keys, params, static), got (state, choice, fitness, keys, "
        "params)"]
    assert problems(types.SimpleNamespace(**{**vars(broken), "Params": iaes.Params, "champion": iaes.champion,
                                             "tell": iaes.tell, "CAPACITIES": {}})) == [
        "Params: expected the fields sigma_init, sigma_min, sigma_max, weight_bound, p_reeval (the PARAMS keys in "
        "order, less recovery_steps)"]
    with pytest.raises(TypeError):
        problems(one_plus_one, Param)
    assert Configurable in Family.__mro__  # a family is configurable too


def test_the_optional_members_are_checked_where_present():
    """ACTS and inert (when each parameter can act) may be left out; where present they are checked."""
    bare = types.SimpleNamespace(**{k: getattr(iaes, k) for k in TABLES + TYPES + FUNCTIONS})
    assert problems(bare) == []
    assert problems(types.SimpleNamespace(**vars(bare), ACTS={"epsilon": 3})) == ["ACTS: expected a table {key: text}"]
    assert problems(types.SimpleNamespace(**vars(bare), inert=lambda config: {})) == [
        "inert: expected a function with arguments (values, capacities) or (values, capacities, generations)"]
    assert problems(types.SimpleNamespace(**vars(bare), inert=lambda values, capacities, generations: {})) == []
    assert problems(types.SimpleNamespace(**vars(bare), ACTS=iaes.ACTS, inert=iaes.inert)) == []


def _arrays(params) -> dict:
    return {k: (np.asarray(v).dtype.name, np.asarray(v).item()) for k, v in params._asdict().items()}


F, I, B = "float32", "int32", "bool"
IAES_DEFAULTS = {
    "epsilon": (F, 0.45), "C0": (F, 10.0), "C_cap": (F, 100.0), "R_max": (F, 20.0), "lambda_ch": (I, 5),
    "lambda_mut": (I, 10), "alpha": (F, 0.3), "beta": (F, 3.0), "eta": (F, -0.6), "hof_size": (I, 1),
    "select": (I, 0), "new_region_genome": (I, 0), "champion_estimate": (I, 0), "use_concentration": (B, True),
    "use_resource": (B, True), "reselect": (I, 0), "degrade_min_window": (I, 2), "promoted_concentration": (I, 0),
    "sigma_init": (F, 1.0), "sigma_min": (F, 0.01), "sigma_max": (F, 4.0),
    "weight_bound": (F, 4.0), "p_reeval": (F, 0.2),
}


def _as_float32(expected: dict) -> dict:
    return {k: (d, float(np.float32(v)) if d == F else v) for k, (d, v) in expected.items()}


def test_make_params_gives_the_arrays_of_the_param_table():
    """The arrays the hand-written make_params of each family gave before the protocol."""
    assert _arrays(iaes.make_params(configure("iaes").params)) == _as_float32(IAES_DEFAULTS)
    assert _arrays(iaes.make_params(configure("iaes-hof").params)) == _as_float32({**IAES_DEFAULTS,
                                                                                   "hof_size": (I, 8)})
    assert _arrays(one_plus_one.make_params(configure("one-plus-one").params)) == _as_float32({
        k: IAES_DEFAULTS[k] for k in ("sigma_init", "sigma_min", "sigma_max", "weight_bound", "p_reeval")})
    mixed = configure("iaes-hof", {"epsilon": np.inf, "C0": 4, "R_max": "inf", "eta": -np.inf, "lambda_ch": 3.0,
                                   "hof_size": 4, "hof_capacity": 4, "select": "stimulation",
                                   "new_region_genome": "copy", "champion_estimate": "last",
                                   "use_concentration": "off", "use_resource": False, "p_reeval": 1,
                                   "recovery_steps": "2", "sigma_init": 0.5})
    assert _arrays(iaes.make_params(mixed.params)) == _as_float32({
        **IAES_DEFAULTS, "epsilon": (F, np.inf), "C0": (F, 4.0), "C_cap": (F, 40.0), "R_max": (F, np.inf),
        "eta": (F, -np.inf), "lambda_ch": (I, 3), "hof_size": (I, 4), "select": (I, 1), "new_region_genome": (I, 1),
        "champion_estimate": (I, 1), "use_concentration": (B, False), "use_resource": (B, False),
        "p_reeval": (F, 1.0), "sigma_init": (F, 0.5)})
    for leaf in iaes.make_params(mixed.params):
        assert isinstance(leaf, jnp.ndarray) and leaf.shape == () and not leaf.weak_type
    assert mixed.params["recovery_steps"] == 2  # a parameter of the configuration, read by the evaluation
    evaluation = run_params(mixed).evaluation
    assert _arrays(evaluation) == {"recovery_steps": (I, 2)} and evaluation.recovery_steps.shape == ()


@pytest.mark.parametrize("name", sorted(FAMILIES) + sorted(BASELINES))
def test_validate_returns_a_new_dict(name):
    module = FAMILIES.get(name) or BASELINES[name]
    algorithm = next(n for n, (f, _) in ALGORITHMS.items() if f == name)
    config = configure(algorithm)
    values = {**config.params, **({"C_cap": None} if "C_cap" in config.params else {})}
    before = dict(values)
    out = module.validate(values, dict(config.capacities), "here")
    assert values == before and out is not values
    assert out == config.params
