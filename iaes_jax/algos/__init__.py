"""The learning algorithms and their configurations.

Two *families*, each a module that follows the family protocol
(:mod:`.family`: parameter tables, ``Params`` / ``Static`` / ``State`` types and
pure ``validate`` / ``make_params`` / ``make_static`` / ``init`` / ``ask`` /
``tell`` / ``champion`` functions): ``one_plus_one`` (the (1+1)-online EA) and
``iaes`` (iAES and iAES-HoF). ``FAMILIES`` holds them. The offline baseline
``offline_es`` is not a family: it has a parameter table only, so that sweep
files can name it, and sits in ``BASELINES``. The named algorithms users pick are
presets of a family or a baseline:

=============== ============== ==================
name            family         preset
=============== ============== ==================
one-plus-one    one_plus_one   (alias ``1+1``)
iaes            iaes           ``hof_size = 1``
iaes-hof        iaes           ``hof_size = 8``
offline-es      offline_es     (the offline baseline, in ``BASELINES``; sweeps only)
=============== ============== ==================

:func:`configure` turns a name and overrides into a validated :class:`AlgoConfig`;
nothing is compiled until it runs. :func:`when_acts` says when each parameter can act,
:func:`inert_parameters` which cannot (or only rarely) in one configuration. What the algorithms do, step by step, with
each parameter's provenance and when it can act: ``docs/algorithms.md``.

Plugins (``docs/extending.md``): :func:`register_family` adds a family from outside
the package, checked against the protocol, and its algorithm names. Families are
also found, once, when an algorithm is first looked up (:func:`load_plugins`): the
installed packages' entry points of the group ``iaes_jax.families`` and the modules
named in ``IAES_PLUGINS``; a sweep file's ``plugins`` key imports its own
(:func:`load_plugin`). ``PLUGINS`` says where each plugin family came from.
"""
from __future__ import annotations

import importlib
import os
import re
import sys
import warnings
from dataclasses import dataclass

from . import iaes, offline_es, one_plus_one
from .family import Configurable, Family, problems
from .params import ConfigError, resolve
from .reach import Inert

FAMILIES: dict[str, Family] = {"one_plus_one": one_plus_one, "iaes": iaes}  # online: init / ask / tell
BASELINES: dict[str, Configurable] = {"offline_es": offline_es}  # offline: a parameter table only
ONLINE = tuple(FAMILIES)  # the built-in online families (plugins add to FAMILIES, not to this)
ALGORITHMS = {
    "one-plus-one": ("one_plus_one", {}),
    "iaes": ("iaes", {"hof_size": 1}),
    "iaes-hof": ("iaes", {"hof_size": 8}),
    "offline-es": ("offline_es", {}),  # the offline baseline, for sweep files (run by iaes_jax.baselines)
}
ALIASES = {"1+1": "one-plus-one", "oneplusone": "one-plus-one", "one_plus_one": "one-plus-one",
           "iaes_hof": "iaes-hof"}


BUILTIN_ALGORITHMS = frozenset(ALGORITHMS) | frozenset(ALIASES)


def _module(family: str) -> Configurable:
    """The module of a family (``FAMILIES``) or of an offline baseline (``BASELINES``)."""
    return FAMILIES[family] if family in FAMILIES else BASELINES[family]


@dataclass(frozen=True)
class AlgoConfig:
    """A validated algorithm configuration: its name, family, parameters and capacities.

    ``family`` is a key of ``FAMILIES`` (an online algorithm) or of ``BASELINES``."""

    name: str
    family: str
    values: tuple[tuple[str, object], ...]  # every parameter, defaults filled in
    capacities: tuple[tuple[str, int], ...] = ()  # static sizes (iaes: max_regions, hof_capacity)

    @property
    def params(self) -> dict:
        return dict(self.values)

    @property
    def module(self):
        """The family module (a :class:`~.family.Family`), or the baseline's parameter module."""
        return _module(self.family)


def canonical_name(name: str) -> str:
    """The algorithm name ``name`` (or its alias) as a key of ``ALGORITHMS``, plugins loaded first
    (:func:`load_plugins`); a :class:`ConfigError` listing the known names otherwise."""
    load_plugins()
    name = ALIASES.get(name, name)
    if name not in ALGORITHMS:
        raise ConfigError(f"unknown algorithm '{name}': expected one of {', '.join(ALGORITHMS)}")
    return name


