"""Devices: host-device count for CPU runs, and sharding a run axis over local devices.

JAX on CPU runs a fused loop on one core per device, so a batch of runs uses all
cores only when split over several host devices. Their number must be fixed
before jax starts: call :func:`use_host_devices` first thing (the CLI does).
"""
from __future__ import annotations

import os
import re
import sys

_FLAG = "--xla_force_host_platform_device_count"


def use_host_devices(n: int | None = None) -> None:
    """Ask XLA for ``n`` CPU host devices; must run before jax is imported.

    ``None`` means one per CPU core, unless ``XLA_FLAGS`` already sets a count or jax
    has already started (then what is there is used). An explicit ``n`` that can no
    longer be had is an error. On a GPU machine the flag only affects the CPU platform."""
    if n is None:
        if "jax" in sys.modules or _FLAG in os.environ.get("XLA_FLAGS", ""):
            return
        n = os.cpu_count() or 1
    if n < 1:
        raise ValueError(f"--devices: expected an integer >= 1, got {n}")
    flags = re.sub(rf"{_FLAG}=\d+", "", os.environ.get("XLA_FLAGS", "")).strip()
    wanted = f"{flags} {_FLAG}={n}".strip()
    if "jax" in sys.modules:
        import jax

        if jax.device_count() != n and jax.default_backend() == "cpu":
            raise ValueError(f"jax already started with {jax.device_count()} devices; "
                               f"set XLA_FLAGS='{wanted}' before importing jax")
        return
    os.environ["XLA_FLAGS"] = wanted


def run_sharding(n_devices: int | None = None):
    """A sharding that splits the leading (run) axis over the first ``n_devices`` local devices."""
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = jax.local_devices()
    n = len(devices) if n_devices is None else n_devices
    if n > len(devices):
        raise ValueError(f"asked for {n} devices, only {len(devices)} available")
    mesh = Mesh(devices[:n], ("runs",))
    return NamedSharding(mesh, PartitionSpec("runs"))


def padded_size(count: int, n_devices: int, at_least: int = 0) -> int:
    """Runs to compute for ``count`` real ones on ``n_devices``: at least ``at_least``, at least
    two per device, and a multiple of the device count.

    Two per device because XLA compiles a batch of one into scalar code whose
    transcendental functions (sin, tanh, ...) round differently from the vectorised
    code of larger batches; with two or more, a run's bits do not depend on its batch."""
    target = max(count, at_least, 2 * n_devices)
    return target + (-target % n_devices)


def pad_runs(tree, size: int):
    """Pad the leading (run) axis of every leaf to ``size`` runs by repeating the last run:
    ``(padded tree, original count)``. Drop the padding from results with ``[:count]``."""
    import jax
    import jax.numpy as jnp

    count = jax.tree.leaves(tree)[0].shape[0]
    extra = size - count
    if extra <= 0:
        return tree, count
    pad = lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)])  # noqa: E731
    return jax.tree.map(pad, tree), count


def shard_runs(tree, sharding):
    """Place every leaf of ``tree`` (leading axis = runs, divisible by the device count) on ``sharding``."""
    import jax

    return jax.tree.map(lambda x: jax.device_put(x, sharding), tree)
