"""Unit quaternions ``q = (w, x, y, z)`` mapping body-frame vectors to the lab frame.

``rotate(q, v) = R(q) v``; composition ``q_a ⊗ q_b`` applies ``q_b`` first (body-frame increments are
right-multiplied). All functions broadcast over leading axes.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import ArrayLike

from .._types import Array, Float


def multiply(a: Float[Array, "... 4"], b: Float[Array, "... 4"]) -> Float[Array, "... 4"]:
    """Hamilton product ``a ⊗ b``."""
    aw, ax, ay, az = jnp.moveaxis(a, -1, 0)
    bw, bx, by, bz = jnp.moveaxis(b, -1, 0)
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def to_matrix(q: Float[ArrayLike, "... 4"]) -> Float[Array, "... 3 3"]:
    """Rotation matrix ``R(q)`` (body → lab) of a unit quaternion."""
    w, x, y, z = jnp.moveaxis(q, -1, 0)
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def mat_vec(R: Float[Array, "... 3 3"], v: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
    """``R v`` written out (XLA CPU runs a batched 3×3 einsum as a slow tiny-matmul kernel; these
    nine products fuse with their neighbours)."""
    return jnp.stack(
        [R[..., i, 0] * v[..., 0] + R[..., i, 1] * v[..., 1] + R[..., i, 2] * v[..., 2] for i in range(3)], -1
    )


def matT_vec(R: Float[Array, "... 3 3"], v: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
    """``Rᵀ v`` written out."""
    return jnp.stack(
        [R[..., 0, i] * v[..., 0] + R[..., 1, i] * v[..., 1] + R[..., 2, i] * v[..., 2] for i in range(3)], -1
    )


def rotate(q: Float[Array, "... 4"], v: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
    """``R(q) v``."""
    return mat_vec(to_matrix(q), v)


def about_axis(axis: int, angle: Float[Array, "..."]) -> Float[Array, "... 4"]:
    """Quaternion of a rotation by ``angle`` about coordinate axis ``axis`` (0, 1, 2)."""
    half = 0.5 * angle
    c, s = jnp.cos(half), jnp.sin(half)
    zero = jnp.zeros_like(s)
    parts = [zero, zero, zero]
    parts[axis] = s
    return jnp.stack([c, *parts], axis=-1)


def from_axis_angle(axis: Float[Array, "... 3"], angle: Float[ArrayLike, "..."]) -> Float[Array, "... 4"]:
    """Quaternion rotating by ``angle`` about the unit vector ``axis``."""
    half = 0.5 * jnp.asarray(angle)
    return jnp.concatenate([jnp.cos(half)[..., None], jnp.sin(half)[..., None] * axis], axis=-1)


def normalize(q: Float[Array, "... 4"]) -> Float[Array, "... 4"]:
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)
