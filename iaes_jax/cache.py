"""The persistent cache: compiled XLA programs and the dry run's measured throughput, on disk.

A sweep's programs take tens of seconds to compile and are the same from one process
to the next, so jax's persistent compilation cache keeps them: on by default, in the
user's cache directory, ``$XDG_CACHE_HOME/iaes-jax`` (``~/.cache/iaes-jax`` without
it), or ``$IAES_CACHE_DIR``. ``IAES_NO_CACHE=1`` (or ``--no-cache`` on the commands
that compute) turns it off. Importing ``iaes_jax`` sets it up (:func:`use_cache`),
through jax's own options (``jax_compilation_cache_dir``, every program cached
whatever its compile time or size); a cached program is the same executable, so
records are the same bits with and without the cache.

The directory holds ``xla/<source>/`` (jax's entries, one file ``<key>-cache`` per program),
``programs/`` (a compile group's two programs kept whole, see below) and
``calibration.json`` (the dry run's throughput per device kind and count and versions,
see :func:`calibration` and :func:`save_calibration`). ``iaes cache info`` and
``iaes cache clear`` show and remove them, and nothing else there.

**Whole programs.** jax's cache still traces and lowers a program in every process
(seconds for a sweep) before it can look it up. So the init and block programs of a
compile group are also kept serialised, compiled, under a key made of everything that
fixes them without tracing (:func:`program_key`): the source of every ``iaes_jax``
module, the jax, jaxlib and numpy versions, jax's configuration, ``XLA_FLAGS``, the
host's CPU, the devices, and the group's static configuration, input shapes, sharding
and block length. jax's cache does not also keep them (:func:`compiling_to_keep`). Only the
built-in algorithm families are kept (a plugin's code is not in the key); code that
patches ``iaes_jax`` at run time must do so inside :func:`patched_code` or turn the cache
off. An entry is written atomically; one that cannot be read is ignored (and compiled again). An entry is a
pickle, and loading one runs its code: the directory must be the user's own.

Several processes may share the directory. jax (0.10) writes an entry without a lock
and not atomically (``Path.write_bytes``; only with ``jax_compilation_cache_max_size``
set does it lock, with the ``filelock`` package), skips a key whose file exists, and
only process 0 of a multi-process run writes. Two writers of one key write the same
bytes; a reader that meets a half-written entry fails its zlib (or zstd) check, and
jax warns and compiles the program instead, so a cached program is whole or not used.
A writer killed mid-entry leaves a damaged file that every later process warns about
and compiles around: ``iaes cache clear`` removes it. ``calibration.json`` is replaced
atomically (a temporary file, then ``os.replace``).
"""
from __future__ import annotations

import json
import os
import sys
from contextlib import contextmanager
from pathlib import Path

from .errors import IaesError

DIR_ENV = "IAES_CACHE_DIR"
OFF_ENV = "IAES_NO_CACHE"
XLA = "xla"  # jax's entries, under the cache directory
PROGRAMS = "programs"  # whole compiled programs (:func:`save_programs`), under the cache directory
CALIBRATION = "calibration.json"
PROGRAM_FORMAT = 1  # of a programs/ entry; part of its key
_ENTRY_SUFFIXES = ("-cache", "-atime")  # jax's lru_cache file names: <key>-cache, <key>-atime


class CacheError(IaesError):
    """A cache directory that cannot be used or a calibration file that cannot be read."""


def cache_dir() -> Path:
    """``$IAES_CACHE_DIR``, else ``$XDG_CACHE_HOME/iaes-jax``, else ``~/.cache/iaes-jax``."""
    given = os.environ.get(DIR_ENV, "").strip()
    if given:
        return Path(given).expanduser()
    base = os.environ.get("XDG_CACHE_HOME", "").strip()
    return (Path(base).expanduser() if base else Path.home() / ".cache") / "iaes-jax"


def cache_enabled() -> bool:
    """False when ``$IAES_NO_CACHE`` is set to anything but ``""`` or ``0``."""
    return os.environ.get(OFF_ENV, "").strip() in ("", "0")


KEPT_SOURCES = 3  # source versions whose jax entries are kept (the current one and the newest others)
KEPT_GROUPS = 64  # compile groups kept whole per source version (the most recently used; 1.5-3.5 MB each)


def jax_cache_dir() -> Path:
    """Where jax keeps its entries: ``xla/<source>`` under :func:`cache_dir`, ``<source>`` the first
    16 digits of :func:`source_digest`. One folder per version of the package's source, so that the
    entries of old versions are pruned whole (:func:`_prune_sources`); the compile groups kept
    whole are not among them (:func:`compiling_to_keep`)."""
    return cache_dir() / XLA / source_digest()[:16]


