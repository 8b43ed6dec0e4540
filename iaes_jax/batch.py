"""Many lifelong runs at once: configurations x replicates, vmapped, jitted, sharded.

Runs are grouped by compile group (algorithm family + static config); each group
is one jitted, vmapped program whose run axis is sharded over the local devices.
The host calls it once per block of generations (:func:`block_length`), the runs'
carry (pose and algorithm state) staying on the devices, so a display can follow
a long batch; the records are the bits of one scan over all generations, and each
run's final carry comes back too (:func:`flat_state`).
Replicate i of every configuration uses the run key ``fold_in(root_key, i)``
(common random numbers: same start pose, same first genome), so results depend
only on (seed, replicate, configuration), never on batching or devices.

    >>> import iaes_jax
    >>> res = iaes_jax.run(iaes_jax.configure("iaes-hof", {"epsilon": 0.45}),
    ...                    arena="webots_epuck", task="pt-oa", generations=600, replicates=10)
    >>> res.records["fitness"].shape   # (runs, generations)
    >>> res.final_state(0)["regions.genome"].shape   # (max_regions, hof_capacity, genome size)
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import partial, wraps

import jax
import jax.numpy as jnp
import numpy as np

from .algos import FAMILIES, AlgoConfig, ConfigError, configure
from .arena.model import arena_static
from .arena.spec import ArenaSpec, load_arena
from .controller import NetSpec
from .devices import pad_runs, padded_size, run_sharding, shard_runs
from .limits import run_integer_problems
from .sizes import check_fits, run_bytes
from .lifelong import RunStatic, lifelong_generations, lifelong_init, run_params
from .progress import Progress
from .rollout import EvalStatic
from .schedule import Schedule, constant_schedule
from .tasks import DEFAULT_SPEED_SOURCE, SPEED_SOURCES


@dataclass
class Results:
    """Records and final states of a batch of runs, as numpy arrays with a leading run axis."""

    runs: list[dict]  # one entry per run: algorithm, family, config, replicate, parameters
    records: dict[str, np.ndarray]  # field -> [runs, generations, ...]
    timings: dict = field(default_factory=dict)
    # one entry per configuration: its runs' states after the last generation, as
    # :func:`flat_state` arrays with a leading replicate axis ('pose' [R, 3], 'regions.genome' [R, K, H, P], ...)
    final_states: list[dict[str, np.ndarray]] = field(default_factory=list)

    def select(self, **where) -> np.ndarray:
        """Indices of the runs whose entries match ``where`` (e.g. ``algorithm="iaes"``)."""
        return np.array([i for i, run in enumerate(self.runs)
                         if all(run.get(k, run["params"].get(k)) == v for k, v in where.items())], int)

    def final_state(self, i: int) -> dict[str, np.ndarray]:
        """Run ``i``'s state after its last generation: ``{'pose': [3], <State field>: array}``, the
        fields of its family's State (iAES: ``'regions.paratope'`` [K, E], ``'regions.genome'``
        [K, H, P], ...; (1+1): ``'champion'`` [P], ``'champion_fitness'`` [], ...)."""
        if not 0 <= i < len(self.runs):
            raise IndexError(f"final_state: no run {i}: expected an index in 0..{len(self.runs) - 1}")
        run = self.runs[i]
        row = sum(1 for r in self.runs[:i] if r["config"] == run["config"])
        return {k: v[row] for k, v in self.final_states[run["config"]].items()}


def _init_group(run_keys, algo_params, schedule: Schedule, static: RunStatic):
    return jax.vmap(partial(lifelong_init, schedule=schedule, static=static))(run_keys, algo_params)


def _block_group(carry, run_keys, algo_params, schedule: Schedule, first, static: RunStatic, length: int):
    def one(carry, run_key, params):
        return lifelong_generations(carry, run_key, params, schedule, static, first, length)
    return jax.vmap(one)(carry, run_keys, algo_params)


def _renamed(fun, name: str):
    """``fun`` under another ``__name__`` (its signature kept): jax names a jitted program's
    module after it, and that name is part of the key of jax's own cache."""
    @wraps(fun)
    def renamed(*args, **kwargs):
        return fun(*args, **kwargs)
    renamed.__name__ = renamed.__qualname__ = name
    return renamed


