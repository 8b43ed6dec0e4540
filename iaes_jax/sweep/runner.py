"""Running a sweep into a result store: compile groups, chunks, resume, several processes.

Runs sharing a compile group (algorithm family + capacities) run as one jitted,
vmapped program per chunk of at most ``chunk_runs`` runs (every chunk of a group
is padded to the same size, so a group compiles once), sharded over the local
devices. Chunk ``i`` belongs to process ``i % num_processes``; each process
writes its chunks into the same store: the final states of its runs first, then
its records, then the chunk's checksum file (:func:`.store.finish_chunk`). Process 0
holds the store's lock for the whole sweep, process I > 0 a lock of its own
(:func:`.store.store_lock`). Chunks already in the store are skipped (after a check:
a damaged one is said on stderr and computed again), so re-running the same
command resumes an interrupted sweep. A sweep file that adds replicates, grid
values or algorithm entries to a store's sweep grows the store
(:func:`.store.grow`): only the new runs are computed, in new chunks (which are
dealt to processes by the same rule). Progress (run-generations, updated after
every block of generations) goes to stderr.
"""
from __future__ import annotations

import hashlib
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

from ..algos import inert_parameters
from ..batch import batch_shapes, block_length, compile_groups, execute, run_inputs, run_static, traced_programs
from ..cache import cache_enabled, compile_counts
from ..devices import padded_size, run_sharding
from ..errors import UsageError
from ..progress import Progress
from ..schema import SpecError
from ..schedule import phase_starts
from ..sizes import JAX_OVERHEAD, available_bytes, check_fits, run_bytes
from .. import store as st
from .estimate import Throughput, throughput
from .spec import SweepSpec, parse_sweep


def plan(spec: SweepSpec, chunk_runs: int):
    """``(runs, groups, chunks)``: the runs table with group and chunk of each run, the compile
    groups and the chunks (lists of run ids), all plain JSON data."""
    if chunk_runs < 1:
        raise UsageError(f"--chunk-runs: expected an integer >= 1, got {chunk_runs}")
    runs = spec.runs
    groups, chunks = [], []
    for g, members in enumerate(compile_groups(spec.configs)):
        first = spec.configs[members[0]]
        ids = [r["id"] for r in runs if r["config"] in members]
        size = min(chunk_runs, len(ids))
        groups.append({"id": g, "family": first.family, "capacities": dict(first.capacities),
                       "configs": members, "runs": len(ids), "chunk_size": size})
        for start in range(0, len(ids), size):
            chunk = {"id": len(chunks), "group": g, "runs": ids[start:start + size]}
            for i in chunk["runs"]:
                runs[i].update(group=g, chunk=chunk["id"])
            chunks.append(chunk)
    for run in runs:
        config = spec.configs[run["config"]]
        run["family"] = config.family
        run["params"] = config.params
        run["capacities"] = dict(config.capacities)
    return runs, groups, chunks


def plugin_provenance(spec: SweepSpec) -> list[dict]:
    """Where each plugin family the sweep runs came from (``algos.PLUGINS``): family, module, its
    file and the file's sha256, algorithm names and who registered it. Empty without plugins."""
    from ..algos import PLUGINS

    out = []
    for family in dict.fromkeys(c.family for c in spec.configs):
        plugin = PLUGINS.get(family)
        if plugin is None:
            continue
        digest = None
        if plugin.file:
            try:
                digest = hashlib.sha256(Path(plugin.file).read_bytes()).hexdigest()
            except OSError:
                pass
        out.append({"family": family, "module": plugin.module, "file": plugin.file, "sha256": digest,
                    "algorithms": list(plugin.algorithms), "registered_by": plugin.source})
    return out


def build_manifest(spec: SweepSpec, chunk_runs: int) -> dict:
    runs, groups, chunks = plan(spec, chunk_runs)
    plugins = plugin_provenance(spec)
    return {
        "format": st.FORMAT, "compute": st.COMPUTE, "fingerprint": spec.fingerprint(), "status": "running",
        "sweep": {**spec.resolved(), "description": spec.description, "source": spec.source},
        "sweep_text": spec.sweep_text, "chunk_runs": chunk_runs,
        "phase_starts": phase_starts(spec.schedule()),
        "runs": runs, "groups": groups, "chunks": chunks, "versions": st.versions(), st.CHECKSUMS: "sha256",
        **({"plugins": plugins} if plugins else {}),
    }


