"""Result stores: a directory anyone can read with numpy and json alone.

Layout::

    DIR/manifest.json              the resolved sweep, every run (id, entry, algorithm, family,
                                   grid point, replicate, full parameters, compile group, chunk),
                                   the compile groups (with their family) and chunks, versions,
                                   devices, timings
    DIR/chunks/chunk-00000.npz     per-generation records of the chunk's runs: one array per
                                   record field with a leading run axis, plus ``run_ids``
    DIR/chunks/state-00000.npz     the final state of the chunk's runs (online algorithms only;
                                   compressed): ``run_ids`` and one array per field of the run's
                                   carry with a leading run axis: ``pose`` [n, 3] and the family's
                                   State, nested fields joined by dots (iAES: ``regions.paratope``
                                   [n, K, E], ``regions.genome`` [n, K, H, P], ``regions.active``,
                                   ``regions.valid``, ``regions.concentration``, ...; (1+1):
                                   ``champion`` [n, P], ``champion_fitness``, ``mutant``, ``sigma``,
                                   ``reeval``)
    DIR/chunks/chunk-00000.sha256  the sha256 of the chunk's records and state files, in the format
                                   of ``sha256sum`` (``cd DIR/chunks && sha256sum -c chunk-*.sha256``);
                                   written last: its existence says the chunk is finished
    DIR/processes/process-0.json   what each process did (devices, chunks, timings)
    DIR/.lock                      the lock its writer holds (``fcntl.flock``), with the writer's pid
                                   and host; ``DIR/.lock-process-I``: that of process I > 0

Every file is written to a temporary name and renamed into place, so a file that
exists is complete. A chunk is finished when its checksum file exists: its state
file (online runs) and records file are written first. :func:`open_store` reads the
records, checking each chunk against its checksum file and the manifest (a damaged
chunk is a StoreError naming the file); :meth:`Store.final_state` reads one run's
final state from its state file, checked likewise, when asked. A resumed sweep
computes a damaged chunk again (:func:`chunk_problem`). Stores written before
checksums were kept (no ``checksums`` key in the manifest) have no checksum files:
there a chunk is finished when its records file exists, and is read unverified.

One process writes a store at a time (:func:`store_lock`): a second writer is
refused with the first one's pid and host, and ``--force`` never replaces a store
another process is writing. The operating system releases a lock when its process
ends, however it ends, so a killed sweep never blocks the next one.

A store grows (:func:`grow`) when its sweep file gains replicates, grid values or
algorithm entries: the runs it has keep their ids, chunks and files; the new runs
get ids after them and chunks of their own, and the manifest then describes the
grown sweep. The manifest's runs table, not the sweep's expansion order, is the
truth about which run has which id.
"""
from __future__ import annotations

import errno
import hashlib
import json
import os
import platform
import re
import shutil
import socket
import sys
import time
import zipfile
import zlib
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import IaesError

try:
    import fcntl
except ImportError:  # not POSIX: stores are written unlocked
    fcntl = None

FORMAT = "iaes-store/1"
# The compute version: the records a sweep gives are the same bits under one compute version
# (whatever the devices, chunks or batch), and may differ under another (a changed random stream,
# a changed recorded field). A store records the version that made it (manifest key "compute");
# one without the key was made by compute version 1. 2: the recorded estimate changed (issue 12).
COMPUTE = 2
MANIFEST = "manifest.json"
CHECKSUMS = "checksums"  # manifest key ("sha256"): every finished chunk has a checksum file
NO_ARCHIVE_FAMILIES = ("offline_es", "baseline")  # offline baselines; every online family (plugins too) keeps a state


class StoreError(IaesError):
    """A store that cannot be used as asked (missing, different sweep, incomplete)."""


def compute_of(manifest: dict) -> int:
    """The compute version that made the store of ``manifest`` (1 where it does not say)."""
    return manifest.get("compute", 1)


class ComputeVersionError(StoreError):
    """The store was made by another compute version than this package's :data:`COMPUTE`:
    its records are not what this version computes (``iaes rerun`` exits 4)."""

    def __init__(self, root, manifest: dict, what: str):
        self.made = compute_of(manifest)
        super().__init__(f"{root}: made by compute version {self.made}; this iaes-jax computes version "
                         f"{COMPUTE}, whose records differ by design: {what}")