_jit_block = partial(jax.jit, static_argnames=("static", "length"), donate_argnums=(0,))
_BLOCK_PROGRAMS = {False: _jit_block(_block_group), True: _jit_block(_renamed(_block_group, "_block_group_patched"))}


def _group_programs(sharding, patched: bool) -> tuple:
    """The jitted ``(init, block)`` of a compile group. The init's every output leaf is split over
    the run axis like the inputs: left to itself XLA replicates the leaves that do not depend on
    the inputs (the empty archive), which then had to be copied to the run sharding, the whole
    state twice over. The block donates its carry. ``patched`` (code traced under
    :func:`~.cache.patched_code`): programs named ``_init_group_patched`` and
    ``_block_group_patched``, so that jax's cache keeps them apart from the package's own: a
    profile's stubs, and its unstubbed variant, are compiled once per machine, and never served
    to a group that is to be kept whole (an executable that jax loaded serialises without its
    kernels)."""
    init = _renamed(_init_group, "_init_group_patched") if patched else _init_group
    return jax.jit(init, static_argnames=("static",), out_shardings=sharding), _BLOCK_PROGRAMS[patched]


BLOCK_GENERATIONS = 50  # target generations per block of :func:`execute` (see :func:`block_length`)


def block_length(generations: int, target: int | None = None) -> int:
    """Generations per block for a run of ``generations``: about ``target`` (default
    :data:`BLOCK_GENERATIONS`), evened out over the ``ceil(G / target)`` blocks so that the last
    block runs fewer than that many generations past G (they leave the runs unchanged).

    Why about 50: with a chunk of 2048 runs on a 2-core CPU a block takes a few seconds, and a
    600-generation run is 12 blocks, so the display moves often while the per-block cost (one
    dispatch and one copy of the block's records to the host) stays far below a block's compute."""
    target = max(1, int(target or BLOCK_GENERATIONS))
    blocks = -(-generations // target)
    return -(-generations // blocks)


def flat_state(carry) -> dict:
    """A run's carry ``(pose, family State)`` as a flat dict: ``'pose'`` and one entry per State
    field, nested NamedTuples joined with dots (iAES: ``'regions.paratope'``, ...; (1+1):
    ``'champion'``, ...). Leaves keep any leading (run) axis."""
    pose, state = carry
    out = {"pose": pose}

    def walk(prefix: str, node) -> None:
        for name, value in zip(node._fields, node):
            if hasattr(value, "_fields"):
                walk(f"{prefix}{name}.", value)
            else:
                out[prefix + name] = value

    walk("", state)
    return out


_PROGRAMS: dict = {}  # by what fixes them: a group's traced programs, then the same compiled


def batch_shapes(configs: list[AlgoConfig], count: int, sharding, seed: int = 0):
    """The keys and parameters of ``count`` runs of the compile group of ``configs``, as
    ``jax.ShapeDtypeStruct`` s on ``sharding`` (leading axis ``count``; what :func:`run_inputs`
    gives, padded and sharded, without building it): enough to trace the group's programs."""
    keys, params = run_inputs(configs[:1], [0], seed)
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct((count,) + x.shape[1:], x.dtype, sharding=sharding),
                        (keys, params))


def _keepable(static: RunStatic) -> bool:
    """Whether a group's programs may be kept whole in the cache: its family is one of ours (a
    plugin's code is not part of :func:`~.cache.program_key`), this is a single-process run (a
    program of several processes spans devices that this one cannot load it on) and this jax can
    (:func:`~.cache.can_keep`)."""
    from .cache import can_keep

    ours = getattr(FAMILIES.get(static.family), "__name__", "").startswith(__name__.split(".")[0] + ".")
    return ours and jax.process_count() == 1 and can_keep()


def traced_programs(static: RunStatic, keys, algo_params, schedule: Schedule, sharding, length: int) -> dict:
    """A compile group's two programs (its init and its block of ``length`` generations) for a
    batch like ``keys`` ``[N]`` and ``algo_params`` (leaves ``[N, ...]``; arrays or
    :func:`batch_shapes`, N padded, on ``sharding``), once per static config, N, sharding, block
    length and schedule shapes in a process: ``{"traced": (init, block) or None, "stored": entry or
    None, "out_info": (carry, records), "key": ..., "trace_s": s, "compiled": None}``.

    When the cache keeps the group whole (:func:`~.cache.stored_programs`), nothing is traced:
    ``"stored"`` is the entry, which :func:`execute` loads. Else ``"traced"`` holds jax ``Traced``
    stages, which :func:`execute` lowers, compiles (``"compiled"``) and keeps. ``"out_info"``, the
    shapes of the block's carry and records, gives the sizes of the memory check
    (:func:`~.sizes.run_bytes`)."""
    from .cache import program_key, stored_programs

    signature = (static, keys.shape[0], sharding, length, jax.tree.map(lambda x: (x.shape, x.dtype), schedule))
    programs = _PROGRAMS.get(signature)
    if programs is None:
        start = time.perf_counter()
        key = stored = None
        if _keepable(static):
            inputs = jax.tree.map(lambda x: (x.shape, str(x.dtype)), (keys, algo_params, schedule))
            key = program_key("group", static, inputs, jax.tree.structure((keys, algo_params, schedule)), sharding,
                              [d.id for d in sharding.mesh.devices.flat], length)
            stored = stored_programs(key)
        shapes = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=x.sharding),
                              (keys, algo_params))  # not the arrays: the entry outlives this batch
        trace = partial(_trace_group, static, *shapes, schedule, sharding, length)
        traced, out_info = (None, stored["out_info"]) if stored is not None else trace()
        programs = _PROGRAMS[signature] = {"traced": traced, "stored": stored, "out_info": out_info, "key": key,
                                           "trace": trace, "trace_s": time.perf_counter() - start,
                                           "compiled": None}
    return programs


