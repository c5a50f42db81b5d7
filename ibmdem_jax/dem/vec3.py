"""Structure-of-arrays 3-vectors for the contact kernels.

On CPU, XLA vectorizes elementwise fusions over long 1-D arrays well but turns stacked (3, M)
arrays that are sliced and re-stacked (cross products) into branchy per-element code. Keeping the
three components as separate arrays makes every contact kernel a clean elementwise fusion.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class V3(NamedTuple):
    x: jnp.ndarray
    y: jnp.ndarray
    z: jnp.ndarray

    # tuple's + and * mean concatenation/repetition; override them with vector arithmetic
    def __add__(a, b):
        return V3(a.x + b.x, a.y + b.y, a.z + b.z)

    def __sub__(a, b):
        return V3(a.x - b.x, a.y - b.y, a.z - b.z)

    def __neg__(a):
        return V3(-a.x, -a.y, -a.z)

    def __mul__(a, s):
        return V3(a.x * s, a.y * s, a.z * s)

    def __rmul__(a, s):  # a def, not `__rmul__ = __mul__`: a NamedTuple body takes no plain assignments
        return a * s

    def __truediv__(a, s):
        return V3(a.x / s, a.y / s, a.z / s)

    def dot(a, b):
        return a.x * b.x + a.y * b.y + a.z * b.z

    def cross(a, b):
        return V3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x)

    def norm(a):
        """|a| with a finite (zero) gradient at a = 0."""
        s = a.dot(a)
        ok = s > 0
        return jnp.where(ok, jnp.sqrt(jnp.where(ok, s, 1.0)), 0.0)

    def take(a, idx):
        return V3(a.x[idx], a.y[idx], a.z[idx])

    def stack(a, axis: int = 0):
        """Stacked array; the components are materialized first (an optimization barrier keeps
        XLA from fusing their whole computation into a slow concatenation)."""
        x, y, z = jax.lax.optimization_barrier((a.x, a.y, a.z))
        return jnp.stack([x, y, z], axis=axis)

    def wrap(a, period):
        """Minimum image of a separation: each component with a period L > 0 (a static tuple)
        folded into [-L/2, L/2]; components with L = 0 unchanged."""
        f = lambda c, L: c - L * jnp.round(c / L) if L > 0 else c
        return V3(f(a.x, period[0]), f(a.y, period[1]), f(a.z, period[2]))

    def map(a, fn):
        return V3(fn(a.x), fn(a.y), fn(a.z))

    @staticmethod
    def of(arr, axis: int = 0) -> "V3":
        """Split an array with a length-3 axis into components."""
        arr = jnp.moveaxis(arr, axis, 0)
        return V3(arr[0], arr[1], arr[2])

    @staticmethod
    def where(cond, a: "V3", b) -> "V3":
        if not isinstance(b, V3):
            return V3(jnp.where(cond, a.x, b), jnp.where(cond, a.y, b), jnp.where(cond, a.z, b))
        return V3(jnp.where(cond, a.x, b.x), jnp.where(cond, a.y, b.y), jnp.where(cond, a.z, b.z))
