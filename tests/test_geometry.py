"""Geometry against hand-computed values and the NumPy reference."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from iaes_jax.arena.geometry import (box_corners, box_segments, box_signed_distance, ray_segment_distance,
                                     wall_segments)
from iaes_jax.arena import reference as ref

rays = jax.jit(jax.vmap(ray_segment_distance, in_axes=(0, 0, None)))
box_distance = jax.jit(jax.vmap(box_signed_distance, in_axes=(0, None, None)))


def test_wall_segments_exact():
    np.testing.assert_array_equal(
        wall_segments(jnp.array([1.5, 1.0])),
        [[0, 0, 1.5, 0], [1.5, 0, 1.5, 1.0], [1.5, 1.0, 0, 1.0], [0, 1.0, 0, 0]])


def test_box_corners_of_a_rotated_square():
    corners = box_corners(jnp.array([[1.0, 1.0, np.pi / 4]]), jnp.array([[0.1, 0.1]]))
    d = 0.1 * np.sqrt(2)
    np.testing.assert_allclose(corners[0], [[1, 1 - d], [1 + d, 1], [1, 1 + d], [1 - d, 1]], atol=1e-6)


def test_ray_segment_hand_built():
    segs = jnp.array([[1.0, -1.0, 1.0, 1.0],   # vertical at x = 1
                      [2.0, 0.5, 3.0, 0.5],    # above the ray's line
                      [-1.0, -1.0, -1.0, 1.0],  # behind the ray
                      [0.0, 0.0, 5.0, 0.0]])   # collinear: parallel, a miss
    d = ray_segment_distance(jnp.array([0.0, 0.0]), jnp.array([1.0, 0.0]), segs)
    np.testing.assert_array_equal(d, [1.0, np.inf, np.inf, np.inf])
    diag = ray_segment_distance(jnp.array([0.0, 0.0]), jnp.array([np.sqrt(0.5), np.sqrt(0.5)]), segs[:1])
    np.testing.assert_allclose(diag, [np.sqrt(2)], rtol=1e-6)


def test_rays_against_reference():
    rng = np.random.default_rng(1)
    segs = rng.uniform(0, 1.5, (16, 4)).astype(np.float32)
    origins = rng.uniform(0, 1.5, (400, 2)).astype(np.float32)
    angles = rng.uniform(-np.pi, np.pi, 400)
    directions = np.stack([np.cos(angles), np.sin(angles)], 1).astype(np.float32)
    got = np.asarray(rays(origins, directions, segs))
    want = ref.ray_distances(origins.astype(float), directions.astype(float), segs.astype(float))
    assert np.array_equal(np.isinf(got), np.isinf(want))  # same hits (no grazing cases in this draw)
    finite = np.isfinite(want)
    assert finite.sum() > 1000
    np.testing.assert_allclose(got[finite], want[finite], rtol=1e-5, atol=1e-6)


def test_box_signed_distance_hand_built():
    pose, half = jnp.array([[0.0, 0.0, 0.0]]), jnp.array([[1.0, 0.5]])
    points = jnp.array([[2.0, 0.0], [0.0, -1.5], [2.0, 1.5], [0.7, 0.0], [0.0, 0.25]])
    d, n = box_distance(points, pose, half)
    np.testing.assert_allclose(d[:, 0], [1.0, 1.0, np.sqrt(2), -0.3, -0.25], rtol=1e-6)
    s = np.sqrt(0.5)
    np.testing.assert_allclose(n[:, 0], [[1, 0], [0, -1], [s, s], [1, 0], [0, 1]], atol=1e-6)


def test_box_signed_distance_against_reference_polygons():
    rng = np.random.default_rng(2)
    pose = np.array([[0.8809, 0.9961, np.radians(60)], [0.3, 0.4, -0.3]], np.float32)
    half = np.array([[0.05, 0.05], [0.1, 0.03]], np.float32)
    points = rng.uniform(0, 1.5, (2000, 2)).astype(np.float32)
    d, n = (np.asarray(a) for a in box_distance(points, pose, half))
    corners = np.asarray(box_corners(pose, half), float)
    for b in range(2):
        want_d, want_n = ref.polygon_signed_distance(points.astype(float), corners[b])
        np.testing.assert_allclose(d[:, b], want_d, atol=2e-6)
        np.testing.assert_allclose(n[:, b], want_n, atol=2e-4)


def test_box_segments_close_each_box():
    segs = np.asarray(box_segments(jnp.array([[0.5, 0.5, 0.3]]), jnp.array([[0.1, 0.2]])))
    assert segs.shape == (4, 4)
    np.testing.assert_allclose(segs[:, 2:], np.roll(segs[:, :2], -1, axis=0), atol=1e-7)