def write_atomic(path: Path, data: bytes) -> str:
    """Write ``data`` to ``path`` through a temporary file and a rename; its sha256 (hex)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return hashlib.sha256(data).hexdigest()


def json_text(value, level: int = 0) -> str:
    """``value`` as JSON, each object key and array item on its own line indented one space a
    level (as ``json.dumps(value, indent=1)``), except that an array's items are written each on
    one line: the same value when read back, but written by json's C encoder, which does not
    indent (a manifest of 10,000 runs: 0.09 s instead of 0.27 s, and a fifth smaller). Values json
    cannot encode are written as their ``str``."""
    inner = "\n" + " " * (level + 1)
    if isinstance(value, dict) and value and all(isinstance(k, str) for k in value):
        items = [f"{json.dumps(k)}: {json_text(v, level + 1)}" for k, v in value.items()]
    elif isinstance(value, (list, tuple)) and value:
        items = [json.dumps(v, default=str) for v in value]
    else:
        return json.dumps(value, default=str, indent=1 if level == 0 else None)
    brackets = "{}" if isinstance(value, dict) else "[]"
    return brackets[0] + inner + ("," + inner).join(items) + "\n" + " " * level + brackets[1]


def write_json(path: Path, value) -> None:
    """``value`` as :func:`json_text`, atomically (:func:`write_atomic`)."""
    write_atomic(path, (json_text(value) + "\n").encode())


def chunk_path(root: Path, chunk_id: int) -> Path:
    return root / "chunks" / f"chunk-{chunk_id:05d}.npz"


def write_chunk(root: Path, chunk_id: int, run_ids, records: dict, meta: dict) -> str:
    """A chunk's records file: its records (leading run axis), run ids and a JSON ``meta``;
    returns its sha256. :func:`finish_chunk` writes it with its state and checksum files."""
    import io

    buf = io.BytesIO()
    np.savez(buf, run_ids=np.asarray(run_ids, np.int64), meta=np.array(json.dumps(meta)), **records)
    return write_atomic(chunk_path(root, chunk_id), buf.getvalue())


def state_path(root: Path, chunk_id: int) -> Path:
    return root / "chunks" / f"state-{chunk_id:05d}.npz"


def write_state(root: Path, chunk_id: int, run_ids, final: dict) -> str:
    """The final states of a chunk's runs (``{'pose': [n, 3], 'regions.genome': [n, ...], ...}``,
    leading run axis), compressed; returns its sha256. Written before the chunk's records."""
    import io

    buf = io.BytesIO()
    np.savez_compressed(buf, run_ids=np.asarray(run_ids, np.int64), **final)
    return write_atomic(state_path(root, chunk_id), buf.getvalue())


def checksum_path(root: Path, chunk_id: int) -> Path:
    return root / "chunks" / f"chunk-{chunk_id:05d}.sha256"


def finish_chunk(root: Path, chunk_id: int, run_ids, records: dict, meta: dict, final: dict | None = None) -> dict:
    """Write a finished chunk: the final states ``final`` (online runs), then the records, then
    the checksum file ``chunk-NNNNN.sha256`` (``sha256sum`` format: one ``DIGEST  FILE`` line per
    file), whose existence says the chunk is finished. Returns ``{file name: sha256}``."""
    digests = {}
    if final is not None:
        digests[state_path(root, chunk_id).name] = write_state(root, chunk_id, run_ids, final)
    digests[chunk_path(root, chunk_id).name] = write_chunk(root, chunk_id, run_ids, records, meta)
    write_atomic(checksum_path(root, chunk_id), "".join(f"{d}  {n}\n" for n, d in sorted(digests.items())).encode())
    return digests


def chunk_done(root: Path, chunk_id: int, manifest: dict) -> bool:
    """Whether chunk ``chunk_id`` of the store ``root`` (its ``manifest``) is finished: its
    checksum file exists. In a store written before checksums were kept (no ``checksums`` in its
    manifest), a chunk without one is finished when its records file exists."""
    if checksum_path(root, chunk_id).is_file():
        return True
    return CHECKSUMS not in manifest and chunk_path(root, chunk_id).is_file()


# ----------------------------------------------------------------------------
# checking finished chunks

_DIGEST = re.compile(r"[0-9a-f]{64}")
_UNREADABLE = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error)  # what np.load raises


