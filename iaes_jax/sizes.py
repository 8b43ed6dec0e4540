"""How many bytes runs take, and whether that fits this machine, before anything is allocated.

Sizes come from the shapes of the block program of the runs themselves
(``batch.traced_programs``: the program then compiled, or loaded, and run), with no arithmetic
copied from the state and record definitions, so a new record field or archive array is
counted without anyone updating a constant.
"""
from __future__ import annotations

import os

from .errors import UsageError

JAX_OVERHEAD = 400 * 2**20  # bytes: jax, XLA and the compiled programs, roughly


def run_bytes(out_info, generations: int) -> tuple[int, int]:
    """``(state, records)``: bytes of one run's carry (pose and algorithm state) and of its
    records over ``generations`` generations, from ``out_info``, the output shapes of a block
    program of a batch of N runs (``batch.traced_programs``): the carry (leaves ``[N, ...]``) and
    the block's records (leaves ``[N, length, ...]``)."""
    import math

    import jax
    import jax.numpy as jnp

    carry, records = out_info
    nbytes = lambda tree, per_run, times: sum(  # noqa: E731
        int(jnp.dtype(x.dtype).itemsize) * max(1, times * math.prod(x.shape[per_run:])) for x in jax.tree.leaves(tree))
    return nbytes(carry, 1, 1), nbytes(records, 2, generations)


def available_bytes() -> int | None:
    """Memory this process can still take: ``MemAvailable`` of ``/proc/meminfo`` (Linux), else the
    physical memory, else None (unknown: nothing is refused)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def gib(n: float) -> str:
    return f"{n / 2**30:.2f} GiB"


def check_fits(needed: int, what: str, hint: str = "use fewer runs or generations, or a smaller --chunk-runs") -> None:
    """A :class:`UsageError` with the numbers when ``needed`` bytes (plus jax's own) exceed the
    memory available; ``what`` says how ``needed`` was counted."""
    have = available_bytes()
    if have is not None and needed + JAX_OVERHEAD > have:
        raise UsageError(f"{what}: needs about {gib(needed + JAX_OVERHEAD)} ({gib(needed)} of runs, "
                         f"{gib(JAX_OVERHEAD)} for jax), but {gib(have)} is available; {hint}")


def return_freed_memory() -> bool:
    """Give the heap pages that this process has freed back to the system (glibc's
    ``malloc_trim``); True where that was done, False where the C library has no such call.

    XLA's compiler frees its working memory (some 300 MiB for a run group's programs) but the C
    library keeps the pages; the runs' state and records, allocated next as large blocks of their
    own, would then come on top of it. Called once a group's programs are compiled, so that a
    batch's peak memory is the larger of compiling and running, not their sum."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    try:
        trim = ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):
        trim = None
    if trim is None:
        return False
    trim(0)
    return True