def spec_from_manifest(manifest: dict) -> SweepSpec:
    """The sweep of a store, rebuilt from the texts it keeps (no outside file needed; a plugin
    family must be importable: the sweep text's ``plugins`` key imports its modules, an installed
    plugin loads by its entry point, one registered from Python must be registered again).

    Stores written before the speed source existed scored the commanded wheel speeds."""
    sweep = manifest["sweep"]
    try:
        spec = parse_sweep(manifest["sweep_text"], sweep["source"], arena_text=sweep["arena_text"])
    except SpecError as exc:
        plugins = manifest.get("plugins") or []
        if not plugins:
            raise
        used = ", ".join(f"'{p['family']}' from module {p['module']} (registered by {p['registered_by']})"
                         for p in plugins)
        raise SpecError(f"{exc}; this store's runs use the plugin families {used}: make the module importable "
                        "(the sweep file's plugins key, an installed entry point, IAES_PLUGINS, or "
                        "iaes_jax.register_family before rebuilding)") from None
    if "speed_source" not in sweep:
        spec.speed_source = "commanded"
    return spec


def _clock(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "--:--"
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


def run_sweep(spec: SweepSpec, out: str | Path, chunk_runs: int = 2048, force: bool = False,
              process_id: int = 0, num_processes: int = 1, progress: bool = True,
              wait_timeout: float = 6 * 3600.0, stop_after: int | None = None) -> dict:
    """Run (or resume) ``spec`` into the store ``out``; returns the final manifest (process 0)
    or this process's report. ``stop_after`` chunks computed, stop (for tests of resuming).

    The store is locked for the whole call (:func:`.store.store_lock`): process 0 holds the
    store's lock, so a second sweep (or ``--force``) on it is refused while this one runs;
    process I > 0 holds a lock of its own once it has joined the store, which ``--force``
    also respects."""
    root = Path(out)
    start = time.perf_counter()
    manifest = build_manifest(spec, chunk_runs)
    check_fits(memory_needed(spec, manifest)[0], f"sweep '{spec.name}'")  # before anything is written
    planned_s = time.perf_counter() - start  # the check traced the programs the chunks compile: in the wall
    if process_id == 0:
        with st.store_lock(root):
            state = st.prepare(root, manifest, force)
            return _run_locked(spec, root, state, process_id, num_processes, progress, wait_timeout, stop_after,
                               planned_s)
    _wait_for_manifest(root, manifest["fingerprint"], wait_timeout)
    with st.store_lock(root, st.process_lock(process_id)):
        if st.read_manifest(root)["fingerprint"] != manifest["fingerprint"]:  # replaced before we locked
            raise st.StoreError(f"{root}: the store was replaced by another sweep while process {process_id} "
                                "joined it")
        return _run_locked(spec, root, "joined", process_id, num_processes, progress, wait_timeout, stop_after,
                           planned_s)


def _run_locked(spec: SweepSpec, root: Path, state: str, process_id: int, num_processes: int, progress: bool,
                wait_timeout: float, stop_after: int | None, planned_s: float) -> dict:
    """The body of :func:`run_sweep`, holding the lock: compute this process's chunks that are
    not finished (or are damaged), then (process 0) finalise the manifest. ``planned_s``: the
    seconds :func:`run_sweep` took before, counted in the session's wall."""
    import jax

    # the store's plan is the truth: its chunking wins on a resume, and a grown store numbers
    # its runs in the order they were added, not in the sweep's expansion order
    manifest = st.read_manifest(root)
    if state == "grown" and progress:
        before = manifest["growth"][-1]
        print(f"{root}: growing the store: {len(manifest['runs']) - before['runs']} new run(s) in "
              f"{len(manifest['chunks']) - before['chunks']} new chunk(s) after its {before['runs']} run(s)",
              file=sys.stderr)
    chunks = manifest["chunks"]
    mine = [c for c in chunks if c["id"] % num_processes == process_id]
    todo = [c for c in mine if not _finished(root, manifest, c)]
    generations = manifest["sweep"]["generations"]
    done_runs = sum(len(c["runs"]) for c in mine if c not in todo)
    bar = Progress(sum(len(c["runs"]) for c in mine) * generations, f"sweep {spec.name}", enabled=progress,
                   initial=done_runs * generations)
    schedule = spec.schedule()
    sharding = run_sharding()
    statics = {}
    session = {"started": time.time(), "state": state, "devices": [str(d) for d in sharding.mesh.devices.flat],
               "backend": jax.default_backend(), "chunks": [], "compile_s": 0.0, "run_s": 0.0}
    wall = time.perf_counter()
    cached_before = compile_counts()
    with bar:
        for n, chunk in enumerate(todo):
            if stop_after is not None and n >= stop_after:
                break
            group = manifest["groups"][chunk["group"]]
            runs = [manifest["runs"][i] for i in chunk["runs"]]
            bar.set_note(f"chunk {len(mine) - len(todo) + n + 1}/{len(mine)}, {group['family']}")
            if group["family"] == "offline_es":
                records, t = baseline_records(spec, runs)
                final = None  # an offline baseline keeps no archive
                bar.add(len(runs) * generations)
            else:
                if group["id"] not in statics:
                    statics[group["id"]] = run_static([spec.configs[c] for c in group["configs"]], spec.arena,
                                                      spec.steps)
                keys, algo_params = run_inputs([spec.configs[r["config"]] for r in runs],
                                               [r["replicate"] for r in runs], spec.seed)
                records, final, t = execute(statics[group["id"]], keys, algo_params, schedule, sharding,
                                            pad_to=group["chunk_size"], on_block=bar.on_block(len(runs)))
            meta = {"process": process_id, "devices": session["devices"], **t}
            st.finish_chunk(root, chunk["id"], chunk["runs"], records, meta, final)
            session["chunks"].append(chunk["id"])
            session["compile_s"] += t["compile_s"]
            session["run_s"] += t["run_s"]
    session["wall_s"] = time.perf_counter() - wall + planned_s
    cached = compile_counts()
    session["compiles_cached"] = cached["requests"] - cached_before["requests"]  # through the persistent cache
    session["cache_hits"] = cached["hits"] - cached_before["hits"]  # of those, loaded from it
    session["cache_on"] = cache_enabled()
    session["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    _record_session(root, process_id, session)
    if process_id != 0:
        return session
    return finalise(root, manifest, num_processes, wait_timeout if stop_after is None else 0.0)


def _finished(root: Path, manifest: dict, chunk: dict, then: str = "computing it again") -> bool:
    """Whether ``chunk`` is finished and sound; a damaged one (:func:`.store.chunk_problem`) is
    said on stderr (with ``then``, what happens next) and made unfinished, so that it is computed
    again."""
    if not st.chunk_done(root, chunk["id"], manifest):
        return False
    problem = st.chunk_problem(root, manifest, chunk)
    if problem is None:
        return True
    print(f"{problem}: chunk {chunk['id']} is damaged; {then}", file=sys.stderr)
    st.discard_chunk(root, chunk["id"])
    return False


def baseline_records(spec: SweepSpec, runs: list[dict]):
    """Records of offline-baseline runs: train each run's controller, evaluate it online-style."""
    if len(spec.phases) > 1:
        raise UsageError(f"{spec.source}: an offline baseline entry needs a sweep without phases")
    from ..baselines.run import records_from_fitness, train_and_evaluate

    start = time.perf_counter()
    fitness = np.zeros((len(runs), spec.generations), np.float32)
    by_config: dict[int, list[int]] = {}
    for i, run in enumerate(runs):
        by_config.setdefault(run["config"], []).append(i)
    for c, rows in by_config.items():
        params = spec.configs[c].params
        fitness[rows] = train_and_evaluate(spec.arena.source, spec.task, spec.generations, spec.steps,
                                           params["budget"], params["population"], spec.seed, c,
                                           [runs[i]["replicate"] for i in rows], spec.noise, spec.arena,
                                           spec.speed_source)
    return records_from_fitness(fitness), {"compile_s": 0.0, "run_s": 0.0, "baseline_s": time.perf_counter() - start}


def _wait_for_manifest(root: Path, fingerprint: str, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if st.read_manifest(root)["fingerprint"] == fingerprint:
                return "joined"
        except (st.StoreError, json.JSONDecodeError):
            pass
        time.sleep(0.2)
    raise st.StoreError(f"{root}: process 0 did not create the store within {timeout:.0f} s")


def _read_process(path: Path) -> dict:
    """A ``processes/process-I.json``; a StoreError naming it when it is not one."""
    try:
        report = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise st.StoreError(f"{path}: cannot be read as JSON ({exc}); remove it (it only reports timings)") from None
    if not isinstance(report, dict) or not isinstance(report.get("sessions"), list) or not all(
            isinstance(s, dict) for s in report["sessions"]):
        raise st.StoreError(f"{path}: expected an object with a 'sessions' list; remove it (it only reports timings)")
    return report


def _record_session(root: Path, process_id: int, session: dict) -> None:
    path = root / "processes" / f"process-{process_id}.json"
    previous = _read_process(path)["sessions"] if path.is_file() else []
    st.write_json(path, {"process": process_id, "sessions": previous + [session]})


def finalise(root: Path, manifest: dict, num_processes: int, wait_timeout: float) -> dict:
    """Process 0: wait for every chunk, check each (a damaged one counts as missing, and is said
    on stderr), then write the manifest with status, the chunks' checksums, processes and timings."""
    deadline = time.monotonic() + wait_timeout
    while True:
        missing = [c["id"] for c in manifest["chunks"] if not st.chunk_done(root, c["id"], manifest)]
        if not missing or time.monotonic() >= deadline:
            break
        time.sleep(0.5)
    chunks = []
    for chunk in manifest["chunks"]:
        chunk = {k: v for k, v in chunk.items() if k != "sha256"}
        if chunk["id"] not in missing:
            if _finished(root, manifest, chunk, "re-run the same command to compute it again"):
                digests = st.chunk_digests(root, chunk["id"])
                if digests:
                    chunk["sha256"] = digests
            else:
                missing.append(chunk["id"])
        chunks.append(chunk)
    missing.sort()
    processes = []
    for path in sorted((root / "processes").glob("process-*.json")):
        processes.append(_read_process(path))
    compute = sum(s["run_s"] for p in processes for s in p["sessions"])
    compile_s = sum(s["compile_s"] for p in processes for s in p["sessions"])
    wall = sum(s["wall_s"] for p in processes for s in p["sessions"] if p["process"] == 0)
    runs = len(manifest["runs"])
    online = sum(1 for r in manifest["runs"] if r["algorithm"] != "offline-es")  # baselines train instead
    steps = online * manifest["sweep"]["generations"] * manifest["sweep"]["steps"]
    peak = max(s.get("peak_rss_mib", 0.0) for p in processes for s in p["sessions"])
    counted = [s for p in processes for s in p["sessions"] if "cache_hits" in s]  # not in older stores
    cache = {"cache_on": any(s["cache_on"] for s in counted), "compiles_cached": sum(s["compiles_cached"] for s in
             counted), "cache_hits": sum(s["cache_hits"] for s in counted)} if counted else {}
    final = {**manifest, "chunks": chunks, "status": "incomplete" if missing else "complete",
             "missing_chunks": missing, "num_processes": num_processes, "processes": processes,
             "timings": {"wall_s_process0": wall, "compile_s": compile_s, "run_s": compute, "peak_rss_mib": peak,
                         "runs_per_s": runs / wall if wall and not missing else None,
                         "control_steps_per_s_compute": steps / compute if compute and not missing else None,
                         **cache}}
    st.write_json(root / st.MANIFEST, final)
    return final


def rerun(root: str | Path, run_id: int):
    """Re-run one run of a store alone: ``(identical, {field: bool}, run)``; a
    :class:`~..store.ComputeVersionError` for a store made by another compute version."""
    store = st.open_store(root, allow_partial=True)
    manifest = store.manifest
    if st.compute_of(manifest) != st.COMPUTE:
        raise st.ComputeVersionError(root, manifest, "its runs are not re-run (rerun them with that version)")
    if not 0 <= run_id < len(manifest["runs"]):
        raise st.StoreError(f"{root}: no run {run_id}: expected an id in 0..{len(manifest['runs']) - 1}")
    run = manifest["runs"][run_id]
    if run.get("algorithm") == "offline-es":
        raise st.StoreError(f"{root}: run {run_id} is an offline baseline; rerun re-runs online runs")
    rows = [i for i, r in enumerate(store.runs) if r["id"] == run_id]
    if not rows:
        raise st.StoreError(f"{root}: run {run_id} is in chunk {run['chunk']}, which is not finished yet")
    spec = spec_from_manifest(manifest)
    config = spec.configs[run["config"]]
    static = run_static([spec.configs[c] for c in manifest["groups"][run["group"]]["configs"]], spec.arena,
                        spec.steps)
    keys, params = run_inputs([config], [run["replicate"]], spec.seed)
    records, _, _ = execute(static, keys, params, spec.schedule())
    same = {k: bool(np.array_equal(records[k][0], store.records[k][rows[0]], equal_nan=True)) for k in records}
    return all(same.values()), same, run


_COMPILE_S_PER_GROUP = 8.0  # the dry run's estimate: seconds to compile a group's programs (no cache)
_LOAD_S_PER_GROUP = 0.5  # ... and to load them when the compile cache keeps them whole (0.25-0.45 s measured)
# one ES training program (brax env) and one evaluation per budget; with 5e5 control steps/s this
# put sweeps/pt_oa_vs_offline.toml at about 1:55, where it took 116 s on 2 cores (issue 13)
_COMPILE_S_PER_BASELINE = 5.0


def _group_programs(spec: SweepSpec, group: dict) -> dict:
    """An online compile group's programs for a chunk on the local devices
    (:func:`~..batch.traced_programs`: traced, or found whole in the compile cache), which the
    sweep then compiles or loads."""
    configs = [spec.configs[c] for c in group["configs"]]
    schedule, sharding = spec.schedule(), run_sharding()
    generations = int(schedule.phase_of.shape[0])
    size = padded_size(group["chunk_size"], sharding.mesh.size, group["chunk_size"])  # as execute pads a chunk
    keys, params = batch_shapes(configs, size, sharding, spec.seed)
    return traced_programs(run_static(configs, spec.arena, spec.steps), keys, params, schedule, sharding,
                           block_length(generations))


def group_bytes(spec: SweepSpec, group: dict) -> tuple[int, int]:
    """``(state, records)`` bytes of one run of a compile group (:func:`~..sizes.run_bytes`), from
    its programs (:func:`_group_programs`); an offline baseline keeps no state and records its
    fitness only."""
    if group["family"] == "offline_es":
        return 0, 4 * spec.generations
    return run_bytes(_group_programs(spec, group)["out_info"], spec.schedule().phase_of.shape[0])


def memory_needed(spec: SweepSpec, manifest: dict) -> tuple[int, dict]:
    """Bytes a sweep needs at its peak, and the sizes per group: a chunk in flight (its runs'
    state twice, as the blocks hand it on, and their records) or, when the finished store is
    read for the report, every run's records, whichever is larger."""
    sizes = {g["id"]: group_bytes(spec, g) for g in manifest["groups"]}
    chunk = max((len(c["runs"]) * (2 * sizes[c["group"]][0] + sizes[c["group"]][1]) for c in manifest["chunks"]),
                default=0)
    everything = sum(sizes[r["group"]][1] for r in manifest["runs"])
    return max(chunk, everything), sizes


def dry_run_report(spec: SweepSpec, chunk_runs: int, devices: int, rate: Throughput | None = None) -> str:
    """What ``iaes sweep`` would do: runs, compile groups, chunks, and an estimate of time and memory,
    at ``rate`` (default: measured on this machine or kept from before, :func:`.estimate.throughput`)."""
    rate = rate or throughput(devices)
    runs, groups, chunks = plan(spec, chunk_runs)
    lines = [f"sweep '{spec.name}' ({spec.source}): arena {spec.arena.name}, task {spec.task}, "
             f"{spec.generations} generations x {spec.steps} control steps, {spec.replicates} replicates, "
             f"seed {spec.seed}, noise {'on' if spec.noise else 'off'}"]
    if len(spec.phases) > 1:
        lines.append("phases: " + "; ".join(
            f"{p.generations} gens {p.task}" + (" " + ", ".join(f"{k}={v}" for k, v in p.changes.items())
                                                if p.changes else "") for p in spec.phases))
    lines.append(f"runs: {len(runs)}")
    for c, config in enumerate(spec.configs):
        entry = spec.entries[spec.config_entry[c]].name
        study = spec.sensitivity.get(entry)
        if study is not None:  # one line per study, not one per sample row
            if spec.points[c]["sample"] == 0:
                caps = ", ".join(f"{k}={v}" for k, v in study.capacities.items())
                lines.append(f"  configs {c}-{c + study.rows - 1}: {entry} ({config.name}) sensitivity sample: "
                             f"{study.method}, {study.samples} base samples of {len(study.factors)} parameters = "
                             f"{study.rows} rows x {spec.replicates} replicates = {study.rows * spec.replicates} runs"
                             + (f" (capacities raised: {caps})" if caps else ""))
                lines += [f"    {f.name}: {f.kind} {f.shown()}" for f in study.factors]
            continue
        point = ", ".join(f"{k}={v}" for k, v in spec.points[c].items()) or "-"
        algo = f"({config.name})"
        lines.append(f"  config {c:3d}: {spec.entries[spec.config_entry[c]].name:16s} {algo:15s} "
                     f"{point:28s} x {spec.replicates} replicates")
    lines.append(f"compile groups: {len(groups)}")
    peak, sizes = memory_needed(spec, {"runs": runs, "groups": groups, "chunks": chunks})
    for g in groups:
        caps = ", ".join(f"{k}={v}" for k, v in g["capacities"].items()) or "no archive"
        n_chunks = sum(1 for c in chunks if c["group"] == g["id"])
        state, records = sizes[g["id"]]
        lines.append(f"  group {g['id']}: {g['family']} ({caps}): {g['runs']} runs in {n_chunks} chunk(s) of "
                     f"{g['chunk_size']} runs; per run {state / 1024:.1f} KiB of state, "
                     f"{records / 1024:.1f} KiB of records")
    online = [r for r in runs if r["family"] != "offline_es"]
    steps = len(online) * spec.generations * spec.steps
    online_groups = [g for g in groups if g["family"] != "offline_es"]
    kept = sum(1 for g in online_groups if _group_programs(spec, g)["stored"] is not None)
    compile_s = _COMPILE_S_PER_GROUP * (len(online_groups) - kept) + _LOAD_S_PER_GROUP * kept
    compiling = (f"~{_COMPILE_S_PER_GROUP:.0f} s compile per group" if not kept else
                 f"~{_LOAD_S_PER_GROUP} s per group kept whole in the compile cache ({kept} of {len(online_groups)})"
                 + (f" and ~{_COMPILE_S_PER_GROUP:.0f} s compile per other group" if kept < len(online_groups) else ""))
    seconds = steps / (rate.steps_per_s_per_device * devices) + compile_s
    have = available_bytes()
    lines.append(f"throughput: {rate.steps_per_s_per_device:.3g} lifelong control steps/s per device, {rate.source}")
    lines.append(f"estimate (rough): {steps:.3g} control steps, about {_clock(seconds)} on {devices} device(s) "
                 f"including {compiling}; peak memory about "
                 f"{(peak + JAX_OVERHEAD) / 2**20:.0f} MiB (a chunk's state twice and its records, or all records "
                 f"when the store is read, plus jax)" + (f" of {have / 2**20:.0f} MiB available" if have else "")
                 + (" - TOO MUCH: the sweep would be refused" if have and peak + JAX_OVERHEAD > have else ""))
    offline = [r for r in runs if r["family"] == "offline_es"]
    if offline:
        train = offline_steps(spec, offline)
        configs = len({r["config"] for r in offline})
        offline_s = train / rate.steps_per_s_per_device + _COMPILE_S_PER_BASELINE * configs
        lines.append(f"  plus offline-es: {len(offline)} runs, {train:.3g} control steps of training (each run "
                     f"its budget x one online run's robot time) and evaluation, on one device (not sharded): "
                     f"about {_clock(offline_s)} including ~{_COMPILE_S_PER_BASELINE:.0f} s compile per budget")
        seconds += offline_s
        lines.append(f"estimate in all: about {_clock(seconds)}")
    return "\n".join(lines + grid_warnings(spec))


def grid_warnings(spec: SweepSpec) -> list[str]:
    """One ``warning: ...`` line per entry and grid key whose values cannot change a record of
    that entry, or only through a rare path, at some of its grid points
    (:func:`~..algos.inert_parameters`; docs/algorithms.md section 3.11)."""
    lines = []
    for e, entry in enumerate(spec.entries):
        configs = [c for c, owner in enumerate(spec.config_entry) if owner == e]
        verdicts = [inert_parameters(spec.configs[c], spec.generations) for c in configs]
        for key, values in spec.grid.items():
            if len(values) < 2 or not all(key in spec.points[c] for c in configs):
                continue
            hits = [verdict[key] for verdict in verdicts if key in verdict]
            if not hits:
                continue
            level = "cannot act" if all(h.level == "inert" for h in hits) else "acts only rarely"
            where = (f"at all {len(configs)} grid points" if len(hits) == len(configs)
                     else f"at {len(hits)} of {len(configs)} grid points")
            lines.append(f"warning: entry '{entry.name}', grid key '{key}': {level} ({where}): {hits[0].reason}")
    return lines


def offline_steps(spec: SweepSpec, runs: list[dict]) -> int:
    """Control steps of training and evaluating offline-es runs: per run, ``iterations x population``
    training episodes of T steps (about ``budget x G x T``, see ``iterations_for``) plus G x T."""
    from ..algos.offline_es import iterations_for

    total = 0
    for run in runs:
        params = spec.configs[run["config"]].params
        episodes = iterations_for(spec.generations, spec.steps, params["population"], params["budget"])
        total += (episodes * params["population"] + spec.generations) * spec.steps
    return total
