"""Many lifelong runs at once: configurations x replicates, vmapped, jitted, sharded.

Runs are grouped by compile group (algorithm family + static config); each group
is one jitted, vmapped program whose run axis is sharded over the local devices.
Replicate i of every configuration uses the run key ``fold_in(root_key, i)``
(common random numbers: same start pose, same first genome), so results depend
only on (seed, replicate, configuration), never on batching or devices.

    >>> import iaes_jax
    >>> res = iaes_jax.run(iaes_jax.configure("iaes-hof", {"epsilon": 0.45}),
    ...                    arena="webots_epuck", task="pt-oa", generations=600, replicates=10)
    >>> res.records["fitness"].shape   # (runs, generations)
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .algos import AlgoConfig, ConfigError, configure
from .arena.model import arena_params, arena_static
from .arena.spec import ArenaSpec, load_arena
from .controller import NetSpec
from .devices import pad_runs, run_sharding, shard_runs
from .lifelong import RunStatic, lifelong_run
from .tasks import get_task


@dataclass
class Results:
    """Records of a batch of runs, as numpy arrays with a leading run axis."""

    runs: list[dict]  # one entry per run: algorithm, replicate, parameters
    records: dict[str, np.ndarray]  # field -> [runs, generations, ...]
    final_states: list | None = None  # per compile group, the final (pose, state) as numpy pytrees
    timings: dict = field(default_factory=dict)

    def select(self, **where) -> np.ndarray:
        """Indices of the runs whose entries match ``where`` (e.g. ``algorithm="iaes"``)."""
        return np.array([i for i, run in enumerate(self.runs)
                         if all(run.get(k, run["params"].get(k)) == v for k, v in where.items())], int)


@partial(jax.jit, static_argnames=("static", "generations", "keep_state"))
def _run_group(run_keys, algo_params, arena, task, static: RunStatic, generations: int, keep_state: bool):
    one = partial(lifelong_run, arena=arena, task=task, static=static, generations=generations)
    final, records = jax.vmap(one)(run_keys, algo_params)
    return (final, records) if keep_state else (None, records)


def run_static(config: AlgoConfig, configs: list[AlgoConfig], spec: ArenaSpec, steps: int) -> RunStatic:
    """The static config of a compile group (configs sharing family and capacities)."""
    net = NetSpec(n_in=len(spec.ir_sensors) + 1)
    module = config.module
    algo_static = module.make_static([c.params for c in configs], dict(config.capacities), net.genome_size,
                                     net.n_in, steps)
    max_recovery = max(c.params["recovery_steps"] for c in configs)
    return RunStatic(config.family, algo_static, arena_static(spec), net, steps, max_recovery)


def run(configs: AlgoConfig | list[AlgoConfig], arena: str | ArenaSpec = "webots_epuck", task: str = "pt-oa",
        generations: int = 600, replicates: int = 10, seed: int = 0, steps: int = 20, noise: bool = True,
        devices: int | None = None, keep_state: bool = False) -> Results:
    """Run every configuration ``replicates`` times for ``generations`` generations of ``steps``
    control steps on ``arena`` with ``task``; runs are ordered configuration-major."""
    configs = [configs] if isinstance(configs, AlgoConfig) else list(configs)
    if not configs:
        raise ConfigError("run: expected at least one algorithm configuration")
    for name, value, lo in (("generations", generations, 1), ("replicates", replicates, 1), ("steps", steps, 1)):
        if not isinstance(value, int) or value < lo:
            raise ConfigError(f"run: '{name}': expected an integer >= {lo}, got {value!r}")
    spec = arena if isinstance(arena, ArenaSpec) else load_arena(arena)
    the_task = get_task(task)
    params = the_task.arena(arena_params(spec, noise=noise))
    task_params = the_task.params()
    root = jax.random.key(seed)

    runs, order, groups = [], [], {}
    for c, config in enumerate(configs):
        groups.setdefault((config.family, config.capacities), []).append(c)
        for r in range(replicates):
            runs.append({"algorithm": config.name, "config": c, "replicate": r, "params": config.params})
    sharding = run_sharding(devices)
    n_dev = sharding.mesh.size
    parts, finals, timings = {}, [], {"compile_s": 0.0, "run_s": 0.0}
    for members in groups.values():
        members_cfg = [configs[c] for c in members]
        static = run_static(members_cfg[0], members_cfg, spec, steps)
        module = members_cfg[0].module
        stacked = [module.make_params(cfg.params) for cfg in members_cfg for _ in range(replicates)]
        algo_params = jax.tree.map(lambda *xs: jnp.stack(xs), *stacked)
        keys = jax.vmap(lambda r: jax.random.fold_in(root, r))(jnp.tile(jnp.arange(replicates), len(members)))
        (keys, algo_params), count = pad_runs((keys, algo_params), n_dev)
        keys, algo_params = shard_runs((keys, algo_params), sharding)
        start = time.perf_counter()
        compiled = _run_group.lower(keys, algo_params, params, task_params, static, generations,
                                    keep_state).compile()
        timings["compile_s"] += time.perf_counter() - start
        start = time.perf_counter()
        final, records = jax.block_until_ready(compiled(keys, algo_params, params, task_params))
        timings["run_s"] += time.perf_counter() - start
        records = {k: np.asarray(v)[:count] for k, v in records._asdict().items()}
        for i, c in enumerate(members):
            parts[c] = {k: v[i * replicates:(i + 1) * replicates] for k, v in records.items()}
        if keep_state:
            finals.append(jax.tree.map(lambda x: np.asarray(x)[:count], final))
    merged = {k: np.concatenate([parts[c][k] for c in range(len(configs))]) for k in parts[0]}
    timings["runs"] = len(runs)
    timings["devices"] = n_dev
    timings["control_steps_per_s"] = len(runs) * generations * steps / max(timings["run_s"], 1e-9)
    return Results(runs, merged, finals if keep_state else None, timings)


__all__ = ["Results", "configure", "run"]
