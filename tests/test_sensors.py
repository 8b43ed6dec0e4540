"""Sensors: the lookup tables, the noise model, the light formula, against the NumPy reference."""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from iaes_jax.arena import irradiance, light_reading, sense
from iaes_jax.arena import reference as ref
from iaes_jax.arena.sensors import ir_distances, ir_readings, lookup
from iaes_jax.rollout import noise_draws

STATIC = 3  # static argument position of (pose, z, params, static)
sense_batch = jax.jit(jax.vmap(sense, in_axes=(0, 0, None, None)), static_argnums=STATIC)
distances_batch = jax.jit(jax.vmap(ir_distances, in_axes=(0, None, None)), static_argnums=2)
ir_batch = jax.jit(jax.vmap(ir_readings, in_axes=(0, 0, None, None)), static_argnums=STATIC)
irradiance_batch = jax.jit(jax.vmap(irradiance, in_axes=(0, None, None)), static_argnums=2)
light_batch = jax.jit(jax.vmap(light_reading, in_axes=(0, 0, None, None)), static_argnums=STATIC)


def facing_left_wall(world, sensor: int, distance: float, y: float = 0.75):
    """A pose from which IR sensor ``sensor``'s ray hits the left wall (x = 0) square on at ``distance``."""
    s = world.spec.ir_sensors[sensor]
    heading = math.pi - s.angle
    c, si = math.cos(heading), math.sin(heading)
    ox = c * s.position[0] - si * s.position[1]
    oy = si * s.position[0] + c * s.position[1]
    return [distance - ox, y - oy, heading]


def test_lookup_interpolates_and_holds_beyond_the_ends(epuck):
    table = epuck.static.ir_table
    x = jnp.array([0.0, 0.0025, 0.03, 0.065, 0.07, 0.2, -1.0])
    raw, rel = lookup(x, table)
    np.testing.assert_allclose(raw, [4095, (4095 + 2133.33) / 2, 234.93, (104.09 + 67.19) / 2, 67.19, 67.19, 4095],
                               rtol=1e-6)
    np.testing.assert_allclose(np.asarray(rel)[[2, 5]], [0.0241, 0.04897], rtol=1e-6)


def test_ir_readings_at_known_distances_reproduce_the_table(world):
    lut = world.spec.ir_lookup
    r = world.spec.robot_radius
    for sensor in range(3):
        rows = [(d, v) for d, v in zip(lut.inputs, lut.values) if d > 0.01]
        poses = np.array([facing_left_wall(world, sensor, d) for d, _ in rows], np.float32)
        assert np.all(poses[:, 0] >= r)  # the robot itself is clear of the wall
        got = np.asarray(distances_batch(poses, world.quiet, world.static))[:, sensor]
        np.testing.assert_allclose(got, [d for d, _ in rows], atol=2e-6)
        reading = np.asarray(ir_batch(poses, np.zeros((len(rows), 3), np.float32), world.quiet,
                                      world.static))[:, sensor]
        cap = world.spec.ir_normalise_max
        want = [min(v, cap) / cap for _, v in rows]
        np.testing.assert_allclose(reading, want, rtol=1e-4, atol=1e-5)


def test_epuck_free_space_reads_about_045(epuck):
    inputs = sense_batch(jnp.array([[0.45, 0.45, 0.7854]]), jnp.zeros((1, 4)), epuck.quiet, epuck.static)
    np.testing.assert_allclose(inputs[0, :3], 67.19 / 150, rtol=1e-6)


def test_ir_noise_is_multiplicative_with_the_table_std(epuck):
    pose = np.array([facing_left_wall(epuck, 1, 0.06)] * 3, np.float32)  # raw 104.09, below the 150 cap
    z = np.array([[0, 0, 0], [0, 1, 0], [0, -2, 0]], np.float32)
    got = np.asarray(ir_batch(pose, z, epuck.params, epuck.static))[:, 1]
    np.testing.assert_allclose(got * 150, 104.09 * (1 + np.array([0, 1, -2]) * 0.03065), rtol=1e-5)
    off = np.asarray(ir_batch(pose, z, epuck.quiet, epuck.static))[:, 1]
    np.testing.assert_allclose(off * 150, 104.09, rtol=1e-5)