def _prune_sources() -> None:
    """Remove the jax entries and whole programs of all but the :data:`KEPT_SOURCES` newest source
    versions (and the jax entries of the flat ``xla/`` layout of iaes-jax 0.2.0)."""
    import shutil

    for root in (cache_dir() / XLA, cache_dir() / PROGRAMS):
        current = root / source_digest()[:16]
        try:
            others = [p for p in root.iterdir() if p != current]
            folders = sorted((p for p in others if p.is_dir()), key=lambda p: p.stat().st_mtime, reverse=True)
            for path in folders[KEPT_SOURCES - 1:]:
                shutil.rmtree(path, ignore_errors=True)
            for path in others:
                if path.is_file() and path.name.endswith(_ENTRY_SUFFIXES + (".pkl",)):
                    path.unlink(missing_ok=True)
        except OSError:  # no cache yet, or another process pruning it: nothing to do
            pass


def _jax_options(enabled: bool) -> dict:
    options: dict = {"jax_enable_compilation_cache": enabled}
    if enabled:
        options.update(jax_compilation_cache_dir=str(jax_cache_dir()),
                       jax_persistent_cache_min_compile_time_secs=0.0,  # every program, however quick
                       jax_persistent_cache_min_entry_size_bytes=-1)  # however small
    return options


def use_cache(enabled: bool | None = None) -> None:
    """Point jax's persistent compilation cache at :func:`cache_dir` (``enabled`` None: unless
    ``$IAES_NO_CACHE``), or turn it off (``False``, which also sets ``$IAES_NO_CACHE`` for the
    processes this one starts). Before jax is imported this sets jax's environment variables
    (``JAX_COMPILATION_CACHE_DIR``, ...); after, its config. Takes effect if no program has been
    compiled yet (jax opens the cache at its first compile)."""
    if enabled is False:
        os.environ[OFF_ENV] = "1"
    enabled = cache_enabled() if enabled is None else enabled
    if enabled:
        _prune_sources()
    options = _jax_options(enabled)
    if "jax" in sys.modules:
        import jax

        for name, value in options.items():
            jax.config.update(name, value)
    else:
        for name, value in options.items():
            os.environ[name.upper()] = str(value).lower() if isinstance(value, bool) else str(value)


# ----------------------------------------------------------------------------
# how many compiles came from the cache


_COUNTS = {"requests": 0, "hits": 0}
_EVENTS = {"/jax/compilation_cache/compile_requests_use_cache": "requests",
           "/jax/compilation_cache/cache_hits": "hits"}
_listening = False


def _count(event: str, **_) -> None:
    if event in _EVENTS:
        _COUNTS[_EVENTS[event]] += 1


def compile_counts() -> dict[str, int]:
    """Programs compiled through the persistent cache in this process so far (``requests``)
    and those loaded from it (``hits``), from jax's monitoring events. The first call starts
    counting (and returns zeros): call it before the compiles to be counted."""
    global _listening
    if not _listening:
        import jax

        jax.monitoring.register_event_listener(_count)
        _listening = True
    return dict(_COUNTS)


def _count_loaded(programs: int) -> None:
    _COUNTS["requests"] += programs
    _COUNTS["hits"] += programs


# ----------------------------------------------------------------------------
# whole programs


_SOURCE: list[str] = []  # the package's source digest, once per process
_PATCHED: list[bool] = []  # non-empty inside :func:`patched_code`


def code_patched() -> bool:
    """Whether this is inside :func:`patched_code`."""
    return bool(_PATCHED)


@contextmanager
def patched_code():
    """A block in which code traced may differ from the package's source (``iaes bench --profile``
    stubs parts out): no whole program is looked up or kept there."""
    _PATCHED.append(True)
    try:
        yield
    finally:
        _PATCHED.pop()


