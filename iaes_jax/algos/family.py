"""The algorithm family protocol: what a family module must provide, and nothing else.

A *family* is a module of pure functions on array pytrees (``one_plus_one``,
``iaes``); the named algorithms users pick (``iaes``, ``iaes-hof``, ...) are
presets of a family (see :mod:`iaes_jax.algos`). Everything outside a family
(``configure``, ``batch``, ``lifelong``) uses it only through the members below:

================ ========== ==================================================
member           kind       what it is
================ ========== ==================================================
``PARAMS``       table      ``{key: Param}``: every array parameter and switch
``CAPACITIES``   table      ``{key: Param}``: the static sizes (may be empty)
``Params``       type       NamedTuple of 0-d arrays, one field per ``PARAMS`` key, same order,
                            less ``params.EVALUATION`` (``recovery_steps``: the evaluation reads it)
``Static``       type       frozen dataclass (hashable): capacities and sizes
``State``        type       NamedTuple pytree: the run's algorithm state
``Choice``       type       NamedTuple: what ``ask`` decided, carried to ``tell``
``validate``     function   ``(values, capacities, where) -> values``
``make_params``  function   ``(values) -> Params``
``make_static``  function   ``(configs, capacities, genome_size, epitope_size, steps) -> Static``
``init``         function   ``(keys, params, static) -> State``
``ask``          function   ``(state, epitope, keys, params, static) -> (State, Choice, genome [P])``
``tell``         function   ``(state, choice, fitness, keys, params, static) -> (State, Decision)``
``champion``     function   ``(state, epitope, params, static) -> genome [P]``
================ ========== ==================================================

Three members are optional: ``ACTS`` (``{key: text}``, when each parameter can act,
printed by ``iaes params``), ``inert`` (``(values, capacities) -> {key: Inert}``, or
``(values, capacities, generations)`` with ``generations`` None when not known:
for one validated configuration, the parameters that cannot change a record or
can only through a rare path, each with its reason; ``iaes sweep --dry-run`` warns
when a grid varies one; :mod:`.reach` holds the built-in families' rules) and
``archive`` (``(state) -> list of dicts``: what a run has learned, from its flat final
state ``{'pose': [3], '<field path>': numpy array}``, as the champions of
``iaes export``; see :func:`iaes_jax.export.plugin_champions`).

The offline baselines are not families: they have a parameter table (and its
``validate``) so that sweep files can name them, and nothing else; they follow
:class:`Configurable` only. :func:`problems` checks a module against either
protocol at run time (the tests pin every registered module with it, and
:func:`iaes_jax.algos.register_family` refuses a plugin with problems; see
``docs/extending.md``).
"""
from __future__ import annotations

import inspect
from typing import Any, Mapping, Protocol

import jax

from .common import Decision, GenerationKeys
from .params import EVALUATION, Param, family_keys


class Configurable(Protocol):
    """What :func:`iaes_jax.algos.configure` needs of a module: its tables and their check."""

    PARAMS: Mapping[str, Param]
    CAPACITIES: Mapping[str, Param]

    def validate(self, values: dict, capacities: dict, where: str) -> dict:
        """Cross-parameter checks on resolved ``values`` (each already in range) and resolved
        ``capacities``: a new dict with derived defaults filled in (the input is not modified),
        or a :class:`~.params.ConfigError` naming ``where``."""
        ...


class FamilyStatic(Protocol):
    """What every family's ``Static`` is: a frozen, hashable dataclass (one compile per value)
    that knows at least the genome size P."""

    @property
    def genome_size(self) -> int: ...

    def __hash__(self) -> int: ...


class Family(Configurable, Protocol):
    """An online learning algorithm, pure and branch-free, on unbatched shapes (``vmap`` adds
    the run axis). One generation is ``ask`` (which genome runs), an evaluation of T control
    steps outside the family, then ``tell`` (the update with the measured fitness)."""

    Params: type  # NamedTuple of arrays, fields = PARAMS keys in order
    Static: type  # frozen dataclass, a FamilyStatic
    State: type  # NamedTuple pytree
    Choice: type  # NamedTuple pytree

    def make_params(self, values: dict) -> Any:
        """The ``Params`` of one validated configuration (see :func:`~.params.param_arrays`)."""
        ...

    def make_static(self, configs: list[dict], capacities: dict, genome_size: int, epitope_size: int,
                    steps: int) -> FamilyStatic:
        """The ``Static`` of a batch of validated configurations that share ``capacities``."""
        ...

    def init(self, keys: GenerationKeys, params: Any, static: Any) -> Any:
        """The ``State`` before generation 0, drawn from generation 0's keys."""
        ...

    def ask(self, state: Any, epitope: jax.Array, keys: GenerationKeys, params: Any,
            static: Any) -> tuple[Any, Any, jax.Array]:
        """``(state, choice, genome [P])``: the genome to evaluate for ``epitope [E]``."""
        ...

    def tell(self, state: Any, choice: Any, fitness: jax.Array, keys: GenerationKeys, params: Any,
             static: Any) -> tuple[Any, Decision]:
        """``(state, decision)``: the update with the measured ``fitness []`` of ``choice``."""
        ...

    def champion(self, state: Any, epitope: jax.Array, params: Any, static: Any) -> jax.Array:
        """``genome [P]``: what the run has learned for ``epitope [E]`` (no update)."""
        ...