class Damaged(Exception):
    """A finished chunk whose files do not hold what its checksum file or the manifest says."""

    def __init__(self, path: Path, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path = path


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def chunk_digests(root: Path, chunk_id: int) -> dict[str, str] | None:
    """``{file name: sha256}`` from chunk ``chunk_id``'s checksum file (None without one);
    :class:`Damaged` when it is unreadable, malformed or has no line for the records file."""
    path = checksum_path(root, chunk_id)
    try:
        text = path.read_text(encoding="ascii")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise Damaged(path, f"cannot be read ({exc})") from None
    names = (chunk_path(root, chunk_id).name, state_path(root, chunk_id).name)
    digests = {}
    for line in text.splitlines():
        digest, sep, name = line.partition("  ")
        if not sep or name not in names or not _DIGEST.fullmatch(digest):
            raise Damaged(path, f"expected lines 'SHA256  FILE' naming {' or '.join(names)}, got {line[:80]!r}")
        digests[name] = digest
    if names[0] not in digests:
        raise Damaged(path, f"has no checksum of {names[0]}")
    return digests


def check_file(root: Path, name: str, digests: dict[str, str], chunk_id: int) -> None:
    """:class:`Damaged` unless ``chunks/name`` has the sha256 the checksum file gives it."""
    path = root / "chunks" / name
    sums = checksum_path(root, chunk_id).name
    try:
        actual = sha256_file(path)
    except FileNotFoundError:
        raise Damaged(path, f"missing, though {sums} lists it") from None
    except OSError as exc:
        raise Damaged(path, f"cannot be read ({exc.strerror})") from None
    if actual != digests[name]:
        raise Damaged(path, f"its sha256 is not the one in {sums} (truncated, changed or replaced)")


def _ids(ids) -> str:
    ids = [int(i) for i in ids]
    if len(ids) > 2 and ids == list(range(ids[0], ids[0] + len(ids))):
        return f"{ids[0]}..{ids[-1]}"
    return ", ".join(map(str, ids[:8])) + (f", ... ({len(ids)} runs)" if len(ids) > 8 else "")


def read_chunk(root: Path, manifest: dict, chunk: dict, everything: bool = True) -> dict[str, np.ndarray]:
    """The records of the finished ``chunk`` (an entry of the manifest's chunks), every field
    (or, without ``everything``, ``fitness`` only); :class:`Damaged` when its file cannot be read
    or does not hold the manifest's runs of that chunk with their ``fitness`` over every generation."""
    path = chunk_path(root, chunk["id"])
    n, generations = len(chunk["runs"]), manifest["sweep"]["generations"]
    try:
        loaded = np.load(path)
        if not hasattr(loaded, "files"):
            raise Damaged(path, "not an .npz archive")
        with loaded as data:
            if "run_ids" not in data.files:
                raise Damaged(path, "has no 'run_ids'")
            ids = data["run_ids"]
            if ids.ndim != 1 or ids.tolist() != chunk["runs"]:
                raise Damaged(path, f"holds runs {_ids(ids.ravel())}, but chunk {chunk['id']} of the manifest "
                              f"has runs {_ids(chunk['runs'])} (a chunk of another store or another place?)")
            if "fitness" not in data.files:
                raise Damaged(path, "has no 'fitness' records")
            names = [k for k in data.files if k not in ("run_ids", "meta")] if everything else ["fitness"]
            records = {k: data[k] for k in names}
    except FileNotFoundError:
        raise Damaged(path, "missing") from None
    except _UNREADABLE as exc:
        raise Damaged(path, f"cannot be read ({type(exc).__name__}: {exc})") from None
    for name, value in records.items():
        if value.ndim < 2 or value.shape[:2] != (n, generations):
            raise Damaged(path, f"'{name}' has shape {value.shape}, expected ({n}, {generations}, ...)")
    return records


def chunk_problem(root: Path, manifest: dict, chunk: dict) -> str | None:
    """Why the finished ``chunk`` cannot be trusted (a one-line message naming the file), or None:
    a checksum file that does not match its records or state file, or a records file that cannot be
    read or holds other runs than the manifest's (:func:`read_chunk`, reading ``fitness`` only)."""
    records = chunk_path(root, chunk["id"]).name
    try:
        digests = chunk_digests(root, chunk["id"]) or {}
        if digests:
            check_file(root, records, digests, chunk["id"])
        read_chunk(root, manifest, chunk, everything=False)
        for name in digests.keys() - {records}:  # the state file
            check_file(root, name, digests, chunk["id"])
    except Damaged as exc:
        return str(exc)
    return None


def discard_chunk(root: Path, chunk_id: int) -> None:
    """Make chunk ``chunk_id`` unfinished (its files are replaced when it is computed again)."""
    checksum_path(root, chunk_id).unlink(missing_ok=True)


def versions() -> dict:
    import jax
    import jaxlib

    from . import __version__

    return {"iaes_jax": __version__, "jax": jax.__version__, "jaxlib": jaxlib.__version__,
            "numpy": np.__version__, "python": platform.python_version()}


_JSON_TYPES = {dict: "an object", list: "a list", str: "a string", int: "a number", float: "a number",
               bool: "true or false", type(None): "null"}


def _json_type(value) -> str:
    return _JSON_TYPES.get(type(value), type(value).__name__)


def read_manifest(root: Path) -> dict:
    """The manifest of the store ``root``; a :class:`StoreError` naming the file when there is
    none, or when it is not the JSON object of a store (see :func:`manifest_problem`)."""
    path = Path(root) / MANIFEST
    if not path.is_file():
        raise StoreError(f"{root}: not a result store (no {MANIFEST})")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise StoreError(f"{path}: cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise StoreError(f"{path}: not UTF-8 text (byte {exc.start}); the store's manifest is damaged") from None
    except json.JSONDecodeError as exc:
        raise StoreError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno}); "
                         "the store's manifest is damaged") from None
    except RecursionError:
        raise StoreError(f"{path}: nested too deeply to be a store's manifest") from None
    if not isinstance(manifest, dict):
        raise StoreError(f"{path}: expected a JSON object, got {_json_type(manifest)}; the store's manifest is damaged")
    if manifest.get("format") != FORMAT:
        raise StoreError(f"{path}: expected a store of format {FORMAT}, got {manifest.get('format')!r}")
    problem = manifest_problem(manifest)
    if problem:
        raise StoreError(f"{path}: {problem}; the store's manifest is damaged")
    return manifest


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def manifest_problem(manifest: dict) -> str | None:
    """What makes ``manifest`` (a JSON object) unusable as a store's manifest, or None: the keys
    the code reads, their types, and that runs, groups and chunks refer to each other
    consistently (ids are positions; each chunk lists the runs that name it)."""
    kinds = {"fingerprint": str, "sweep": dict, "runs": list, "groups": list, "chunks": list, "phase_starts": list}
    for key, kind in kinds.items():
        if key not in manifest:
            return f"missing key '{key}'"
        if not isinstance(manifest[key], kind):
            return f"key '{key}': expected {_JSON_TYPES[kind]}, got {_json_type(manifest[key])}"
    generations = manifest["sweep"].get("generations")
    if not _is_int(generations) or generations < 1:
        return f"key 'sweep.generations': expected an integer >= 1, got {generations!r}"
    runs, groups, chunks = manifest["runs"], manifest["groups"], manifest["chunks"]
    seen: set[int] = set()
    for i, group in enumerate(groups):
        if not isinstance(group, dict) or not isinstance(group.get("family"), str):
            return f"groups[{i}]: expected an object with a 'family' string"
    for i, run in enumerate(runs):
        if not isinstance(run, dict):
            return f"runs[{i}]: expected an object, got {_json_type(run)}"
        if run.get("id") != i or not _is_int(run.get("id")):
            return f"runs[{i}]: expected 'id' {i}, got {run.get('id')!r}"
        for key, count in (("group", len(groups)), ("chunk", len(chunks))):
            if not _is_int(run.get(key)) or not 0 <= run[key] < count:
                return f"runs[{i}]: expected '{key}' an index of {key}s (0..{count - 1}), got {run.get(key)!r}"
        if not isinstance(run.get("point"), dict):
            return f"runs[{i}]: expected 'point' an object, got {_json_type(run.get('point'))}"
    for i, chunk in enumerate(chunks):
        if not isinstance(chunk, dict):
            return f"chunks[{i}]: expected an object, got {_json_type(chunk)}"
        if chunk.get("id") != i or not _is_int(chunk.get("id")):
            return f"chunks[{i}]: expected 'id' {i}, got {chunk.get('id')!r}"
        if not _is_int(chunk.get("group")) or not 0 <= chunk["group"] < len(groups):
            return f"chunks[{i}]: expected 'group' an index of groups, got {chunk.get('group')!r}"
        members = chunk.get("runs")
        if not isinstance(members, list) or not members:
            return f"chunks[{i}]: expected 'runs' a non-empty list of run ids"
        for r in members:
            if not _is_int(r) or not 0 <= r < len(runs) or runs[r]["chunk"] != i or r in seen:
                return f"chunks[{i}]: run {r!r} is not a run of this chunk in 'runs' (or is listed twice)"
            seen.add(r)
    if len(seen) != len(runs):
        return f"chunks: expected every one of the {len(runs)} runs in a chunk, got {len(seen)}"
    return None