def source_digest() -> str:
    """sha256 of every ``.py`` file of the ``iaes_jax`` package (relative path and contents)."""
    if not _SOURCE:
        import hashlib

        root = Path(__file__).resolve().parent
        digest = hashlib.sha256()
        for path in sorted(root.rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
        _SOURCE.append(digest.hexdigest())
    return _SOURCE[0]


def _host() -> str:
    """What the compiled code depends on of this machine: its architecture and, on Linux, the
    instruction-set flags of its CPU (XLA compiles for the host's CPU)."""
    import platform

    flags = ""
    try:
        with open("/proc/cpuinfo") as fh:
            flags = next((line for line in fh if line.startswith(("flags", "Features"))), "")
    except OSError:
        pass
    return f"{platform.machine()} {platform.processor()} {flags.strip()}"


def program_key(*parts) -> str:
    """The key of a programs/ entry: sha256 of ``parts`` (their ``repr``: the static configuration,
    shapes, sharding, ...) with :data:`PROGRAM_FORMAT`, :func:`source_digest`, the jax, jaxlib and
    numpy versions, jax's configuration (but its cache options), ``XLA_FLAGS``, the backend and
    the host's CPU (:func:`_host`)."""
    import hashlib

    import jax
    import jaxlib
    import numpy

    config = sorted((k, repr(v)) for k, v in jax.config.values.items() if "cache" not in k)  # see can_keep
    backend = jax.devices()[0].client
    text = repr((PROGRAM_FORMAT, source_digest(), jax.__version__, jaxlib.__version__, numpy.__version__, config,
                 os.environ.get("XLA_FLAGS", ""), backend.platform, backend.platform_version, _host(), parts))
    return hashlib.sha256(text.encode()).hexdigest()


def can_keep() -> bool:
    """Whether this jax can key and serialise whole programs (its configuration readable as one
    dict, ``jax.experimental.serialize_executable`` present); else nothing is kept or looked up."""
    import importlib.util

    import jax

    if importlib.util.find_spec("jax.experimental.serialize_executable") is None:
        return False
    return isinstance(getattr(jax.config, "values", None), dict)


def _program_path(key: str) -> Path:
    return cache_dir() / PROGRAMS / source_digest()[:16] / f"{key}.pkl"


def stored_programs(key: str) -> dict | None:
    """The programs/ entry ``key`` as written by :func:`save_programs` (``{"out_info": ...,
    "programs": [...]}``, not loaded yet), or None: the cache is off, there is no such entry,
    or it cannot be read (then it is as if there were none)."""
    import pickle

    if not cache_enabled() or _PATCHED:
        return None
    path = _program_path(key)
    try:
        entry = pickle.loads(path.read_bytes())
    except Exception:  # missing, torn or from another format: compile instead
        return None
    if not (isinstance(entry, dict) and entry.get("key") == key):
        return None
    try:
        os.utime(path)  # used now: the last to be pruned (_prune_groups)
    except OSError:
        pass
    return entry


def _prune_groups(folder: Path) -> None:
    """Remove all but the :data:`KEPT_GROUPS` most recently used entries of ``folder`` (by
    modification time, which :func:`stored_programs` renews on each use)."""
    try:
        entries = sorted(folder.glob("*.pkl"), key=lambda p: p.stat().st_mtime, reverse=True)
        for path in entries[KEPT_GROUPS:]:
            path.unlink(missing_ok=True)
    except OSError:  # another process pruning too: nothing to do
        pass


def load_programs(entry: dict, devices) -> tuple | None:
    """The compiled programs of a :func:`stored_programs` entry, loaded on ``devices`` (those of
    the sharding they were compiled for), counted as compile-cache hits; None if they cannot be."""
    from jax.experimental import serialize_executable

    devices = list(devices)
    try:
        loaded = tuple(serialize_executable.deserialize_and_load(*program, execution_devices=devices)
                       for program in entry["programs"])
    except Exception:  # e.g. an entry of another jaxlib build that slipped through: compile instead
        return None
    _count_loaded(len(loaded))
    return loaded


@contextmanager
def compiling_to_keep(key: str | None):
    """A block whose compiles jax does not write to its own cache when they are programs of a
    group that may be kept whole under ``key`` (None: written as any other), the cache turned off
    after jax opened it included. jax still reads its cache there, but finds none of these
    programs: an executable that jax loaded from its cache serialises without its kernels, so a
    group whose program jax already held could never be kept whole (and one kept from such an
    executable could not run). The programs/ entry is their only copy on disk. Under
    :func:`patched_code` jax writes them: they are named apart (``batch._group_programs``)."""
    if key is None or _PATCHED:
        yield
        return
    import jax

    name = "jax_persistent_cache_min_compile_time_secs"
    before = getattr(jax.config, name)
    jax.config.update(name, float("inf"))  # jax writes only programs that took at least this long
    try:
        yield
    finally:
        jax.config.update(name, before)


def save_programs(key: str, compiled, out_info) -> None:
    """Keep ``compiled`` (jax ``Compiled`` programs, compiled in this process: one that jax loaded
    from its cache serialises without its kernels) under ``key``, with ``out_info`` (a pytree of
    ``jax.ShapeDtypeStruct``, kept without shardings); atomically, nothing when the cache is off or
    a program cannot be serialised. A directory that cannot be written is a warning, as jax's own
    cache makes it: the programs at hand still run."""
    import pickle

    import jax
    from jax.experimental import serialize_executable

    if not cache_enabled() or _PATCHED:
        return
    try:
        programs = [serialize_executable.serialize(c) for c in compiled]
    except Exception:  # this jax cannot serialise these programs: they are just not kept
        return
    shapes = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), out_info)
    path = _program_path(key)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary.write_bytes(pickle.dumps({"key": key, "out_info": shapes, "programs": programs}))
        os.replace(temporary, path)
        _prune_groups(path.parent)
    except OSError as exc:
        import warnings

        try:
            temporary.unlink(missing_ok=True)
        except OSError:
            pass
        warnings.warn(f"{path}: cannot be written ({exc.strerror}); the programs are not kept (set {DIR_ENV} "
                      f"to a writable directory or {OFF_ENV}=1)", stacklevel=2)