OPTIONAL = ("ACTS", "inert", "archive")  # see the module docstring
INERT_ARGUMENTS = (["values", "capacities"], ["values", "capacities", "generations"])
TABLES = ("PARAMS", "CAPACITIES")
TYPES = ("Params", "Static", "State", "Choice")
FUNCTIONS = ("validate", "make_params", "make_static", "init", "ask", "tell", "champion")


def _arguments(function) -> list[str]:
    return [p.name for p in inspect.signature(function).parameters.values() if p.name != "self"]


def problems(module, protocol: type = Family) -> list[str]:
    """What keeps ``module`` from following ``protocol`` (:class:`Family` or :class:`Configurable`):
    missing members, members of the wrong kind (a table of ``Param``, a class, a function with the
    protocol's argument names; the optional ``ACTS`` a table of text, ``inert`` a function of
    ``(values, capacities)`` or ``(values, capacities, generations)``, ``archive`` one of
    ``(state)``), a ``PARAMS`` without the evaluation's keys (``recovery_steps``) or sharing keys
    with ``CAPACITIES``, a ``Params`` whose fields are not the ``PARAMS`` keys in order less the
    evaluation's. Empty when it follows it."""
    if protocol is Family:
        tables, types, functions = TABLES, TYPES, FUNCTIONS
    elif protocol is Configurable:
        tables, types, functions = TABLES, (), ("validate",)
    else:
        raise TypeError(f"expected Family or Configurable, got {protocol!r}")
    found = []
    for name in tables + types + functions:
        if not hasattr(module, name):
            found.append(f"missing {name}")
    for name in tables:
        table = getattr(module, name, None)
        if table is not None and not (isinstance(table, Mapping) and all(isinstance(p, Param) for p in table.values())):
            found.append(f"{name}: expected a table of Param")
    for name in types:
        if hasattr(module, name) and not inspect.isclass(getattr(module, name)):
            found.append(f"{name}: expected a class")
    for name in functions:
        member = getattr(module, name, None)
        if member is None:
            continue
        if not inspect.isfunction(member):
            found.append(f"{name}: expected a function")
        elif _arguments(member) != _arguments(getattr(protocol, name)):
            found.append(f"{name}: expected arguments ({', '.join(_arguments(getattr(protocol, name)))}), "
                         f"got ({', '.join(_arguments(member))})")
    if protocol is Family and isinstance(getattr(module, "PARAMS", None), Mapping):
        for key in EVALUATION:
            if key not in module.PARAMS:  # the evaluation reads it (params.COMMON has it)
                found.append(f"PARAMS: expected the key {key} (the evaluation reads it; see params.COMMON)")
        if isinstance(getattr(module, "CAPACITIES", None), Mapping) and set(module.PARAMS) & set(module.CAPACITIES):
            found.append("CAPACITIES: expected keys that are not in PARAMS, got "
                         + ", ".join(sorted(set(module.PARAMS) & set(module.CAPACITIES))))
    if protocol is Family and inspect.isclass(getattr(module, "Params", None)) and hasattr(module, "PARAMS"):
        if tuple(getattr(module.Params, "_fields", ())) != family_keys(module.PARAMS):
            found.append("Params: expected the fields " + ", ".join(family_keys(module.PARAMS))
                         + " (the PARAMS keys in order, less " + ", ".join(EVALUATION) + ")")
    acts = getattr(module, "ACTS", None)
    if protocol is Family and acts is not None and not (
            isinstance(acts, Mapping) and all(isinstance(t, str) for t in acts.values())):
        found.append("ACTS: expected a table {key: text}")
    inert = getattr(module, "inert", None)
    if protocol is Family and inert is not None and not (
            inspect.isfunction(inert) and _arguments(inert) in INERT_ARGUMENTS):
        found.append("inert: expected a function with arguments (values, capacities) or (values, capacities, "
                     "generations)")
    archive = getattr(module, "archive", None)
    if protocol is Family and archive is not None and not (
            inspect.isfunction(archive) and _arguments(archive) == ["state"]):
        found.append("archive: expected a function with arguments (state)")
    static = getattr(module, "Static", None)
    if protocol is Family and inspect.isclass(static):
        params = getattr(static, "__dataclass_params__", None)
        if params is None or not params.frozen:
            found.append("Static: expected a frozen dataclass")
        elif "genome_size" not in getattr(static, "__dataclass_fields__", {}):
            found.append("Static: expected a field genome_size")
    return found