def configure(name: str, overrides: dict | None = None, where: str | None = None,
              strict: bool = False) -> AlgoConfig:
    """Validate ``overrides`` (parameter or capacity keys -> values) on the preset ``name`` (whose
    own values, parameters or capacities, the overrides replace).

    Raises :class:`ConfigError` naming ``where`` (default: the algorithm), the key and what
    was expected, for an unknown algorithm, an unknown key or an out-of-range value.
    ``strict`` (sweep files): values must have their own type, no strings parsed as numbers
    or switches, no ``8.0`` for an integer (see :mod:`.params`)."""
    name = canonical_name(name)
    family, preset = ALGORITHMS[name]
    module = _module(family)
    where = where or name
    overrides = {**preset, **dict(overrides or {})}  # a preset may set capacities too (a plugin's may)
    capacity_defs = module.CAPACITIES
    capacities = resolve(capacity_defs, {k: overrides.pop(k) for k in list(overrides) if k in capacity_defs}, where,
                         strict)
    values = module.validate(resolve(module.PARAMS, overrides, where, strict), capacities, where)
    return AlgoConfig(name, family, tuple(values.items()), tuple(capacities.items()))


def _definitions(name: str) -> dict:
    module = _module(ALGORITHMS[canonical_name(name)][0])
    return {**module.PARAMS, **module.CAPACITIES}


def parameter_table(name: str) -> list[tuple[str, object, str]]:
    """``(key, default, doc)`` for every parameter and capacity of an algorithm."""
    config = configure(name)
    defaults = {**config.params, **dict(config.capacities)}
    return [(key, defaults[key], d.doc) for key, d in _definitions(name).items()]


def configure_each(names: list[str], overrides: dict, where: str = "overrides") -> list[AlgoConfig]:
    """One validated config per online algorithm name; each override goes to every algorithm that
    has the key (``iaes run --algo A --algo B --set KEY=VALUE``). An override no algorithm has, or
    an offline baseline's name, is a :class:`ConfigError` naming ``where``."""
    names = [canonical_name(n) for n in names]
    for n in names:
        if ALGORITHMS[n][0] not in FAMILIES:
            raise ConfigError(f"--algo {n}: an offline baseline: use `iaes baseline` or name it in a sweep file")
    keys = {n: {k for k, _, _ in parameter_table(n)} for n in names}
    for key in overrides:
        if not any(key in keys[n] for n in names):
            known = sorted(set().union(*keys.values()))
            raise ConfigError(f"{where}: unknown parameter '{key}' for {', '.join(names)}: expected one of "
                              f"{', '.join(known)}")
    return [configure(n, {k: v for k, v in overrides.items() if k in keys[n]}) for n in names]


def when_acts(name: str) -> dict[str, str]:
    """When each parameter and capacity of an algorithm can act, as its family's optional ``ACTS``
    says (docs/algorithms.md sections 2.3, 3.11): ``{key: text}``, empty for a family without it."""
    return dict(getattr(_module(ALGORITHMS[canonical_name(name)][0]), "ACTS", None) or {})


def inert_parameters(config: AlgoConfig, generations: int | None = None) -> dict[str, Inert]:
    """The parameters of ``config`` that cannot change a record (``Inert.level == 'inert'``) or can
    only through a rare path (``'rare'``), each with the reason: its family's optional ``inert``
    (docs/algorithms.md section 3.11), told the run's ``generations`` when given and when it takes
    them; empty for a family without it."""
    import inspect

    rules = getattr(config.module, "inert", None)
    if rules is None:
        return {}
    known = {} if generations is None or "generations" not in inspect.signature(rules).parameters else {
        "generations": generations}
    return dict(rules(config.params, dict(config.capacities), **known))


def parameter_ranges(name: str) -> dict[str, str]:
    """What each parameter and capacity of an algorithm accepts (its range or choices), as
    validation says it: ``{'epsilon': 'a number > 0', 'select': 'one of nearest, stimulation', ...}``."""
    def inf(d):
        return "" if not d.allow_inf else (" or inf" if d.lo is not None else " or +-inf")
    return {key: d.accepts() + inf(d) for key, d in _definitions(name).items()}


# ----------------------------------------------------------------------------
# plugins: families from outside the package (docs/extending.md)

ENTRY_POINT_GROUP = "iaes_jax.families"
PLUGINS_VARIABLE = "IAES_PLUGINS"  # comma-separated module names, loaded with the entry points


