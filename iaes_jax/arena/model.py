"""The arena as two objects: a hashable static config and an array parameter pytree.

* :class:`ArenaStatic` holds what fixes shapes or is a fact of the robot model
  (body geometry, sensor poses, lookup tables, timing). One compile per value.
* :class:`ArenaParams` holds what a sweep or a lifelong schedule may vary without
  recompiling: box poses, the light, noise levels, wheel gains. Every leaf is an
  array and may carry a leading batch axis under ``vmap``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .spec import ArenaSpec


@dataclass(frozen=True)
class ArenaStatic:
    """Shape-fixing facts of an arena and its robot (hashable; a ``jit`` static argument).

    Lengths in m, angles in rad, speeds in rad/s, time in s."""

    robot_radius: float
    wheel_radius: float
    axle: float
    max_wheel_speed: float
    control_period: float
    substeps: int
    ir_positions: tuple[tuple[float, float], ...]  # [n_ir] body-frame (x, y)
    ir_angles: tuple[float, ...]  # [n_ir]
    ir_table: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]  # distance, raw, rel. noise
    ir_normalise_max: float
    ir_kind: str  # 'proximity' | 'distance'
    light_position: tuple[float, float, float]  # body-frame (x, y) and height above the floor
    light_angle: float
    light_elevation: float
    light_table: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]  # irradiance, raw, rel. noise
    light_normalise_scale: float
    light_normalise_invert: bool
    light_kind: str  # 'brightness' | 'darkness'

    @property
    def n_ir(self) -> int:
        return len(self.ir_angles)

    @property
    def n_inputs(self) -> int:
        """Length of the epitope / controller input: the IR sensors and the light sensor."""
        return self.n_ir + 1

    @property
    def dt(self) -> float:
        """Physics sub-step (s)."""
        return self.control_period / self.substeps


class ArenaParams(NamedTuple):
    """Array parameters of an arena (a pytree; each leaf may gain a leading batch axis).

    Shapes below are unbatched; Nb = number of boxes (may be 0)."""

    size: jnp.ndarray  # [2] m, the floor [0, W] x [0, H] with walls on its edges
    box_pose: jnp.ndarray  # [Nb, 3] centre x, y (m) and angle (rad)
    box_half: jnp.ndarray  # [Nb, 2] half side lengths (m)
    box_reflectance: jnp.ndarray  # [Nb] reflection factor in (0, 1]
    wall_reflectance: jnp.ndarray  # []
    light_position: jnp.ndarray  # [3] m
    light_intensity: jnp.ndarray  # []
    light_ambient: jnp.ndarray  # []
    light_attenuation: jnp.ndarray  # [3] a0, a1, a2 of a0 + a1 d + a2 d^2
    light_on: jnp.ndarray  # [] 1 on, 0 off (multiplies the light's output)
    ir_noise: jnp.ndarray  # [] multiplier of the IR table's noise (0 = noiseless)
    light_noise: jnp.ndarray  # [] multiplier of the light table's noise
    wheel_gain: jnp.ndarray  # [2] left, right multiplier of the commanded wheel speed


def arena_static(spec: ArenaSpec) -> ArenaStatic:
    ir, li = spec.ir_lookup, spec.light_lookup
    return ArenaStatic(
        robot_radius=spec.robot_radius, wheel_radius=spec.wheel_radius, axle=spec.axle,
        max_wheel_speed=spec.max_wheel_speed, control_period=spec.control_period, substeps=spec.substeps,
        ir_positions=tuple(s.position for s in spec.ir_sensors),
        ir_angles=tuple(s.angle for s in spec.ir_sensors),
        ir_table=(ir.inputs, ir.values, ir.noise), ir_normalise_max=spec.ir_normalise_max,
        ir_kind=spec.ir_kind,
        light_position=(*spec.light_sensor.position, spec.light_sensor_height),
        light_angle=spec.light_sensor.angle, light_elevation=spec.light_sensor_elevation,
        light_table=(li.inputs, li.values, li.noise), light_normalise_scale=spec.light_normalise_scale,
        light_normalise_invert=spec.light_normalise_invert, light_kind=spec.light_kind,
    )


def arena_params(spec: ArenaSpec, light_on: bool = True, noise: bool = True) -> ArenaParams:
    """Default parameters of an arena as float32 arrays (``noise=False`` zeroes both noise levels)."""
    f32 = lambda x: jnp.asarray(np.asarray(x, dtype=np.float32))  # noqa: E731
    boxes = spec.boxes
    return ArenaParams(
        size=f32(spec.size),
        box_pose=f32(np.array([[*b.center, b.angle] for b in boxes], dtype=np.float32).reshape(-1, 3)),
        box_half=f32(np.array([[b.size[0] / 2, b.size[1] / 2] for b in boxes], np.float32).reshape(-1, 2)),
        box_reflectance=f32([b.reflectance for b in boxes]),
        wall_reflectance=f32(spec.wall_reflectance),
        light_position=f32(spec.light_position),
        light_intensity=f32(spec.light_intensity),
        light_ambient=f32(spec.light_ambient),
        light_attenuation=f32(spec.light_attenuation),
        light_on=f32(1.0 if light_on else 0.0),
        ir_noise=f32(spec.ir_noise_scale if noise else 0.0),
        light_noise=f32(spec.light_noise_scale if noise else 0.0),
        wheel_gain=f32([1.0, 1.0]),
    )
