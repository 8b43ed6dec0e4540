"""``iaes bench``: throughput of the lifelong workload, and of two reference implementations.

* ``jax``: the code path of the sweeps (``batch.run_static`` / ``run_inputs`` /
  ``execute``): compile, one run, then a timed steady-state run of the same batch.
* ``numpy``: the float64 NumPy reference of the tests, vectorised across runs.
* ``python``: the same reference one run at a time, the way a Webots controller works.
* ``--profile`` (:func:`bench_parts`): the ``jax`` workload again with each part of a generation
  replaced by a trivial stand-in; a part's cost is the whole minus the stubbed.

The reference backends time evaluations only (sensing, network, physics of random
controllers), not the algorithm's per-generation update, so the JAX figure they are
compared with does strictly more work.
"""
from __future__ import annotations

import resource
import time
from contextlib import contextmanager
from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from .errors import UsageError


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _versions() -> dict:
    from .store import versions

    return versions()


def _rates(control_steps: int, seconds: float, substeps: int, period: float) -> dict:
    return {"control_steps_per_s": control_steps / seconds,
            "substeps_per_s": control_steps * substeps / seconds,
            "robot_s_per_wall_s": control_steps * period / seconds}


def bench_jax(arena: str, task: str, algo: str, runs: int, generations: int, steps: int, noise: bool,
              overrides: dict | None = None, progress: bool = False) -> dict:
    """The lifelong workload on every local device: compile, then a timed steady-state run
    (``progress``: a display of both runs on stderr)."""
    import jax

    from .algos import configure
    from .arena.spec import load_arena
    from .batch import execute, run_inputs, run_static
    from .devices import run_sharding
    from .progress import Progress
    from .schedule import constant_schedule

    spec = load_arena(arena)
    config = configure(algo, overrides or {})
    static = run_static([config], spec, steps)
    schedule = constant_schedule(spec, task, generations, noise)
    keys, params = run_inputs([config] * runs, list(range(runs)), 0)
    sharding = run_sharding()
    with Progress(2 * runs * generations, f"bench {config.name}: first run, then steady run",
                  enabled=progress) as bar:
        start = time.perf_counter()
        first = execute(static, keys, params, schedule, sharding, on_block=bar.on_block(runs))[2]  # timings only
        first_s = time.perf_counter() - start
        cpu = time.process_time()
        _, _, steady = execute(static, keys, params, schedule, sharding, on_block=bar.on_block(runs))
        cpu_s = time.process_time() - cpu
    control_steps = runs * generations * steps
    return {
        "backend": "jax", "workload": _workload(arena, task, config, runs, generations, steps, spec, noise),
        "devices": sharding.mesh.size, "device_kind": jax.devices()[0].device_kind,
        **_rates(control_steps, steady["run_s"], spec.substeps, spec.control_period),
        "compile_s": first["compile_s"], "first_call_s": first_s, "steady_s": steady["run_s"],
        # CPU seconds of this process during the steady run, and the cores they kept busy on average:
        # XLA runs independent kernels of one device's program on several threads, so one device
        # may use more than one core
        "steady_cpu_s": cpu_s, "cores_busy": cpu_s / steady["run_s"],
        "peak_rss_mib": _peak_rss_mib(), "versions": _versions(),
    }


def _workload(arena, task, config, runs, generations, steps, spec, noise) -> dict:
    return {"arena": arena, "task": task, "algorithm": config.name, "runs": runs, "generations": generations,
            "T": steps, "substeps": spec.substeps, "capacities": dict(config.capacities),
            "hof_size": config.params.get("hof_size"), "noise": noise}


def bench_reference(arena: str, task: str, runs: int, steps: int, noise: bool, one_at_a_time: bool) -> dict:
    """Evaluations of random controllers with the NumPy reference: all runs as one array, or one by one."""
    from .arena import reference as ref
    from .arena.spec import load_arena
    from .tasks import get_task

    spec = load_arena(arena)
    the_task = get_task(task)
    arena_ref = ref.ReferenceArena(spec, light_on=the_task.light_on, noise=noise)
    rng = np.random.default_rng(0)
    w, h = spec.size
    r = spec.robot_radius
    poses = np.stack([rng.uniform(r, w - r, runs), rng.uniform(r, h - r, runs), rng.uniform(-np.pi, np.pi, runs)], 1)
    clear = np.ones(runs, bool)
    for poly in arena_ref.box_polygons:
        clear &= ref.polygon_signed_distance(poses[:, :2], poly)[0] > r
    poses[~clear, :2] = [r + 0.01, r + 0.01]  # a corner is always free in the shipped arenas
    genomes = rng.uniform(-1, 1, (runs, 42))
    z = rng.standard_normal((runs, steps, len(spec.ir_sensors) + 1))
    start = time.perf_counter()
    if one_at_a_time:
        for i in range(runs):
            ref.rollout(arena_ref, poses[i:i + 1], genomes[i:i + 1], z[i:i + 1], the_task.light_weight)
    else:
        ref.rollout(arena_ref, poses, genomes, z, the_task.light_weight)
    seconds = time.perf_counter() - start
    return {
        "backend": "python" if one_at_a_time else "numpy",
        "workload": {"arena": arena, "task": task, "runs": runs, "T": steps, "substeps": spec.substeps,
                     "noise": noise, "what": "evaluations of random controllers (no algorithm update)"},
        "devices": 1, **_rates(runs * steps, seconds, spec.substeps, spec.control_period),
        "steady_s": seconds, "peak_rss_mib": _peak_rss_mib(), "versions": _versions(),
    }


