"""Collision-free random poses, drawn without data-dependent branches."""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .geometry import box_signed_distance
from .model import ArenaParams, ArenaStatic

CLEARANCE = 1e-3  # m between a drawn robot and any obstacle


def random_free_pose(key, params: ArenaParams, static: ArenaStatic, candidates: int = 64) -> jnp.ndarray:
    """A pose ``[3]`` (x, y in m, heading in rad) uniform over the free floor.

    Draws ``candidates`` poses uniformly over the floor inside the walls and keeps the
    first that clears every box by ``CLEARANCE`` (rejection sampling, so the result is
    uniform over the free space). With the shipped arenas the chance that all miss is
    below 1e-60; should it happen, the first candidate is returned regardless."""
    r = static.robot_radius + CLEARANCE
    k_xy, k_heading = jax.random.split(key)
    u = jax.random.uniform(k_xy, (candidates, 2), dtype=jnp.float32)
    xy = r + u * (params.size - 2 * r)
    heading = jax.random.uniform(k_heading, (candidates,), dtype=jnp.float32, minval=-jnp.pi, maxval=jnp.pi)
    distance, _ = jax.vmap(box_signed_distance, in_axes=(0, None, None))(xy, params.box_pose, params.box_half)
    free = jnp.all(distance >= r, axis=1) if params.box_pose.shape[0] else jnp.ones(candidates, bool)
    first = jnp.argmax(free)
    return jnp.concatenate([xy[first], heading[first, None]])
