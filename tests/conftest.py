"""Shared fixtures: the shipped arenas, loaded once per test session.

Jitted functions are module-level (``jax.jit`` caches by static arguments), so
tests that share an arena and shapes share one compile."""
from __future__ import annotations

from dataclasses import dataclass

import pytest

from iaes_jax.arena import ArenaParams, ArenaSpec, ArenaStatic, arena_params, arena_static, load_arena
from iaes_jax.arena.reference import ReferenceArena


@dataclass(frozen=True)
class World:
    spec: ArenaSpec
    static: ArenaStatic
    params: ArenaParams  # light on, noise on
    quiet: ArenaParams  # light on, noise off
    reference: ReferenceArena  # light on, noise off


def _world(name: str) -> World:
    spec = load_arena(name)
    return World(spec, arena_static(spec), arena_params(spec), arena_params(spec, noise=False),
                 ReferenceArena(spec, noise=False))


@pytest.fixture(scope="session")
def epuck() -> World:
    return _world("webots_epuck")


@pytest.fixture(scope="session")
def firebird() -> World:
    return _world("firebird_v")


@pytest.fixture(scope="session", params=["webots_epuck", "firebird_v"])
def world(request) -> World:
    return _world(request.param)
