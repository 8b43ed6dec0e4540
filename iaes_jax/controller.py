"""The controller: a 4-7-2 feed-forward network with tanh on both layers, on a flat genome.

Genome layout (P = genome length): ``W1`` (n_in x n_hidden, row-major: input
major), then ``b1`` (n_hidden) if ``bias``, then ``W2`` (n_hidden x n_out), then
``b2`` (n_out) if ``bias``. Without bias (the default) P = 4*7 + 7*2 = 42; with
bias P = 51. Outputs are wheel commands in [-1, 1] (left, right), multiplied by
the robot's maximum wheel speed by the kinematics.
"""
from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp


@dataclass(frozen=True)
class NetSpec:
    """Static shape of the controller network."""

    n_in: int = 4
    n_hidden: int = 7
    n_out: int = 2
    bias: bool = False

    @property
    def genome_size(self) -> int:
        extra = self.n_hidden + self.n_out if self.bias else 0
        return self.n_in * self.n_hidden + self.n_hidden * self.n_out + extra


def unpack(genome: jnp.ndarray, net: NetSpec):
    """Flat genome ``[P]`` -> ``(W1 [n_in, n_hidden], b1 [n_hidden], W2 [n_hidden, n_out], b2 [n_out])``
    (zero biases when ``net.bias`` is False)."""
    i, h, o = net.n_in, net.n_hidden, net.n_out
    at = 0
    w1 = genome[at:at + i * h].reshape(i, h); at += i * h
    b1 = genome[at:at + h] if net.bias else jnp.zeros(h, genome.dtype); at += h if net.bias else 0
    w2 = genome[at:at + h * o].reshape(h, o); at += h * o
    b2 = genome[at:at + o] if net.bias else jnp.zeros(o, genome.dtype)
    return w1, b1, w2, b2


def _layer(x: jnp.ndarray, w: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """``b + x @ w``, accumulated input by input in a fixed order (not a dot product, whose
    summation order, and so whose bits, XLA may choose by batch shape)."""
    out = b
    for i in range(w.shape[0]):
        out = out + x[i] * w[i]
    return out


def act(genome: jnp.ndarray, inputs: jnp.ndarray, net: NetSpec) -> jnp.ndarray:
    """Wheel commands ``[n_out]`` in [-1, 1] for sensor inputs ``[n_in]``."""
    w1, b1, w2, b2 = unpack(genome, net)
    hidden = jnp.tanh(_layer(inputs, w1, b1))
    return jnp.tanh(_layer(hidden, w2, b2))
