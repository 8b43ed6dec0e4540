"""Taking learned controllers out of the tool: a run's champions as JSON or a Webots controller.

The functions here take a run's entry (a ``manifest['runs']`` dict), its algorithm
family, its final state as a flat dict of numpy arrays (:func:`flatten_state`) and
the arena spec, so they do not depend on how a store keeps final states.

Flat final state (:func:`flatten_state`): ``'pose'`` [3] (m, m, rad), then every
leaf of the family's algorithm state by its field path, nested tuples joined by
``'.'``: for the iaes family ``'regions.<field>'`` for each field of
:class:`iaes_jax.algos.iaes.Regions` (``regions.active`` [K], ``regions.paratope``
[K, E], ``regions.genome`` [K, H, P], ``regions.champ`` [K], ``regions.valid``
[K, H], ...); for the (1+1)-online EA the fields of
:class:`iaes_jax.algos.one_plus_one.State` (``champion`` [P],
``champion_fitness``, ``mutant``, ``sigma``, ``reeval``).

Export format ``iaes-export/1`` (one JSON object; floats of float32 arrays are
written exactly, so ``np.float32(value)`` gives back the stored bits; ``Infinity``
may appear, as Python's json writes it, in parameters such as ``R_max``):

``format``
    ``"iaes-export/1"``.
``run``
    identity: ``store`` (path or null), ``id``, ``entry``, ``algorithm``, ``family``,
    ``point`` (grid point), ``replicate``, ``params`` (every parameter), ``capacities``,
    and ``final_pose`` [x m, y m, heading rad].
``arena``
    ``name``, ``description``, ``source`` (the arena file).
``robot``
    ``max_wheel_speed`` (rad/s), ``wheel_radius``, ``axle`` (m), ``control_period`` (s),
    ``motors`` (Webots device names, left then right).
``sensors``
    ``ir``: ``devices`` (names, in epitope order), ``kind`` ('proximity' | 'distance'),
    ``lookup`` (rows [distance m, raw, relative noise std]), ``raw_range`` [lo, hi],
    ``normalise_max``; ``light``: ``device``, ``kind`` ('brightness' | 'darkness'),
    ``lookup`` (rows [irradiance W/m^2, raw, noise]), ``raw_range``, ``normalise_scale``,
    ``normalise_invert``; ``epitope``: the names of the 4 inputs. Normalisation (as
    ``iaes_jax.arena.sensors``): raw clipped to ``raw_range``, then
    ``IR = min(raw, normalise_max) / normalise_max`` and
    ``L = clip(raw / normalise_scale, 0, 1)``, ``1 - L`` if ``normalise_invert``.
``network``
    ``n_in``, ``n_hidden``, ``n_out``, ``activation`` ('tanh', both layers), ``bias``,
    ``genome_size``, ``outputs`` (['left', 'right'] wheel commands in [-1, 1]), and
    ``genome_layout``: blocks ``{name, offset, shape}`` of the flat genome, each
    row-major (``W1`` [n_in, n_hidden] input-major, ``b1`` if bias, ``W2``
    [n_hidden, n_out], ``b2`` if bias); ``command = tanh(b2 + tanh(b1 + x W1) W2)``.
``controller``
    ``recognise_every``: control steps between region recognitions in the Webots
    controller (1: every step; the simulator's frozen replay recognises once per
    evaluation of T steps).
``champions``
    iAES / iAES-HoF: one entry per *active* region, in region order: ``region``
    (its index), ``paratope`` [E], ``visits``, ``champion`` (the antibody in slot
    ``regions.champ``) and ``hall_of_fame`` (the region's other valid antibodies, by
    slot). An antibody: ``slot``, ``genome`` [P], ``concentration``, ``resource``,
    ``champion_window_mean`` (mean of its last ``evaluations`` champion fitnesses; null
    when none: an emptied window has no mean), ``evaluations`` and ``joined`` (the region's
    visit at which it was promoted into the Hall of Fame; 0: its first). (1+1)-online EA: one entry with ``region``,
    ``paratope``, ``visits`` null, ``champion`` = ``{slot: null, genome, fitness (its
    last measured fitness), sigma}`` and an empty ``hall_of_fame``. A plugin family: the
    entries of its ``archive(state)`` (:func:`plugin_champions` says what they hold).
"""
from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import numpy as np

from .arena.spec import ArenaSpec
from .errors import IaesError

FORMAT = "iaes-export/1"
FORMATS = ("json", "webots")
EXPORT_FILE = "iaes_export.json"  # the JSON's name inside a Webots controller directory
MOTORS = ("left wheel motor", "right wheel motor")  # the e-puck's wheel motors in Webots
ONLINE = ("iaes", "one_plus_one")  # the built-in families whose champions export knows (plugins: archive)
OFFLINE = ("offline_es", "baseline")