def prepare(root: Path, manifest: dict, force: bool) -> str:
    """Make ``root`` ready for ``manifest``: 'new', 'resume' (same sweep), 'grown' (the store's
    sweep with more replicates, grid values or entries: see :func:`grow`) or 'replaced' (``force``).

    Never writes into a directory that holds anything else (but our lock and temporary files:
    :func:`ours`), never replaces a store of a different sweep without ``force``, and never one
    that another process is writing (:func:`other_writers`); a refusal says what differs. Call it
    holding the store's lock (:func:`store_lock`)."""
    root = Path(root)
    existing = root / MANIFEST
    if existing.is_file():
        old = read_manifest(root)
        if old["fingerprint"] == manifest["fingerprint"]:
            if compute_of(old) != compute_of(manifest) and not force and not all(
                    chunk_done(root, c["id"], old) for c in old["chunks"]):
                raise ComputeVersionError(root, old, "its unfinished chunks cannot be computed by this "
                                          "version; finish it with the version that made it, or pass --force "
                                          "to compute the whole store again")
            _drop_stale(root)
            return "resume"
        growable = _is_sweep(old) and _is_sweep(manifest)
        problems = growth_problems(old, manifest) if growable else []
        if growable and not problems and not force:
            _drop_stale(root)
            write_json(existing, grow(old, manifest))  # the new plan first; its chunks follow
            return "grown"
        if not force:
            why = (": " + "; ".join(problems) + f"; a store grows only by {GROWABLE}") if problems else ""
            raise StoreError(f"{root}: holds a different sweep ('{old['sweep']['name']}', fingerprint "
                             f"{old['fingerprint'][:12]}){why}; choose another --out or pass --force to replace it")
        busy = other_writers(root)
        if busy:
            raise StoreError(f"{root}: --force: another process is writing into this store ({busy[0]}); "
                             "a store in use is never replaced")
        for part in ("chunks", "processes"):
            shutil.rmtree(root / part, ignore_errors=True)
        _drop_stale(root)
        write_json(existing, manifest)  # atomic: the old manifest until the new one is complete
        return "replaced"
    check_directory(root)
    _drop_stale(root)  # e.g. the first manifest's temporary file, left by a kill
    write_json(existing, manifest)
    return "new"


_TEMPORARY = re.compile(r"\..+\.tmp-\d+")  # write_atomic's temporary names


def ours(name: str) -> bool:
    """Whether a file named ``name`` in a store's directory is one iaes-jax leaves besides the
    data: a lock file (:func:`store_lock`) or the temporary file of a write a kill interrupted."""
    return name == LOCK or name.startswith(PROCESS_LOCK) or bool(_TEMPORARY.fullmatch(name))


def check_directory(root: Path) -> None:
    """Refuse (StoreError) a ``root`` that is a file, or a directory that is not a result store
    and holds anything but our own lock and temporary files (:func:`ours`); a missing one is fine."""
    root = Path(root)
    if not root.exists() or (root / MANIFEST).is_file():
        if root.exists() and not root.is_dir():
            raise StoreError(f"{root}: exists and is not a directory")
        return
    if not root.is_dir():
        raise StoreError(f"{root}: exists and is not a directory")
    if any(not ours(p.name) for p in root.iterdir()):
        raise StoreError(f"{root}: exists and is not a result store; refusing to write into it")


# ----------------------------------------------------------------------------
# locking: one writer per store (and per process of a multi-process sweep)

LOCK = ".lock"  # held by the store's one writer: a sweep's process 0, or `iaes baseline`
PROCESS_LOCK = ".lock-process-"  # + I: held by process I > 0 of a multi-process sweep
_UNSUPPORTED = {errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL}


def process_lock(process_id: int) -> str:
    """The name of the lock file process ``process_id`` (> 0) of a multi-process sweep holds."""
    return f"{PROCESS_LOCK}{process_id}"


def _holder(path: Path) -> str:
    """Who holds the lock file ``path``, as its holder wrote it."""
    try:
        info = json.loads(path.read_text())
        return f"pid {info['pid']} on host {info['host']}, since {info['since']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "a process that has not written its pid yet"