def _trace_group(static: RunStatic, keys, algo_params, schedule: Schedule, sharding, length: int):
    """``((init, block) traced, the block's out_info)`` of :func:`traced_programs`."""
    from .cache import code_patched

    init_program, block_program = _group_programs(sharding, code_patched())
    init = init_program.trace(keys, algo_params, schedule, static)
    carry = jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding), init.out_info)
    block = block_program.trace(carry, keys, algo_params, schedule, jnp.int32(0), static, length)
    return (init, block), block.out_info


def _compiled(programs: dict, sharding) -> tuple:
    """A group's compiled ``(init, block)``: loaded from the cache's entry, else compiled from the
    traces (tracing them first if a stored entry could not be loaded) and kept in the cache."""
    from .cache import compile_counts, compiling_to_keep, load_programs, save_programs
    from .sizes import return_freed_memory

    if programs["stored"] is not None:
        loaded = load_programs(programs["stored"], sharding.mesh.devices.flat)
        programs["stored"] = None  # loaded once, or not loadable
        if loaded is not None:
            return loaded
        programs["traced"] = programs["trace"]()[0]
    hits = compile_counts()["hits"]
    with compiling_to_keep(programs["key"]):
        compiled = tuple(p.lower().compile() for p in programs["traced"])
    if programs["key"] is not None and compile_counts()["hits"] == hits:  # compiled here, not loaded by jax
        save_programs(programs["key"], compiled, programs["out_info"])
    return_freed_memory()  # the compiler's working memory, before the runs' state is allocated
    return compiled


def compile_groups(configs: list[AlgoConfig]) -> list[list[int]]:
    """Indices of ``configs`` grouped by what fixes the compiled program (family, capacities)."""
    groups: dict = {}
    for c, config in enumerate(configs):
        groups.setdefault((config.family, config.capacities), []).append(c)
    return list(groups.values())


def run_static(configs: list[AlgoConfig], spec: ArenaSpec, steps: int) -> RunStatic:
    """The static config of a compile group (configs sharing family and capacities)."""
    net = NetSpec(n_in=len(spec.ir_sensors) + 1)
    first = configs[0]
    algo_static = first.module.make_static([c.params for c in configs], dict(first.capacities),
                                           net.genome_size, net.n_in, steps)
    max_recovery = max(c.params["recovery_steps"] for c in configs)
    return RunStatic(first.family, algo_static, EvalStatic(arena_static(spec), net, steps, max_recovery))