PARTS = ("IR rays", "light sensor", "network", "physics: 9 of 10 sub-steps", "sensor noise draws",
         "algorithm (ask / tell)")


@contextmanager
def _stubbed(part: str | None):
    """While tracing, replace one part of a generation by a trivial stand-in of the same shapes:
    IR rays by the table's last distance, the irradiance by a constant, the network by
    ``(genome[:2] + inputs[:2]) / 2``, the physics by one sub-step instead of ``substeps``, the noise
    draws by zeros, the family's ask / tell by returning a fixed genome and the state unchanged."""
    import jax.numpy as jnp

    from . import lifelong, rollout
    from .algos.common import Decision
    from .arena import sensors
    from .arena.kinematics import drive_travel

    saved = []

    def patch(owner, name, value):
        if isinstance(owner, dict):
            saved.append((owner, name, owner[name]))
            owner[name] = value
        else:
            saved.append((owner, name, getattr(owner, name)))
            setattr(owner, name, value)

    if part == "IR rays":
        patch(sensors, "ir_distances", lambda pose, params, static, obstacles=None, trig=None:
              jnp.full((static.n_ir,), static.ir_table[0][-1], jnp.float32) + 0.0 * pose[0])
    elif part == "light sensor":
        patch(sensors, "irradiance", lambda pose, params, static, trig=None: 0.1 + 0.0 * pose[0])
    elif part == "network":
        patch(rollout, "act", lambda genome, inputs, net: 0.5 * (genome[:net.n_out] + inputs[:net.n_out]))
    elif part == "physics: 9 of 10 sub-steps":
        patch(rollout, "drive_travel", lambda pose, command, arena, static:
              drive_travel(pose, command, arena, replace(static, substeps=1)))
    elif part == "sensor noise draws":
        patch(rollout, "noise_draws", lambda key, steps, static, max_recovery=0:
              jnp.zeros((max_recovery + steps, static.n_inputs), jnp.float32))
    elif part == "algorithm (ask / tell)":
        def stub(family):
            def ask(state, epitope, keys, params, static):
                return state, None, jnp.full((static.genome_size,), 0.5, jnp.float32) * epitope[0]

            def tell(state, choice, fitness, keys, params, static):
                zero, false = jnp.int32(0), jnp.bool_(False)
                return state, Decision(false, zero, zero, zero, fitness, fitness, false, false, false, false,
                                       false, false)
            return SimpleNamespace(**{k: getattr(family, k) for k in ("init", "champion")}, ask=ask, tell=tell)
        for name in list(lifelong.FAMILIES):
            patch(lifelong.FAMILIES, name, stub(lifelong.FAMILIES[name]))
    elif part is not None:
        raise ValueError(f"unknown part {part!r}: expected one of {', '.join(PARTS)}")
    try:
        yield
    finally:
        for owner, name, value in reversed(saved):
            if isinstance(owner, dict):
                owner[name] = value
            else:
                setattr(owner, name, value)