@contextmanager
def store_lock(root: str | Path, name: str = LOCK):
    """Hold the lock file ``root/name`` exclusively for the ``with`` block (``fcntl.flock``,
    non-blocking), with this process's pid, host and start time written into it.

    A second holder is refused (StoreError) with the first one's pid and host. The operating
    system releases the lock when its process ends, however it ends, so a killed sweep never
    blocks the next one; the file itself stays (removing it would race with a new holder).
    ``root`` is created if missing; a directory that is not a store is refused before anything
    is written into it (:func:`check_directory`). On a file system without ``flock`` the block
    runs unlocked, with a warning on stderr."""
    root = Path(root)
    check_directory(root)
    path = root / name
    try:
        root.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise StoreError(f"{path}: cannot create the store's lock file ({exc.strerror})") from None
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                if exc.errno in _UNSUPPORTED:
                    print(f"{path}: cannot lock ({exc.strerror}); nothing stops a second writer of this store",
                          file=sys.stderr)
                elif exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise StoreError(f"{root}: in use: another process holds its lock {name} ({_holder(path)}); "
                                     "wait for it to finish, or choose another --out") from None
                else:
                    raise StoreError(f"{path}: cannot lock the store ({exc.strerror})") from None
        info = {"pid": os.getpid(), "host": socket.gethostname(),
                "since": time.strftime("%Y-%m-%d %H:%M:%S %z")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        yield path
    finally:
        os.close(fd)  # releases the lock


def other_writers(root: Path) -> list[str]:
    """The holders (:func:`_holder`) of the process locks in ``root`` that some other process
    (or another open file here) holds now: the processes > 0 of a multi-process sweep writing
    their chunks."""
    if fcntl is None:
        return []
    busy = []
    for path in sorted(Path(root).glob(PROCESS_LOCK + "*")):
        try:
            fd = os.open(path, os.O_RDONLY)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in _UNSUPPORTED:
                busy.append(f"{path.name}: {_holder(path)}")
        finally:
            os.close(fd)
    return busy


def concat_records(parts: list[dict[str, np.ndarray]], counts: list[int], present_in: list[dict] | None = None):
    """Records of several parts (``counts[i]`` runs each) as one: ``(records, present)``.

    A field some runs lack (an offline baseline records only ``fitness``) becomes a float
    array with NaN in their rows, never a made-up 0; ``present[field]`` is then the ``[runs]``
    bool mask of the rows that really have it (fields every run has are not in ``present``).
    ``present_in[i]`` gives such masks of part i, if it is itself partial."""
    present_in = present_in or [{} for _ in parts]
    records, present = {}, {}
    for name in dict.fromkeys(k for p in parts for k in p):
        masks = [mask.get(name, np.full(n, name in p)) for p, mask, n in zip(parts, present_in, counts)]
        if all(m.all() for m in masks):
            records[name] = np.concatenate([p[name] for p in parts])
            continue
        template = next(p[name] for p in parts if name in p)
        dtype = np.result_type(template.dtype, np.float32)
        records[name] = np.concatenate([p[name].astype(dtype) if name in p else
                                        np.full((n, *template.shape[1:]), np.nan, dtype)
                                        for p, n in zip(parts, counts)])
        present[name] = np.concatenate(masks)
    return records, present


def _drop_stale(root: Path) -> None:
    """Remove the temporary files of writes a kill interrupted (in the store and its chunks and
    processes folders), unless another process may be writing them (holds a process lock)."""
    if other_writers(root):
        return
    for folder in (root, root / "chunks", root / "processes"):
        for stale in folder.glob(".*.tmp-*"):
            if _TEMPORARY.fullmatch(stale.name):
                stale.unlink(missing_ok=True)


# ----------------------------------------------------------------------------
# growing a store

GROWABLE = "more replicates, new grid values or new algorithm entries"
_FIXED = ("name", "arena", "task", "generations", "steps", "seed", "noise")
_PROBLEMS_SHOWN = 3  # run-level problems listed before "and N more"


def _is_sweep(manifest: dict) -> bool:
    """A store written by ``iaes sweep`` (not, e.g., by ``iaes baseline``)."""
    return "sweep_text" in manifest and "kind" not in manifest


def _plain(value):
    """``value`` as it reads back from a manifest (JSON round trip: tuples become lists)."""
    return json.loads(json.dumps(value, default=str))


def _show(value) -> str:
    return f"'{value}'" if isinstance(value, str) else json.dumps(value, sort_keys=True)


def _phases(sweep: dict) -> list:
    """The explicit phases of a resolved sweep ([] for a single phase without changes)."""
    phases = sweep["phases"]
    if len(phases) == 1 and set(phases[0]) <= {"generations", "task"}:
        return []
    return phases


def _identity(run: dict) -> tuple:
    """What names a run across sweeps: (entry, grid point, replicate)."""
    return run["entry"], json.dumps(run["point"], sort_keys=True), run["replicate"]


def _run_name(run: dict) -> str:
    point = ", ".join(f"{k}={v}" for k, v in run["point"].items())
    return f"run {run['id']} ('{run['entry']}'{' ' + point if point else ''}, replicate {run['replicate']})"


def sweep_differences(old: dict, new: dict) -> list[str]:
    """Why the resolved sweep ``new`` cannot grow a store of the resolved sweep ``old`` (both as
    in a manifest's ``sweep``), one line per difference: anything but more replicates, new grid
    values and new algorithm entries. Empty when it can (as far as the sweeps show)."""
    old, new = _plain(old), _plain(new)
    out = [f"{key}: store has {_show(old.get(key))}, file has {_show(new.get(key))}"
           for key in _FIXED if old.get(key) != new.get(key)]
    speeds = (old.get("speed_source", "commanded"), new.get("speed_source", "commanded"))  # older stores: commanded
    if speeds[0] != speeds[1]:
        out.append(f"speed_source: store has '{speeds[0]}', file has '{speeds[1]}'"
                   + (" (stores of iaes-jax < 0.2 scored the commanded speeds)" if "speed_source" not in old else ""))
    if old.get("arena_text") != new.get("arena_text"):
        out.append("arena_text: the arena file's text differs from the one kept in the store")
    if _phases(old) != _phases(new):
        out.append(f"phases: store has {_show(_phases(old))}, file has {_show(_phases(new))}")
    if new["replicates"] < old["replicates"]:
        out.append(f"replicates: store has {old['replicates']}, file has {new['replicates']} (a store does not shrink)")
    entries = {e["name"]: e for e in new["algorithms"]}
    for e in old["algorithms"]:
        other = entries.get(e["name"])
        if other is None:
            out.append(f"algorithms: the store's entry '{e['name']}' is not in the file")
            continue
        for key in ("algorithm", "params"):
            if e[key] != other[key]:
                out.append(f"algorithms '{e['name']}': {key}: store has {_show(e[key])}, file has {_show(other[key])}")
    for key, values in old["grid"].items():
        if key not in new["grid"]:
            out.append(f"grid.{key}: store has {_show(values)}, file has no such key")
            continue
        gone = [v for v in values if v not in new["grid"][key]]
        if gone:
            out.append(f"grid.{key}: the store's value(s) {', '.join(_show(v) for v in gone)} are not in the file")
    return out


def match_runs(old_runs: list[dict], new_runs: list[dict]) -> tuple[dict[int, int], list[str]]:
    """``(config_map, problems)``: each stored run matched, by (entry, grid point, replicate), to
    the run of the new plan with the same full parameters and capacities; ``config_map`` maps the
    store's config indices to the new sweep's, ``problems`` lists the runs that do not match."""
    old_runs, new_runs = _plain(old_runs), _plain(new_runs)
    by_identity = {_identity(r): r for r in new_runs}
    config_map, problems = {}, []
    for run in old_runs:
        other = by_identity.get(_identity(run))
        if other is None:
            problems.append(f"{_run_name(run)} of the store is not in the file's sweep")
            continue
        for key in ("algorithm", "params", "capacities"):
            a, b = run[key], other[key]
            if a == b:
                continue
            if isinstance(a, dict) and isinstance(b, dict):
                problems += [f"{_run_name(run)}: {key}.{k}: store has {_show(a.get(k))}, file has {_show(b.get(k))}"
                             for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
            else:
                problems.append(f"{_run_name(run)}: {key}: store has {_show(a)}, file has {_show(b)}")
        if run["algorithm"] == "offline-es" and run["config"] != other["config"]:
            problems.append(f"{_run_name(run)}: an offline-es run's training key uses its configuration index, "
                            f"which would change from {run['config']} to {other['config']} (put new entries "
                            "and grid values after the offline-es configurations)")
        config_map[run["config"]] = other["config"]
    if len(problems) > _PROBLEMS_SHOWN:
        problems = problems[:_PROBLEMS_SHOWN] + [f"and {len(problems) - _PROBLEMS_SHOWN} more"]
    return config_map, problems


def growth_problems(old: dict, new: dict) -> list[str]:
    """Why the store manifest ``old`` cannot grow into the fresh manifest ``new`` (empty: it can)."""
    problems = sweep_differences(old["sweep"], new["sweep"])
    if compute_of(old) != compute_of(new):
        problems.append(f"compute: store has version {compute_of(old)}, this iaes-jax computes version "
                        f"{compute_of(new)} (new runs would not be comparable)")
    new_keys = set(new["sweep"]["grid"]) - set(old["sweep"]["grid"])
    old_entries = {e["name"] for e in old["sweep"]["algorithms"]}
    for key in sorted(new_keys):
        touched = sorted({r["entry"] for r in new["runs"] if r["entry"] in old_entries and key in r["point"]})
        if touched:
            problems.append(f"grid.{key}: a new grid key, which changes the grid points of the store's "
                            f"entries {', '.join(repr(t) for t in touched)}")
    return problems or match_runs(old["runs"], new["runs"])[1]


def grow(old: dict, new: dict) -> dict:
    """The manifest of the store ``old`` grown to the sweep of the fresh manifest ``new``
    (``runner.build_manifest``); a :class:`StoreError` lists the problems if it cannot grow.

    The stored runs keep their ids, groups and chunks (their config indices, and their groups'
    config lists, are renumbered to the new sweep's configs). The runs of ``new`` not in the
    store get ids after them, in ``new``'s expansion order, and new compile groups (one per
    group of ``new`` that has new runs, with that group's configs, so a group's static config is
    what a fresh store of ``new`` would use) in new chunks of at most the store's ``chunk_runs``.
    Everything else (the sweep, its text, the fingerprint) is ``new``'s; ``growth`` keeps what
    the store was before each grow."""
    new = _plain(new)
    problems = growth_problems(old, new)
    if problems:
        raise StoreError("; ".join(problems))
    config_map, _ = match_runs(old["runs"], new["runs"])
    have = {_identity(r) for r in old["runs"]}
    runs = [{**r, "config": config_map[r["config"]]} for r in old["runs"]]
    groups = [{**g, "configs": [config_map[c] for c in g["configs"]]} for g in old["groups"]]
    chunks = [dict(c) for c in old["chunks"]]
    added = []
    for r in new["runs"]:
        if _identity(r) not in have:
            added.append({**r, "id": len(runs) + len(added)})
    for fresh in new["groups"]:
        members = [r for r in added if r["group"] == fresh["id"]]
        if not members:
            continue
        group = {**fresh, "id": len(groups), "runs": len(members), "chunk_size": min(old["chunk_runs"], len(members))}
        groups.append(group)
        for start in range(0, len(members), group["chunk_size"]):
            chunk = {"id": len(chunks), "group": group["id"], "runs": []}
            for r in members[start:start + group["chunk_size"]]:
                r.update(group=group["id"], chunk=chunk["id"])
                chunk["runs"].append(r["id"])
            chunks.append(chunk)
    before = {"fingerprint": old["fingerprint"], "runs": len(old["runs"]), "chunks": len(old["chunks"]),
              "sweep_text": old["sweep_text"], "versions": old.get("versions")}
    grown = {**new, "status": "running", "chunk_runs": old["chunk_runs"], "runs": runs + added, "groups": groups,
             "chunks": chunks, "growth": old.get("growth", []) + [before]}
    if CHECKSUMS not in old:  # its chunks have no checksum files: they stay finished, unverified
        grown.pop(CHECKSUMS, None)
    return grown


@dataclass
class Store:
    """A loaded store: the manifest, the runs table and the records in run-id order.

    A record field that only some runs have (offline baselines record ``fitness`` alone)
    is NaN in the other runs' rows; :meth:`has` says which rows really have it."""

    root: Path
    manifest: dict
    runs: list[dict]
    records: dict[str, np.ndarray]  # field -> [runs, generations, ...]
    present: dict[str, np.ndarray] = field(default_factory=dict)  # field -> [runs] bool, where partial
    sources: list | None = None  # merged stores: (store, run id there) of each run
    unverified: list[Path] = field(default_factory=list)  # records files read without a checksum (old stores)

    def has(self, name: str) -> np.ndarray:
        """``[runs]`` bool: which runs recorded the field ``name``."""
        if name not in self.records:
            return np.zeros(len(self.runs), bool)
        return self.present.get(name, np.ones(len(self.runs), bool))

    def select(self, **where) -> np.ndarray:
        """Rows of ``records`` (for a complete store, the run ids) of the runs matching ``where``:
        run keys such as ``entry`` or ``replicate``, or a parameter such as ``epsilon``."""
        def value(run, key):
            return run[key] if key in run else run["params"].get(key)
        return np.array([i for i, r in enumerate(self.runs) if all(value(r, k) == v for k, v in where.items())],
                        int)

    def family(self, run_id: int) -> str:
        """The algorithm family of run ``run_id`` (``'iaes'``, ``'one_plus_one'``, a plugin's family,
        ``'offline_es'``, ``'baseline'``): that of its compile group."""
        run = self._run(run_id)
        if self.sources is not None:
            store, original = self.sources[run["id"]]
            return store.family(original)
        return self.manifest["groups"][run["group"]]["family"]

    def final_state(self, run_id: int) -> dict[str, np.ndarray]:
        """Run ``run_id``'s state after its last generation, read from its chunk's state file:
        ``{'pose': [3], 'regions.paratope': [K, E], 'regions.genome': [K, H, P], ...}`` for iAES,
        ``{'pose': [3], 'champion': [P], 'champion_fitness': [], ...}`` for the (1+1) (see the
        module docstring). A StoreError for an offline baseline's run (no archive), a run id the
        store does not have, an unfinished chunk, or a store written without state files."""
        if self.sources is not None:
            store, original = self.sources[self._run(run_id)["id"]]
            return store.final_state(original)
        run = self._run(run_id)
        family = self.family(run_id)
        if family in NO_ARCHIVE_FAMILIES:
            raise StoreError(f"{self.root}: run {run_id} ({run['algorithm']}) is an offline baseline: it keeps no "
                             "archive, so it has no final state")
        if not chunk_done(self.root, run["chunk"], self.manifest):
            raise StoreError(f"{self.root}: run {run_id} is in chunk {run['chunk']}, which is not finished yet")
        path = state_path(self.root, run["chunk"])
        try:
            digests = chunk_digests(self.root, run["chunk"]) or {}
            if path.name in digests:
                check_file(self.root, path.name, digests, run["chunk"])
        except Damaged as exc:
            if not path.is_file():
                raise StoreError(f"{self.root}: no final state for run {run_id}: {path.name} is missing, though "
                                 f"{checksum_path(self.root, run['chunk']).name} lists it; "
                                 f"{_again(self.manifest)}") from None
            raise StoreError(f"{exc}: a damaged chunk; {_again(self.manifest)}") from None
        if not path.is_file():
            raise StoreError(f"{self.root}: no final state for run {run_id}: {path.name} is missing (a store written "
                             "by an iaes-jax that did not keep final states); run the sweep into a new store")
        try:
            with np.load(path) as data:
                rows = np.flatnonzero(data["run_ids"] == run_id)
                if rows.size == 1:
                    return {k: data[k][rows[0]] for k in data.files if k != "run_ids"}
        except _UNREADABLE + (AttributeError,) as exc:  # an unverified (old) store's damaged state file
            raise StoreError(f"{path}: cannot be read ({type(exc).__name__}: {exc}); a damaged chunk; "
                             f"{_again(self.manifest)}") from None
        raise StoreError(f"{path}: expected run {run_id} once in run_ids, found it {rows.size} times")

    def _run(self, run_id) -> dict:
        runs = self.manifest["runs"]
        if isinstance(run_id, bool) or not isinstance(run_id, (int, np.integer)) or not 0 <= run_id < len(runs):
            raise StoreError(f"{self.root}: no run {run_id!r}: expected an id in 0..{len(runs) - 1}")
        return runs[int(run_id)]

    @property
    def generations(self) -> int:
        return self.manifest["sweep"]["generations"]

    @property
    def phase_starts(self) -> list[int]:
        return self.manifest["phase_starts"]


def _again(manifest: dict) -> str:
    command = "iaes baseline" if manifest.get("kind") == "baseline" else "iaes sweep"
    return f"re-run the same `{command}` command to compute it again"


def open_store(root: str | Path, allow_partial: bool = False) -> Store:
    """Load a result store. An incomplete store is an error unless ``allow_partial``, in which
    case only the runs of finished chunks are returned.

    Every finished chunk is checked as it is read: its records file must have the sha256 its
    checksum file gives (``chunks/chunk-NNNNN.sha256``) and hold the manifest's runs of that
    chunk; a damaged chunk is a StoreError naming its file (also with ``allow_partial``). The
    records files of a store written before checksums were kept are read unverified (listed in
    :attr:`Store.unverified`)."""
    root = Path(root)
    if not root.exists():
        raise StoreError(f"{root}: no such result store")
    manifest = read_manifest(root)
    missing = [c["id"] for c in manifest["chunks"] if not chunk_done(root, c["id"], manifest)]
    if missing and not allow_partial:
        raise StoreError(f"{root}: incomplete store: {len(missing)} of {len(manifest['chunks'])} chunks missing "
                         f"(first: {missing[0]}); re-run the same `iaes sweep` command to finish it")
    parts, ids, unverified = [], [], []
    for chunk in manifest["chunks"]:
        if chunk["id"] in missing:
            continue
        try:
            digests = chunk_digests(root, chunk["id"])
            if digests is None:
                unverified.append(chunk_path(root, chunk["id"]))
            else:
                check_file(root, chunk_path(root, chunk["id"]).name, digests, chunk["id"])
            parts.append(read_chunk(root, manifest, chunk))
        except Damaged as exc:
            raise StoreError(f"{exc}: a damaged chunk; {_again(manifest)}") from None
        ids.append(np.asarray(chunk["runs"], np.int64))
    if not parts:
        return Store(root, manifest, [], {}, unverified=unverified)
    records, present = concat_records(parts, [len(i) for i in ids])
    ids = np.concatenate(ids)
    order = np.argsort(ids)
    records = {k: v[order] for k, v in records.items()}
    present = {k: v[order] for k, v in present.items()}
    runs = [manifest["runs"][i] for i in ids[order]]
    return Store(root, manifest, runs, records, present, unverified=unverified)


FINITE_FIELDS = ("fitness", "x", "y")  # record fields that are finite in every run that records them


def nonfinite_runs(store: Store, fields: tuple[str, ...] = FINITE_FIELDS) -> dict[int, list[str]]:
    """``{run id: [field, ...]}``: the runs whose records of ``fields`` hold NaN or inf. Only the
    rows that really record a field are looked at (:meth:`Store.has`): an offline baseline's
    ``x`` and ``y`` are NaN by design, as it records only ``fitness``."""
    bad: dict[int, list[str]] = {}
    for name in fields:
        if name not in store.records:
            continue
        values = store.records[name].reshape(len(store.runs), -1)
        rows = np.flatnonzero(store.has(name) & ~np.isfinite(values).all(axis=1))
        for row in rows:
            bad.setdefault(int(store.runs[row]["id"]), []).append(name)
    return dict(sorted(bad.items()))


def merge_stores(stores: list[Store]) -> Store:
    """Several stores as one (e.g. an online sweep and an offline baseline): runs renumbered, each
    with the name of its ``store``; they must have the same number of generations. Replicates pair
    across stores only when the stores share their seed (same start poses); otherwise they are
    made distinct, so comparisons across the stores are unpaired."""
    if len(stores) == 1:
        return stores[0]
    generations = {s.generations for s in stores}
    if len(generations) > 1:
        raise StoreError("stores: expected the same number of generations in every store, got "
                         + ", ".join(f"{s.root}: {s.generations}" for s in stores))
    seeds = {s.manifest["sweep"].get("seed") for s in stores}
    runs, sources = [], []
    for s in stores:
        for run in s.runs:
            replicate = run["replicate"] if len(seeds) == 1 else f"{s.manifest['sweep'].get('seed')}/{run['replicate']}"
            runs.append({**run, "id": len(runs), "store": str(s.root), "replicate": replicate})
            sources.append(s.sources[run["id"]] if s.sources is not None else (s, run["id"]))
    records, present = concat_records([s.records for s in stores], [len(s.runs) for s in stores],
                                      [s.present for s in stores])
    starts = sorted({g for s in stores for g in s.phase_starts})
    manifest = {**stores[0].manifest, "runs": runs, "phase_starts": starts,
                "sweep": {**stores[0].manifest["sweep"],
                          "name": " + ".join(s.manifest["sweep"]["name"] for s in stores)}}
    return Store(stores[0].root, manifest, runs, records, present, sources,
                 [path for s in stores for path in s.unverified])