def test_noise_draws_are_standard_normal(epuck):
    z = np.asarray(noise_draws(jax.random.key(0), 20000, epuck.static))
    assert z.shape == (20000, 4)
    assert abs(z.mean()) < 0.02 and abs(z.std() - 1) < 0.02


def test_irradiance_by_the_formula_at_known_poses(epuck):
    """A horizontal sensor facing the light from horizontal distance rho: E = I cos(phi) / d^2."""
    spec = epuck.spec
    lx, ly, lz = spec.light_position
    ls = spec.light_sensor
    dz = lz - spec.light_sensor_height
    poses, want = [], []
    for rho, bearing in [(0.2, 0.0), (0.44, 1.0), (0.6, -2.0), (0.3, 3.0)]:
        heading = bearing - ls.angle  # the sensor axis points along `bearing`
        c, s = math.cos(heading), math.sin(heading)
        sx, sy = c * ls.position[0] - s * ls.position[1], s * ls.position[0] + c * ls.position[1]
        # put the sensor at lx - rho (cos b, sin b): its axis then points at the light
        px, py = lx - rho * math.cos(bearing), ly - rho * math.sin(bearing)
        poses.append([px - sx, py - sy, heading])
        d2 = rho ** 2 + dz ** 2
        want.append(spec.light_intensity * (rho / math.sqrt(d2)) / d2)
    poses.append([lx - 0.3, ly, math.pi - ls.angle])  # facing away: nothing
    want.append(0.0)
    got = np.asarray(irradiance_batch(np.array(poses, np.float32), epuck.quiet, epuck.static))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(got, ref.irradiance(epuck.reference, np.array(poses)), rtol=1e-5, atol=1e-7)
    # e-puck: E in [1, 2] W/m^2 reads 4095 (2 - E), so L = 1 - raw / 4095 = E - 1
    level = np.asarray(light_batch(np.array(poses, np.float32), np.zeros(5, np.float32), epuck.quiet,
                                   epuck.static))
    np.testing.assert_allclose(level, np.clip(np.array(want) - 1, 0, 1), atol=1e-5)


def test_light_off_reads_dark(epuck):
    params = epuck.quiet._replace(light_on=jnp.float32(0.0))
    pose = jnp.array([0.3, 0.7785, 0.3])
    assert float(irradiance(pose, params, epuck.static)) == 0.0
    assert float(light_reading(pose, jnp.float32(0.0), params, epuck.static)) == 0.0


def test_firebird_reading_is_darkness(firebird):
    near = light_reading(jnp.array([1.0, 1.0, 0.0]), jnp.float32(0.0), firebird.quiet, firebird.static)
    far = light_reading(jnp.array([0.2, 0.2, 0.0]), jnp.float32(0.0), firebird.quiet, firebird.static)
    assert 0.0 <= float(near) < float(far) <= 1.0  # lower = brighter


def test_sense_against_reference_at_random_poses(world):
    rng = np.random.default_rng(3)
    n = 600
    w, h = world.spec.size
    poses = np.stack([rng.uniform(0.04, w - 0.04, n), rng.uniform(0.04, h - 0.04, n),
                      rng.uniform(-np.pi, np.pi, n)], 1).astype(np.float32)
    z = rng.standard_normal((n, 4)).astype(np.float32)
    got = np.asarray(sense_batch(poses, z, world.params, world.static))
    noisy = ref.ReferenceArena(world.spec, noise=True)
    want = ref.sense(noisy, poses.astype(float), z.astype(float))
    np.testing.assert_allclose(got, want, atol=2e-4)
    assert got.min() >= 0.0 and got.max() <= 1.0


@pytest.mark.parametrize("reflectance", [0.5])
def test_reflectance_scales_the_looked_up_distance(epuck, reflectance):
    params = epuck.quiet._replace(wall_reflectance=jnp.float32(reflectance))
    pose = np.array([facing_left_wall(epuck, 1, 0.02)], np.float32)
    got = np.asarray(distances_batch(pose, params, epuck.static))[0, 1]
    assert got == pytest.approx(0.02 / reflectance, rel=1e-5)