def run_inputs(configs: list[AlgoConfig], replicates: list[int], seed: int):
    """Keys ``[N]`` (``fold_in(key(seed), replicate)``) and stacked parameters (a
    :class:`~.lifelong.RunParams`, leaves ``[N, ...]``) of N runs.

    The parameters are built on the host: each distinct configuration's
    :func:`~.lifelong.run_params` once, its leaves as numpy, gathered into ``[N, ...]`` numpy
    arrays and sent to the device once per leaf (the same bits as stacking N device pytrees,
    without N x leaves small transfers)."""
    distinct: dict = {}
    rows = np.array([distinct.setdefault(config, len(distinct)) for config in configs], np.int64)
    per_config = [jax.tree.map(np.asarray, run_params(config)) for config in distinct]
    algo_params = jax.tree.map(lambda *xs: jnp.asarray(np.stack(xs)[rows]), *per_config)
    root = jax.random.key(seed)
    keys = jax.vmap(lambda r: jax.random.fold_in(root, r))(jnp.asarray(np.asarray(replicates, np.uint32)))
    return keys, algo_params


def _to_host(flat: dict, count: int) -> dict[str, np.ndarray]:
    """The first ``count`` runs of every leaf of ``flat`` as numpy, in its order; the largest
    leaves are copied first and each device array is let go once copied, so the state is not
    held twice over (on the device and on the host) at once."""
    order, host = list(flat), {}
    for name in sorted(order, key=lambda k: -flat[k].nbytes):
        host[name] = np.asarray(flat.pop(name))[:count]
    return {name: host[name] for name in order}


