"""Differential-drive kinematics with contacts: one control step in physics sub-steps.

The robot is a disk of radius r. Over each sub-step the wheel speeds are constant,
so the body moves exactly on a circular arc. Contacts are resolved on the
*proposed* position: the disk is pushed out of every box it overlaps along the
box's outward normal (it slides along the obstacle) and clamped inside the walls.
If that still leaves it overlapping a box (a gap narrower than the robot), the
sub-step's translation is refused and the robot keeps its previous, valid
position (it still turns). So a robot that starts outside every obstacle never
ends inside one, and driving away from an obstacle is never blocked by it.

Pose: ``[3]`` = x, y (m, floor frame) and heading (rad, counter-clockwise from +x).
"""
from __future__ import annotations

import jax.numpy as jnp

from .geometry import box_signed_distance
from .model import ArenaParams, ArenaStatic

SKIN = 1e-6  # m: a pushed-out disk is left this far from the box, so round-off never leaves it inside


def body_velocity(command: jnp.ndarray, params: ArenaParams, static: ArenaStatic):
    """Wheel commands in [-1, 1] (``[2]``: left, right) -> (forward speed m/s, turn rate rad/s)."""
    wheel = command * static.max_wheel_speed * params.wheel_gain * static.wheel_radius  # m/s at the rims
    forward = 0.5 * (wheel[0] + wheel[1])
    turn = (wheel[1] - wheel[0]) / static.axle
    return forward, turn


def arc(pose: jnp.ndarray, forward, turn, dt: float) -> jnp.ndarray:
    """Exact pose after ``dt`` s at constant forward speed and turn rate: ``[3] -> [3]``.

    The chord of the arc has length ``v dt sinc(w dt / 2)`` and points along the
    mean heading ``theta + w dt / 2``; this is exact for any turn rate, including 0."""
    dtheta = turn * dt
    chord = forward * dt * jnp.sinc(dtheta / (2 * jnp.pi))  # jnp.sinc(x) = sin(pi x) / (pi x)
    mid = pose[2] + 0.5 * dtheta
    return jnp.stack([pose[0] + chord * jnp.cos(mid), pose[1] + chord * jnp.sin(mid), pose[2] + dtheta])


def resolve_contacts(previous: jnp.ndarray, proposed: jnp.ndarray, params: ArenaParams, static: ArenaStatic):
    """Resolve the disk at ``proposed`` (``[2]``, m) against boxes and walls.

    Returns ``(position [2], in_contact bool)``; ``previous`` must be a valid position."""
    r = static.robot_radius
    distance, normal = box_signed_distance(proposed, params.box_pose, params.box_half)
    depth = r - distance  # [Nb], > 0 where the disk overlaps the box
    # A sum over boxes whose order XLA may pick by batch shape: its bits are still fixed, as
    # float addition is commutative and adding zeros is exact, so any order gives the same
    # result while the disk overlaps at most two boxes at once (three would need three boxes
    # within one robot diameter of each other).
    push = jnp.sum(jnp.where(depth > 0, depth + SKIN, 0.0)[:, None] * normal, axis=0)
    low, high = jnp.full((2,), r), params.size - r
    position = jnp.clip(proposed + push, low, high)
    contact = jnp.any(depth > 0) | jnp.any((proposed < low) | (proposed > high))
    after, _ = box_signed_distance(position, params.box_pose, params.box_half)
    stuck = jnp.any(after < r)
    return jnp.where(stuck, previous, position), contact


def drive(pose: jnp.ndarray, command: jnp.ndarray, params: ArenaParams, static: ArenaStatic):
    """One control step (``static.substeps`` sub-steps of ``static.dt`` s) at a fixed wheel command.

    ``pose [3]``, ``command [2]`` in [-1, 1] -> ``(pose [3], contacts int32)``: the number of
    sub-steps in which the proposed pose touched an obstacle. A heading that leaves [-pi, pi) is wrapped."""
    forward, turn = body_velocity(command, params, static)
    contacts = jnp.int32(0)
    for _ in range(static.substeps):
        moved = arc(pose, forward, turn, static.dt)
        position, contact = resolve_contacts(pose[:2], moved[:2], params, static)
        pose = jnp.concatenate([position, moved[2:]])
        contacts = contacts + contact.astype(jnp.int32)
    heading = pose[2]
    outside = (heading < -jnp.pi) | (heading >= jnp.pi)
    heading = jnp.where(outside, jnp.mod(heading + jnp.pi, 2 * jnp.pi) - jnp.pi, heading)
    return pose.at[2].set(heading), contacts