@dataclass(frozen=True)
class Plugin:
    """Where a plugin family came from: its module's name and file, its algorithm names and
    who registered it (``'python'``, ``'entry point NAME = VALUE (DIST)'``, ``'IAES_PLUGINS'``,
    ``'sweep file FILE'``)."""

    family: str
    module: str
    file: str | None
    algorithms: tuple[str, ...]
    source: str


PLUGINS: dict[str, Plugin] = {}  # family -> Plugin, for the families registered from outside
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
_ALGORITHM_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")


class PluginWarning(UserWarning):
    """An installed plugin (entry point) or an ``IAES_PLUGINS`` module that could not be loaded."""


def register_family(name: str, module, algorithms: dict | None = None, source: str = "python") -> tuple[str, ...]:
    """Add the family ``module`` (a module object, or the dotted name of one to import) as
    ``FAMILIES[name]`` and its algorithm names to ``ALGORITHMS``: ``{algorithm: preset
    overrides}`` from ``algorithms``, else the module's own ``ALGORITHMS`` table, else
    ``{name with '-' for '_': {}}``. Returns the algorithm names.

    The module is checked against the family protocol (:func:`.family.problems`) and every
    preset is configured once; a :class:`ConfigError` lists what is missing or wrong, and
    nothing is registered then. A family or algorithm name that is already taken (a built-in,
    an alias, another plugin) is refused; registering the same module again under the same
    name and names is a no-op."""
    where = f"register_family('{name}')"
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ConfigError(f"{where}: expected a family name of letters, digits and '_' (starting with a letter)")
    if isinstance(module, str):
        module = _import(module, where)
    found = problems(module)
    if found:
        label = getattr(module, "__name__", repr(module))
        raise ConfigError(f"{where}: {label} does not follow the family protocol (iaes_jax/algos/family.py): "
                          + "; ".join(found))
    if algorithms is None:
        algorithms = getattr(module, "ALGORITHMS", None) or {name.replace("_", "-"): {}}
    if not isinstance(algorithms, dict) or not algorithms:
        raise ConfigError(f"{where}: expected algorithms as a non-empty table {{name: preset overrides}}, "
                          f"got {algorithms!r}")
    for algorithm, preset in algorithms.items():
        if not isinstance(algorithm, str) or not _ALGORITHM_NAME.fullmatch(algorithm):
            raise ConfigError(f"{where}: algorithm name {algorithm!r}: expected letters, digits and _ . + -")
        if not isinstance(preset, dict):
            raise ConfigError(f"{where}: algorithm '{algorithm}': expected a table of preset overrides, "
                              f"got {preset!r}")
    names = tuple(algorithms)
    if name in FAMILIES or name in BASELINES:
        known = PLUGINS.get(name)
        if known is not None and FAMILIES.get(name) is module and known.algorithms == names \
                and all(ALGORITHMS[a] == (name, dict(p)) for a, p in algorithms.items()):
            return names  # the same registration again (a sweep file loaded twice, say)
        what = "a built-in family" if known is None else f"registered from {known.module} ({known.source})"
        raise ConfigError(f"{where}: the family name '{name}' is taken ({what}): choose another")
    for algorithm in names:
        if algorithm in ALGORITHMS or algorithm in ALIASES:
            owner = ALGORITHMS.get(ALIASES.get(algorithm, algorithm), ("?",))[0]
            what = "a built-in algorithm" if algorithm in BUILTIN_ALGORITHMS else f"an algorithm of '{owner}'"
            raise ConfigError(f"{where}: the algorithm name '{algorithm}' is taken ({what}): choose another")
    FAMILIES[name] = module
    for algorithm, preset in algorithms.items():
        ALGORITHMS[algorithm] = (name, dict(preset))
    try:
        for algorithm in names:
            configure(algorithm)
    except ConfigError as exc:
        _unregister(name, names)
        raise ConfigError(f"{where}: a preset does not configure: {exc}") from None
    PLUGINS[name] = Plugin(name, getattr(module, "__name__", repr(module)), getattr(module, "__file__", None),
                           names, source)
    return names


def _unregister(name: str, names) -> None:
    FAMILIES.pop(name, None)
    PLUGINS.pop(name, None)
    for algorithm in names:
        ALGORITHMS.pop(algorithm, None)