class ExportError(IaesError):
    """A run that cannot be exported as asked."""


# ----------------------------------------------------------------------------
# final states as flat dicts


def flatten_state(pose, state, index: int | None = None) -> dict[str, np.ndarray]:
    """A run's final ``(pose [3], algorithm state)`` as ``{'pose': [3], '<field path>': array}``.

    Nested named tuples are joined with '.', e.g. ``'regions.genome'`` [K, H, P] for the
    iaes family, ``'champion'`` [P] for the (1+1). With ``index``, every leaf is taken at
    that row of a leading run axis (the batched output of a vmapped ``lifelong_run``)."""
    take = (lambda x: np.asarray(x)) if index is None else (lambda x: np.asarray(x)[index])
    out = {"pose": take(pose)}

    def walk(prefix: str, node) -> None:
        for name, value in node._asdict().items():
            if hasattr(value, "_asdict"):
                walk(f"{prefix}{name}.", value)
            else:
                out[f"{prefix}{name}"] = take(value)

    walk("", state)
    return out


def window_mean(values: np.ndarray, count: int) -> float | None:
    """Mean of the last ``count`` values of a window ``[L]`` (newest last); None when empty."""
    return float(np.mean(values[len(values) - count:])) if count > 0 else None


# ----------------------------------------------------------------------------
# champions


def _floats(array) -> list[float]:
    return [float(v) for v in np.asarray(array).reshape(-1)]


def _antibody(state: dict, k: int, h: int) -> dict:
    return {
        "slot": h,
        "genome": _floats(state["regions.genome"][k, h]),
        "concentration": float(state["regions.concentration"][k, h]),
        "resource": float(state["regions.resource"][k, h]),
        "champion_window_mean": window_mean(state["regions.champion_window"][k, h],
                                            int(state["regions.champion_count"][k, h])),
        "evaluations": int(state["regions.champion_count"][k, h]),
        "joined": int(state["regions.joined"][k, h]),
    }


def champions(family: str, state: dict) -> list[dict]:
    """What a run has learned, from its flat final state (see the module doc, ``champions``).

    iaes family: one entry per active region (champion = slot ``regions.champ``, plus the
    other valid Hall-of-Fame antibodies); one_plus_one: the single champion."""
    if family == "iaes":
        active = np.asarray(state["regions.active"], bool)
        out = []
        for k in np.flatnonzero(active):
            k = int(k)
            champ = int(state["regions.champ"][k])
            valid = np.asarray(state["regions.valid"][k], bool)
            if not valid[champ]:
                raise ExportError(f"region {k}: its champion slot {champ} holds no valid antibody")
            out.append({
                "region": k,
                "paratope": _floats(state["regions.paratope"][k]),
                "visits": int(state["regions.visits"][k]),
                "champion": _antibody(state, k, champ),
                "hall_of_fame": [_antibody(state, k, int(h)) for h in np.flatnonzero(valid) if h != champ],
            })
        return out
    if family == "one_plus_one":
        return [{"region": None, "paratope": None, "visits": None,
                 "champion": {"slot": None, "genome": _floats(state["champion"]),
                              "fitness": float(state["champion_fitness"]), "sigma": float(state["sigma"])},
                 "hall_of_fame": []}]
    from .algos import FAMILIES

    archive = getattr(FAMILIES.get(family), "archive", None)
    if archive is None:
        raise ExportError(f"family '{family}': export knows the champions of {', '.join(ONLINE)} and of a plugin "
                          "family with an archive(state) function (docs/extending.md); this one has none (offline "
                          "baselines keep no archive): read its state with store.final_state(run_id)")
    return plugin_champions(family, archive(dict(state)))