# ----------------------------------------------------------------------------
# the dry run's measured throughput


def calibration(key: str) -> dict | None:
    """The measurement stored under ``key`` in ``calibration.json`` (None if none, or when the
    cache is off); a damaged file is a CacheError naming it."""
    if not cache_enabled():
        return None
    path = cache_dir() / CALIBRATION
    if not path.is_file():
        return None
    try:
        stored = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CacheError(f"{path}: cannot be read as JSON ({exc}); `iaes cache clear` removes it") from None
    if not isinstance(stored, dict):
        raise CacheError(f"{path}: expected an object of measurements; `iaes cache clear` removes it")
    entry = stored.get(key)
    return entry if isinstance(entry, dict) else None


def save_calibration(key: str, entry: dict) -> None:
    """Keep ``entry`` under ``key`` in ``calibration.json`` (atomically; nothing when the cache is off)."""
    if not cache_enabled():
        return
    path = cache_dir() / CALIBRATION
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        stored = json.loads(path.read_text()) if path.is_file() else {}
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        stored = {}  # a damaged file is replaced by this measurement
    stored = {**(stored if isinstance(stored, dict) else {}), key: entry}
    temporary = path.with_name(f".{CALIBRATION}.{os.getpid()}.tmp")
    try:
        temporary.write_text(json.dumps(stored, indent=1, sort_keys=True))
        os.replace(temporary, path)
    except OSError as exc:
        raise CacheError(f"{path}: cannot be written ({exc.strerror}); set {DIR_ENV} to a writable "
                         f"directory or {OFF_ENV}=1") from None


# ----------------------------------------------------------------------------
# iaes cache info | clear


def _ours(root: Path) -> list[Path]:
    """The files of the cache under ``root``: jax's entries (and the folders jax keeps under
    ``xla/``), the whole programs and the calibration file; nothing else a shared directory may hold."""
    files = [p for p in (root / XLA).rglob("*") if p.is_file()] if (root / XLA).is_dir() else []
    files += [p for p in (root / PROGRAMS).rglob("*.pkl") if p.is_file()] if (root / PROGRAMS).is_dir() else []
    return files + [p for p in (root / CALIBRATION,) if p.is_file()]


def cache_info() -> dict:
    """``directory``, ``enabled``, ``entries`` (jax's compiled programs), ``whole_programs``
    (programs/ entries: a compile group's programs each), ``bytes`` (every file of the cache) and
    ``calibrations`` (measured throughputs kept)."""
    root = cache_dir()
    files = _ours(root)
    entries = sum(1 for p in files if root / XLA in p.parents and p.name.endswith(_ENTRY_SUFFIXES[0]))
    try:
        stored = json.loads((root / CALIBRATION).read_text()) if (root / CALIBRATION).is_file() else {}
        calibrations = len(stored) if isinstance(stored, dict) else 0
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        calibrations = 0
    whole = sum(1 for p in files if root / PROGRAMS in p.parents)
    return {"directory": str(root), "enabled": cache_enabled(), "entries": entries, "whole_programs": whole,
            "bytes": sum(p.stat().st_size for p in files), "calibrations": calibrations}


def clear_cache() -> dict:
    """Remove every file of the cache (:func:`cache_info` before, as what was removed)."""
    import shutil

    removed = cache_info()
    root = cache_dir()
    try:
        for folder in (root / XLA, root / PROGRAMS):
            if folder.is_dir():
                shutil.rmtree(folder)
        (root / CALIBRATION).unlink(missing_ok=True)
    except OSError as exc:
        raise CacheError(f"{root}: cannot remove the cache ({exc.strerror})") from None
    return removed