def execute(static: RunStatic, keys, algo_params, schedule: Schedule, sharding=None, pad_to: int | None = None,
            on_block=None, block: int | None = None):
    """Run one batch of N runs on the local devices: ``(records, final, timings)``, with
    ``records {field: numpy [N, G, ...]}`` and ``final``, each run's state after its last
    generation as :func:`flat_state` numpy arrays with a leading run axis (``'pose'`` [N, 3], ...).

    The run axis is padded (to ``pad_to`` runs if given, so equal-sized chunks share one
    compile; see :func:`~.devices.padded_size`) and sharded; padding is dropped. The G
    generations run in blocks of ``block`` generations (default :func:`block_length`): one compiled
    program (per static config, padded size, sharding and block length) is called once per
    block with the first generation as an argument, the runs' carry staying on the devices;
    the records are the same bits as those of one scan over all G. ``on_block(g)`` is called
    with ``g = 0`` once the program is compiled and then with the generations done after each
    block (``G`` last)."""
    sharding = sharding or run_sharding()
    count = keys.shape[0]
    generations = int(schedule.phase_of.shape[0])
    length = block or block_length(generations)
    target = padded_size(count, sharding.mesh.size, pad_to or 0)
    (keys, algo_params), _ = pad_runs((keys, algo_params), target)
    keys, algo_params = shard_runs((keys, algo_params), sharding)
    start = time.perf_counter()
    programs = traced_programs(static, keys, algo_params, schedule, sharding, length)
    compile_s = 0.0
    if programs["compiled"] is None:  # one compile per group, chunk size and block length, however many chunks
        compile_s = programs["trace_s"]  # traced (or looked up) now or for the memory check
        programs["compiled"] = _compiled(programs, sharding)
    init, block_program = programs["compiled"]
    compile_s += time.perf_counter() - start
    if on_block is not None:
        on_block(0)
    start = time.perf_counter()
    carry = init(keys, algo_params, schedule)  # on the run sharding, as the block program expects
    records: dict[str, np.ndarray] = {}

    def collect(first: int, block_records) -> None:
        done = min(first + length, generations)
        for name, value in block_records._asdict().items():
            value = np.asarray(value)
            if name not in records:
                records[name] = np.empty((count, generations) + value.shape[2:], value.dtype)
            records[name][:, first:done] = value[:count, :done - first]
        if on_block is not None:
            on_block(done)

    pending = None
    for first in range(0, generations, length):  # dispatch block b + 1 before copying block b's records
        carry, block_records = block_program(carry, keys, algo_params, schedule, jnp.int32(first))
        if pending is not None:
            collect(*pending)
        pending = first, block_records
    collect(*pending)
    flat = flat_state(carry)
    del carry  # the device state now lives in ``flat`` only, which _to_host empties
    final = _to_host(flat, count)
    run_s = time.perf_counter() - start
    blocks = -(-generations // length)
    return records, final, {"compile_s": compile_s, "run_s": run_s, "padded_runs": target, "blocks": blocks,
                            "block_generations": length}


def run(configs: AlgoConfig | list[AlgoConfig], arena: str | ArenaSpec = "webots_epuck", task: str = "pt-oa",
        generations: int = 600, replicates: int = 10, seed: int = 0, steps: int = 20, noise: bool = True,
        devices: int | None = None, schedule: Schedule | None = None,
        speed_source: str = DEFAULT_SPEED_SOURCE, progress=False) -> Results:
    """Run every configuration ``replicates`` times for ``generations`` generations of ``steps``
    control steps on ``arena`` with ``task`` (or a lifelong ``schedule``, which then sets the
    generations); runs are ordered configuration-major. ``speed_source`` says what the
    speeds in the fitness term fO measure (``wheels``, ``body`` or ``commanded``; see
    :mod:`iaes_jax.tasks`).

    ``progress``: ``False`` (quiet), ``True`` (a display on stderr, see :mod:`~.progress`), or a
    callable, called with the run-generations done (runs x generations, up to ``runs * G``)
    after each block of generations."""
    configs = [configs] if isinstance(configs, AlgoConfig) else list(configs)
    if not configs:
        raise ConfigError("run: expected at least one algorithm configuration")
    for config in configs:
        if config.family not in FAMILIES:
            raise ConfigError(f"run: '{config.name}' is an offline baseline, not an online algorithm: "
                              "use `iaes baseline` or name it in a sweep file")
    given = {"generations": generations, "replicates": replicates, "seed": seed, "steps": steps}
    for key, expected in run_integer_problems(**given):
        raise ConfigError(f"run: '{key}': expected {expected}, got {given[key]!r}")
    if speed_source not in SPEED_SOURCES:
        raise ConfigError(f"run: 'speed_source': expected one of {', '.join(SPEED_SOURCES)}, got {speed_source!r}")
    spec = arena if isinstance(arena, ArenaSpec) else load_arena(arena)
    schedule = schedule if schedule is not None else constant_schedule(spec, task, generations, noise, speed_source)
    generations = int(schedule.phase_of.shape[0])
    runs = [{"algorithm": config.name, "family": config.family, "config": c, "replicate": r,
             "params": config.params} for c, config in enumerate(configs) for r in range(replicates)]
    sharding = run_sharding(devices)
    all_records = group_state = 0
    for members in compile_groups(configs):  # every run's records are kept; one group's state at a time
        group = [configs[c] for c in members]
        count = len(group) * replicates
        keys, algo_params = batch_shapes(group, padded_size(count, sharding.mesh.size), sharding, seed)
        programs = traced_programs(run_static(group, spec, steps), keys, algo_params, schedule, sharding,
                                   block_length(generations))  # execute compiles these same traces
        state, records = run_bytes(programs["out_info"], generations)
        all_records += records * count
        group_state = max(group_state, 2 * state * count)
    check_fits(all_records + group_state, f"run: {len(runs)} runs x {generations} generations",
               "use fewer replicates or generations")
    parts, finals, timings = {}, {}, {"compile_s": 0.0, "run_s": 0.0}
    bar = Progress(len(runs) * generations, f"{len(runs)} runs x {generations} gens", enabled=progress is True,
                   on_update=progress if callable(progress) else None)
    with bar:
        for members in compile_groups(configs):
            group = [configs[c] for c in members]
            static = run_static(group, spec, steps)
            keys, algo_params = run_inputs([c for c in group for _ in range(replicates)],
                                           list(range(replicates)) * len(group), seed)
            records, final, t = execute(static, keys, algo_params, schedule, sharding,
                                        on_block=bar.on_block(len(keys)))
            timings["compile_s"] += t["compile_s"]
            timings["run_s"] += t["run_s"]
            for i, c in enumerate(members):
                rows = slice(i * replicates, (i + 1) * replicates)
                parts[c] = {k: v[rows] for k, v in records.items()}
                finals[c] = {k: v[rows] for k, v in final.items()}
    merged = {k: np.concatenate([parts[c][k] for c in range(len(configs))]) for k in parts[0]}
    timings.update(runs=len(runs), devices=sharding.mesh.size,
                   control_steps_per_s=len(runs) * generations * steps / max(timings["run_s"], 1e-9))
    return Results(runs, merged, timings, [finals[c] for c in range(len(configs))])


__all__ = ["Results", "configure", "execute", "run"]
