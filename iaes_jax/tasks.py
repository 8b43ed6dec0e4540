"""Tasks and their fitness terms (thesis eq. 2.12: F = sum_t fO_t + fP_t).

* obstacle term ``fO = vtr * (1 - vro) * d`` with ``vtr = (vl + vr) / (2 vmax)``
  (signed, so reversing is not rewarded) and ``vro = |vl - vr| / (2 vmax)``
  from the commanded wheel speeds, and ``d`` the clearance: ``min_i (1 - IR_i)``
  for proximity sensors (e-puck), ``min_i IR_i`` for distance sensors (Firebird V);
* light term ``fP`` = the normalised brightness: ``L`` where the light sensor reads
  brightness (e-puck), ``1 - L`` where it reads darkness (Firebird V).

OA: ``fP`` weighted 0, light off. PT-OA: ``fP`` weighted 1, light on.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp

from .arena.model import ArenaParams, ArenaStatic


class TaskParams(NamedTuple):
    """Array parameters of a task (may be batched, or changed by a lifelong schedule)."""

    light_weight: jnp.ndarray  # [] weight of the light term fP


@dataclass(frozen=True)
class Task:
    name: str
    description: str
    light_weight: float
    light_on: bool

    def params(self) -> TaskParams:
        return TaskParams(light_weight=jnp.float32(self.light_weight))

    def arena(self, params: ArenaParams) -> ArenaParams:
        """The arena parameters with the light switched as this task needs."""
        return params._replace(light_on=jnp.full_like(params.light_on, 1.0 if self.light_on else 0.0))


TASKS = {
    "oa": Task("oa", "obstacle avoidance: fO only, light off", 0.0, False),
    "pt-oa": Task("pt-oa", "phototaxis cum obstacle avoidance: fO + fP, light on", 1.0, True),
}


def get_task(name: str) -> Task:
    if name not in TASKS:
        raise ValueError(f"unknown task '{name}': expected one of {', '.join(TASKS)}")
    return TASKS[name]


def clearance(ir: jnp.ndarray, static: ArenaStatic) -> jnp.ndarray:
    """``d`` in [0, 1]: 1 = free all round. ``ir [n_ir]`` normalised readings."""
    return jnp.min(1.0 - ir) if static.ir_kind == "proximity" else jnp.min(ir)


def brightness(light: jnp.ndarray, static: ArenaStatic) -> jnp.ndarray:
    """Normalised light level, 0 dark .. 1 bright, from the normalised reading L."""
    return light if static.light_kind == "brightness" else 1.0 - light


def step_fitness(inputs: jnp.ndarray, command: jnp.ndarray, task: TaskParams, static: ArenaStatic):
    """One control step's ``(fO, fP)`` from the sensor inputs ``[n_ir + 1]`` the controller saw
    and its wheel commands ``[2]`` in [-1, 1] (``v / vmax``)."""
    vtr = 0.5 * (command[0] + command[1])
    vro = 0.5 * jnp.abs(command[0] - command[1])
    f_obstacle = vtr * (1.0 - vro) * clearance(inputs[: static.n_ir], static)
    f_light = task.light_weight * brightness(inputs[static.n_ir], static)
    return f_obstacle, f_light