def _import(path: str, where: str):
    """``import path``, looked up on ``sys.path`` and then in the current folder (as ``python -m``
    would have it), so that ``iaes`` finds a plugin beside the sweep file it runs from there."""
    if not isinstance(path, str) or not all(_NAME.fullmatch(part) for part in path.split(".")):
        raise ConfigError(f"{where}: expected a module name such as 'examples.mu_plus_one', got {path!r}")
    try:
        return importlib.import_module(path)
    except ModuleNotFoundError as exc:
        here = os.getcwd()
        if exc.name != path.split(".")[0] or here in sys.path or "" in sys.path:
            raise ConfigError(f"{where}: cannot import '{path}': {exc}") from None
        sys.path.append(here)
    except Exception as exc:  # noqa: BLE001  (a plugin's own error, said in one line)
        raise ConfigError(f"{where}: importing '{path}' failed: {type(exc).__name__}: {exc}") from None
    try:
        return importlib.import_module(path)
    except Exception as exc:  # noqa: BLE001
        raise ConfigError(f"{where}: cannot import '{path}' (from sys.path or {os.getcwd()}): "
                          f"{type(exc).__name__}: {exc}") from None


def load_plugin(path: str, where: str | None = None, source: str = "python") -> tuple[str, ...]:
    """Import the module ``path`` and register it (:func:`register_family`) under its ``FAMILY``
    (default: the last part of its name) with its ``ALGORITHMS`` table: the algorithm names.
    Loading the same module again is a no-op. A :class:`ConfigError` naming ``where`` if it
    cannot be imported or registered."""
    where = where or f"plugin '{path}'"
    module = _import(path, where)
    name = getattr(module, "FAMILY", path.rpartition(".")[2])
    try:
        return register_family(name, module, source=source)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


_LOADED = False


def load_plugins() -> None:
    """Load, once per process, the installed plugins and those named in ``IAES_PLUGINS``.

    An installed plugin is an entry point of the group ``iaes_jax.families`` whose name is
    the family's name and whose value is its module (``mu_plus_one = "my_package.mu_plus_one"``).
    ``IAES_PLUGINS`` lists module names, comma-separated, as :func:`load_plugin` takes them.
    One that cannot be loaded (an import error, a module that breaks the protocol, a taken
    name) is left out with a one-line :class:`PluginWarning` naming it; the others load."""
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    from importlib.metadata import entry_points

    try:
        found = list(entry_points(group=ENTRY_POINT_GROUP))
    except Exception as exc:  # noqa: BLE001  (broken package metadata must not stop iaes_jax)
        warnings.warn(f"iaes_jax: entry points of {ENTRY_POINT_GROUP} not read: {type(exc).__name__}: {exc}",
                      PluginWarning, stacklevel=2)
        found = []
    for ep in found:
        dist = getattr(getattr(ep, "dist", None), "name", None)
        label = f"entry point {ep.name} = {ep.value}" + (f" ({dist})" if dist else "")
        try:
            module = ep.load()
        except Exception as exc:  # noqa: BLE001
            warnings.warn(f"iaes_jax: plugin '{ep.name}' not loaded ({label}, group {ENTRY_POINT_GROUP}): "
                          f"{type(exc).__name__}: {exc}", PluginWarning, stacklevel=2)
            continue
        try:
            register_family(ep.name, module, source=label)
        except ConfigError as exc:
            warnings.warn(f"iaes_jax: plugin '{ep.name}' not loaded ({label}, group {ENTRY_POINT_GROUP}): {exc}",
                          PluginWarning, stacklevel=2)
    for path in [p.strip() for p in os.environ.get(PLUGINS_VARIABLE, "").split(",") if p.strip()]:
        try:
            load_plugin(path, f"{PLUGINS_VARIABLE}: plugin '{path}'", source=PLUGINS_VARIABLE)
        except ConfigError as exc:
            warnings.warn(f"iaes_jax: {exc}", PluginWarning, stacklevel=2)


def algorithm_table() -> list[tuple[str, str, dict, str]]:
    """``(name, family, preset, origin)`` of every algorithm, plugins loaded; origin is
    ``'built-in'`` or the plugin's module and who registered it."""
    load_plugins()
    out = []
    for name, (family, preset) in ALGORITHMS.items():
        plugin = PLUGINS.get(family)
        origin = "built-in" if plugin is None else f"plugin {plugin.module} ({plugin.source})"
        out.append((name, family, dict(preset), origin))
    return out


__all__ = ["ALGORITHMS", "AlgoConfig", "BASELINES", "ConfigError", "ENTRY_POINT_GROUP", "FAMILIES", "Inert",
           "ONLINE", "PLUGINS", "PluginWarning", "algorithm_table", "configure", "inert_parameters", "load_plugin",
           "load_plugins", "parameter_table", "register_family", "when_acts"]