def plugin_champions(family: str, entries) -> list[dict]:
    """A plugin family's ``archive(state)`` checked and made JSON-ready: a list of dicts with
    ``region`` (int or None), ``paratope`` ([E] numbers in every entry, or None in every entry),
    ``visits`` (int or None), ``champion`` (a dict with ``genome`` [P]) and ``hall_of_fame`` (a list
    of such dicts); further keys are kept. Arrays become lists of floats (float32 bits kept), numpy
    scalars Python numbers; anything else is an :class:`ExportError` naming the family and the key."""
    where = f"family '{family}': archive(state)"
    if not isinstance(entries, (list, tuple)):
        raise ExportError(f"{where}: expected a list of champions (dicts), got {type(entries).__name__}")
    out = []
    for i, entry in enumerate(entries):
        at = f"{where}[{i}]"
        if not isinstance(entry, dict):
            raise ExportError(f"{at}: expected a dict, got {type(entry).__name__}")
        missing = [k for k in ("region", "paratope", "visits", "champion", "hall_of_fame") if k not in entry]
        if missing:
            raise ExportError(f"{at}: expected the keys region, paratope, visits, champion, hall_of_fame; "
                              f"missing {', '.join(missing)}")
        entry = _json_ready(entry, at)
        if not isinstance(entry["hall_of_fame"], list):
            raise ExportError(f"{at}.hall_of_fame: expected a list of dicts with a 'genome' [P]")
        for name, antibody in [("champion", entry["champion"])] + [
                (f"hall_of_fame[{j}]", a) for j, a in enumerate(entry["hall_of_fame"])]:
            if not isinstance(antibody, dict) or not isinstance(antibody.get("genome"), list):
                raise ExportError(f"{at}.{name}: expected a dict with a 'genome' [P]")
        if entry["paratope"] is not None and not isinstance(entry["paratope"], list):
            raise ExportError(f"{at}.paratope: expected [E] numbers or null")
        out.append(entry)
    paratopes = {None if e["paratope"] is None else len(e["paratope"]) for e in out}
    if len(paratopes) > 1:
        raise ExportError(f"{where}: paratope: expected [E] numbers in every entry or null in every entry (a "
                          "controller recognises regions by all of them or by none)")
    genomes = {len(a["genome"]) for e in out for a in [e["champion"], *e["hall_of_fame"]]}
    if len(genomes) > 1:
        raise ExportError(f"{where}: genome: expected one size P in every entry, got {sorted(genomes)}")
    return out


def _json_ready(value, where: str):
    """``value`` with arrays and lists of numbers as lists of floats, numpy scalars as Python
    numbers; dicts and lists of anything else converted item by item."""
    if isinstance(value, dict):
        return {str(k): _json_ready(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, np.generic) or (isinstance(value, np.ndarray) and value.ndim == 0):
        return value.item()
    if isinstance(value, (list, tuple)) and not any(isinstance(v, (int, float, np.generic)) for v in value):
        return [_json_ready(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, (np.ndarray, list, tuple)):
        array = np.asarray(value)
        if array.dtype.kind not in "biuf":
            raise ExportError(f"{where}: expected numbers, got an array of {array.dtype}")
        return _floats(array)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise ExportError(f"{where}: expected numbers, arrays, lists, dicts or null, got {type(value).__name__}")


# ----------------------------------------------------------------------------
# the document


def network_layout(n_in: int, n_hidden: int = 7, n_out: int = 2, bias: bool = False) -> dict:
    """The network and how the flat genome maps onto it (``iaes_jax.controller.unpack``)."""
    blocks, at = [], 0
    for name, shape, present in (("W1", [n_in, n_hidden], True), ("b1", [n_hidden], bias),
                                 ("W2", [n_hidden, n_out], True), ("b2", [n_out], bias)):
        if present:
            blocks.append({"name": name, "offset": at, "shape": shape})
            at += int(np.prod(shape))
    return {"n_in": n_in, "n_hidden": n_hidden, "n_out": n_out, "activation": "tanh", "bias": bias,
            "genome_size": at, "outputs": ["left", "right"][:n_out], "genome_layout": blocks,
            "forward": "command = tanh(b2 + tanh(b1 + x @ W1) @ W2), x the epitope; row-major blocks"}


def sensor_normalisation(spec: ArenaSpec) -> dict:
    """Which sensors, in which order, and how their raw values become the epitope."""
    ir, li = spec.ir_lookup, spec.light_lookup
    names = [s.name for s in spec.ir_sensors]
    return {
        "ir": {"devices": names, "kind": spec.ir_kind,
               "lookup": [list(r) for r in zip(ir.inputs, ir.values, ir.noise)],
               "raw_range": [min(ir.values), max(ir.values)], "normalise_max": spec.ir_normalise_max},
        "light": {"device": spec.light_sensor.name, "kind": spec.light_kind,
                  "lookup": [list(r) for r in zip(li.inputs, li.values, li.noise)],
                  "raw_range": [min(li.values), max(li.values)], "normalise_scale": spec.light_normalise_scale,
                  "normalise_invert": spec.light_normalise_invert},
        "epitope": [f"IR_{i + 1} ({n})" for i, n in enumerate(names)] + [f"L ({spec.light_sensor.name})"],
    }


def export_document(run: dict, family: str, state: dict, spec: ArenaSpec, store: str | None = None,
                    bias: bool = False) -> dict:
    """The export of one run as a JSON-ready dict (format in the module doc)."""
    if family in OFFLINE or str(run.get("algorithm", "")).startswith("offline-"):
        raise ExportError(f"run {run.get('id')}: '{run.get('algorithm')}' is an offline baseline: it keeps no "
                          "archive of champions to export")
    network = network_layout(len(spec.ir_sensors) + 1, bias=bias)
    found = champions(family, state)
    if not found:
        raise ExportError(f"run {run.get('id')}: no active region: nothing has been learned yet")
    size = len(found[0]["champion"]["genome"])
    if size != network["genome_size"]:
        raise ExportError(f"run {run.get('id')}: genomes of {size} weights, expected {network['genome_size']} "
                          f"for a {network['n_in']}-{network['n_hidden']}-{network['n_out']} network")
    identity = {"store": None if store is None else str(store), "family": family,
                **{k: run.get(k) for k in ("id", "entry", "algorithm", "point", "replicate", "params",
                                           "capacities")},
                "final_pose": _floats(state["pose"])}
    return {
        "format": FORMAT,
        "run": identity,
        "arena": {"name": spec.name, "description": spec.description, "source": spec.source},
        "robot": {"max_wheel_speed": spec.max_wheel_speed, "wheel_radius": spec.wheel_radius, "axle": spec.axle,
                  "control_period": spec.control_period, "motors": list(MOTORS)},
        "sensors": sensor_normalisation(spec),
        "network": network,
        "controller": {"recognise_every": 1},
        "champions": found,
    }


# ----------------------------------------------------------------------------
# writing


def _check_out(out: Path, force: bool, directory: bool) -> None:
    if not out.exists() and not out.is_symlink():
        return
    if not force:
        raise ExportError(f"--out: {out} exists; choose another path or pass --force to replace it")
    if out.is_dir() != directory:
        raise ExportError(f"--out: {out} is {'a directory' if out.is_dir() else 'a file'}; "
                          f"expected {'a directory' if directory else 'a file'} to replace")


def _json_bytes(document: dict) -> bytes:
    return (json.dumps(document, indent=1) + "\n").encode()


def export_json(run: dict, family: str, state: dict, spec: ArenaSpec, out, store: str | None = None,
                force: bool = False) -> Path:
    """Write the export document to the file ``out`` (atomic; never replaces without ``force``)."""
    out = Path(out)
    _check_out(out, force, directory=False)
    document = export_document(run, family, state, spec, store)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    tmp.write_bytes(_json_bytes(document))
    os.replace(tmp, out)
    return out


def controller_source() -> str:
    """The text of the standalone Webots controller (``iaes_jax/webots_controller.py``)."""
    return (Path(__file__).with_name("webots_controller.py")).read_text()


def export_webots(run: dict, family: str, state: dict, spec: ArenaSpec, out, store: str | None = None,
                  force: bool = False) -> Path:
    """Write a Webots controller directory ``out`` = ``.../NAME``: ``NAME.py`` (numpy + Webots'
    ``controller`` module only) and ``iaes_export.json``. Returns the controller file's path.

    The directory is built beside ``out`` and renamed into place; an existing ``out`` is
    replaced only with ``force``."""
    out = Path(out)
    name = out.name
    if not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.-]*", name):
        raise ExportError(f"--out: expected a directory name of letters, digits, '_', '-' or '.' (it is the "
                          f"Webots controller's name), got '{name}'")
    _check_out(out, force, directory=True)
    document = export_document(run, family, state, spec, store)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    (tmp / f"{name}.py").write_text(controller_source())
    (tmp / EXPORT_FILE).write_bytes(_json_bytes(document))
    if out.exists():
        old = out.with_name(f".{name}.old-{os.getpid()}")
        os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old)
    else:
        os.replace(tmp, out)
    return out / f"{name}.py"


