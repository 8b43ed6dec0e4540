"""Planar geometry of the arena: wall and box segments, ray casting, box distances.

All functions are pure, jittable and unbatched (``vmap`` adds batch axes).
Points are ``[2]`` arrays in m, in the floor frame; a segment is
``[x0, y0, x1, y1]``; a box pose is ``[cx, cy, angle]`` with half side lengths
``[hx, hy]``.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

_PARALLEL = 1e-12


def wall_segments(size: jnp.ndarray) -> jnp.ndarray:
    """The 4 walls of the floor ``[0, W] x [0, H]`` as segments: ``[2] -> [4, 4]``."""
    w, h = size[0], size[1]
    z = jnp.zeros_like(w)
    return jnp.stack([
        jnp.stack([z, z, w, z]),  # bottom
        jnp.stack([w, z, w, h]),  # right
        jnp.stack([w, h, z, h]),  # top
        jnp.stack([z, h, z, z]),  # left
    ])


def box_corners(box_pose: jnp.ndarray, box_half: jnp.ndarray) -> jnp.ndarray:
    """Corners of rotated boxes, counter-clockwise: ``[Nb, 3], [Nb, 2] -> [Nb, 4, 2]``."""
    c, s = jnp.cos(box_pose[:, 2]), jnp.sin(box_pose[:, 2])
    signs = jnp.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]], dtype=box_half.dtype)
    local = signs[None, :, :] * box_half[:, None, :]  # [Nb, 4, 2]
    x = box_pose[:, None, 0] + c[:, None] * local[..., 0] - s[:, None] * local[..., 1]
    y = box_pose[:, None, 1] + s[:, None] * local[..., 0] + c[:, None] * local[..., 1]
    return jnp.stack([x, y], axis=-1)


def box_segments(box_pose: jnp.ndarray, box_half: jnp.ndarray) -> jnp.ndarray:
    """The 4 edges of each box as segments: ``[Nb, 3], [Nb, 2] -> [Nb * 4, 4]``."""
    corners = box_corners(box_pose, box_half)
    nxt = jnp.roll(corners, -1, axis=1)
    return jnp.concatenate([corners, nxt], axis=-1).reshape(-1, 4)


def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


def ray_segment_distance(origin: jnp.ndarray, direction: jnp.ndarray, segments: jnp.ndarray) -> jnp.ndarray:
    """Distance along a ray to each segment, ``+inf`` where the ray misses it.

    ``origin [2]``, ``direction [2]`` (unit vector), ``segments [S, 4]`` -> ``[S]`` (m).
    A ray parallel to a segment misses it."""
    ex = segments[:, 2] - segments[:, 0]
    ey = segments[:, 3] - segments[:, 1]
    wx = segments[:, 0] - origin[0]
    wy = segments[:, 1] - origin[1]
    den = _cross(direction[0], direction[1], ex, ey)
    ok = jnp.abs(den) > _PARALLEL
    den = jnp.where(ok, den, 1.0)
    t = _cross(wx, wy, ex, ey) / den
    s = _cross(wx, wy, direction[0], direction[1]) / den
    hit = ok & (t >= 0.0) & (s >= 0.0) & (s <= 1.0)
    return jnp.where(hit, t, jnp.inf)


def box_distance_one(point: jnp.ndarray, pose: jnp.ndarray, half: jnp.ndarray):
    """Signed distance from a point to one box's boundary (negative inside) and the outward
    normal there: ``point [2], pose [3], half [2] -> ([], [2])``. Moving the point by
    ``(r - distance) * normal`` puts it at distance ``r``."""
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    dx = point[0] - pose[0]
    dy = point[1] - pose[1]
    lx = c * dx + s * dy  # box frame
    ly = -s * dx + c * dy
    sx = jnp.where(lx >= 0, 1.0, -1.0)
    sy = jnp.where(ly >= 0, 1.0, -1.0)
    qx = jnp.abs(lx) - half[0]
    qy = jnp.abs(ly) - half[1]
    px, py = jnp.maximum(qx, 0.0), jnp.maximum(qy, 0.0)
    outside = jnp.sqrt(px * px + py * py)
    inside = jnp.minimum(jnp.maximum(qx, qy), 0.0)
    distance = outside + inside
    safe = jnp.where(outside > 0, outside, 1.0)
    x_face = qx > qy
    nx = jnp.where(outside > 0, sx * px / safe, jnp.where(x_face, sx, 0.0))
    ny = jnp.where(outside > 0, sy * py / safe, jnp.where(x_face, 0.0, sy))
    return distance, jnp.stack([c * nx - s * ny, s * nx + c * ny])


def box_signed_distance(point: jnp.ndarray, box_pose: jnp.ndarray, box_half: jnp.ndarray):
    """:func:`box_distance_one` for every box: ``[2], [Nb, 3], [Nb, 2] -> ([Nb] m, [Nb, 2])``."""
    return jax.vmap(box_distance_one, in_axes=(None, 0, 0))(point, box_pose, box_half)


def disk_overlaps_box(point: jnp.ndarray, radius, pose: jnp.ndarray, half: jnp.ndarray) -> jnp.ndarray:
    """Whether a disk at ``point [2]`` of ``radius`` (m) overlaps one box (``pose [3]``,
    ``half [2]``): the test ``box_distance_one(...)[0] < radius`` without a square root."""
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    dx = point[0] - pose[0]
    dy = point[1] - pose[1]
    px = jnp.maximum(jnp.abs(c * dx + s * dy) - half[0], 0.0)
    py = jnp.maximum(jnp.abs(-s * dx + c * dy) - half[1], 0.0)
    return px * px + py * py < radius * radius