def bench_parts(arena: str, task: str, algo: str, runs: int, generations: int, steps: int, noise: bool,
                overrides: dict | None = None, repeats: int = 3) -> list[dict]:
    """Where the time of the lifelong workload goes, honestly: the whole program, and the whole
    program with one part replaced by a trivial stand-in (:func:`_stubbed`), each compiled once and
    then timed ``repeats`` times, interleaved, on every local device; a part's time is the
    median of the whole minus the median with it stubbed, in wall seconds and in this process's CPU
    seconds (``part_cpu_s``; steadier on a shared machine). The parts need not add up to the whole:
    XLA fuses across them, and a stand-in also changes what the robot does (no contacts without
    rays that see the boxes, say). One dict per part, the whole first."""
    import jax

    from . import batch
    from .cache import patched_code
    from .algos import configure
    from .arena.spec import load_arena
    from .devices import run_sharding
    from .schedule import constant_schedule

    spec = load_arena(arena)
    config = configure(algo, overrides or {})
    static = batch.run_static([config], spec, steps)
    schedule = constant_schedule(spec, task, generations, noise)
    keys, params = batch.run_inputs([config] * runs, list(range(runs)), 0)
    sharding = run_sharding()
    names = (None,) + PARTS
    programs, compile_s = {}, {}
    for name in names:
        saved = dict(batch._PROGRAMS)
        batch._PROGRAMS.clear()
        jax.clear_caches()  # else jit would reuse the trace of another variant (same function, same shapes)
        with _stubbed(name), patched_code():
            compile_s[name] = batch.execute(static, keys, params, schedule, sharding)[2]["compile_s"]
        programs[name] = dict(batch._PROGRAMS)
        batch._PROGRAMS.clear()
        batch._PROGRAMS.update(saved)
    times = {name: [] for name in names}
    cpu = {name: [] for name in names}  # this process's CPU seconds: less sensitive to a shared machine
    saved = dict(batch._PROGRAMS)
    try:
        for _ in range(repeats):
            for name in names:
                batch._PROGRAMS.clear()
                batch._PROGRAMS.update(programs[name])
                start = time.process_time()
                times[name].append(batch.execute(static, keys, params, schedule, sharding)[2]["run_s"])
                cpu[name].append(time.process_time() - start)
    finally:
        batch._PROGRAMS.clear()
        batch._PROGRAMS.update(saved)
        jax.clear_caches()  # no stubbed trace outlives the profile
    whole, whole_cpu = float(np.median(times[None])), float(np.median(cpu[None]))
    control_steps = runs * generations * steps
    common = {"backend": "jax", "runs": runs, "generations": generations, "T": steps, "devices": sharding.mesh.size,
              "device_kind": jax.devices()[0].device_kind, "repeats": repeats}
    out = [{**common, "part": "whole generation (sense, network, physics, fitness, algorithm)",
            "median_s": whole, "cpu_median_s": whole_cpu, "control_steps_per_s": control_steps / whole,
            "compile_s": compile_s[None], "peak_rss_mib": _peak_rss_mib()}]
    for name in PARTS:
        stubbed, stubbed_cpu = float(np.median(times[name])), float(np.median(cpu[name]))
        out.append({**common, "part": name, "stubbed_median_s": stubbed, "part_s": whole - stubbed,
                    "share_of_whole": (whole - stubbed) / whole,
                    "ns_per_run_step": (whole - stubbed) / control_steps * 1e9,
                    "part_cpu_s": whole_cpu - stubbed_cpu,
                    "cpu_share_of_whole": (whole_cpu - stubbed_cpu) / whole_cpu,
                    "note": "whole minus stubbed; the parts need not add up"})
    return out


def rollout_throughput(arena: str = "webots_epuck", task: str = "pt-oa", controllers: int = 1000, steps: int = 20,
                       repeats: int = 5, seed: int = 0, noise: bool = True, speed_source: str = "wheels") -> dict:
    """``iaes rollout``: one vmapped rollout of ``controllers`` random controllers from random free
    poses, sharded over the local devices; compile time, then the best and median of ``repeats``
    timed runs, with control steps per second, peak memory and the fitness seen (a JSON-ready dict)."""
    for name, value in (("controllers", controllers), ("steps", steps), ("repeats", repeats)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise UsageError(f"--{name}: expected an integer >= 1, got {value}")
    import jax

    from .algos.common import random_genome
    from .arena.model import arena_params, arena_static
    from .arena.placement import random_free_pose
    from .arena.spec import load_arena
    from .controller import NetSpec
    from .devices import pad_runs, padded_size, run_sharding, shard_runs
    from .rollout import rollout_batch
    from .tasks import get_task

    spec, the_task = load_arena(arena), get_task(task)
    static, params = arena_static(spec), the_task.arena(arena_params(spec, noise=noise))
    n_dev, net = jax.device_count(), NetSpec()
    keys = jax.random.split(jax.random.key(seed), controllers)
    k_pose, k_genome, k_noise = (jax.vmap(lambda k, i=i: jax.random.fold_in(k, i))(keys) for i in range(3))
    poses = jax.vmap(lambda k: random_free_pose(k, params, static))(k_pose)
    genomes = jax.vmap(lambda k: random_genome(k, net.genome_size))(k_genome)
    (poses, genomes, k_noise), count = pad_runs((poses, genomes, k_noise), padded_size(controllers, n_dev))
    poses, genomes, k_noise = shard_runs((poses, genomes, k_noise), run_sharding())
    task_params = the_task.params(speed_source)

    def once():
        out = rollout_batch(poses, genomes, k_noise, params, task_params, static, net, steps)
        return jax.tree.map(lambda x: x[:count], jax.block_until_ready(out))

    start = time.perf_counter()
    result = once()
    compile_s = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        once()
        times.append(time.perf_counter() - start)
    best, total = min(times), controllers * steps
    fitness = np.asarray(result.fitness)
    return {
        "arena": spec.name, "task": the_task.name, "controllers": controllers, "steps": steps,
        "substeps": static.substeps, "noise": noise, "speed_source": speed_source, "devices": n_dev,
        "backend": jax.default_backend(), "compile_s": round(compile_s, 3), "best_s": round(best, 5),
        "median_s": round(float(np.median(times)), 5), "control_steps_per_s": round(total / best),
        "substeps_per_s": round(total * static.substeps / best),
        "robot_s_per_wall_s": round(total * static.control_period / best),
        "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
        "fitness_mean": round(float(fitness.mean()), 4), "fitness_max": round(float(fitness.max()), 4),
        "contacts_mean": round(float(np.asarray(result.contacts).mean()), 2),
    }