def export_run(fmt: str, run: dict, family: str, state: dict, spec: ArenaSpec, out, store: str | None = None,
               force: bool = False) -> Path:
    """``export_json`` or ``export_webots`` by ``fmt`` ('json' | 'webots')."""
    if fmt not in FORMATS:
        raise ExportError(f"--format: expected one of {', '.join(FORMATS)}, got '{fmt}'")
    return (export_json if fmt == "json" else export_webots)(run, family, state, spec, out, store, force)


def export_from_store(root, run_id: int, fmt: str, out, force: bool = False):
    """Export run ``run_id`` of the result store ``root`` as ``fmt`` to ``out``: ``(path, run,
    family, state)``. The store says what cannot be exported (:meth:`Store.final_state`: an
    offline baseline's run, an unknown id, an unfinished chunk, a store without final states);
    an existing ``out`` is replaced only with ``force``."""
    from .sweep.runner import spec_from_manifest
    from .store import open_store

    if fmt not in FORMATS:
        raise ExportError(f"--format: expected one of {', '.join(FORMATS)}, got '{fmt}'")
    out = Path(out)
    if (out.exists() or out.is_symlink()) and not force:
        raise ExportError(f"--out: {out} exists; choose another path or pass --force to replace it")
    store = open_store(root, allow_partial=True)
    state = store.final_state(run_id)
    run, family = store.manifest["runs"][run_id], store.family(run_id)
    path = export_run(fmt, run, family, state, spec_from_manifest(store.manifest).arena, out, str(root), force)
    return path, run, family, state
