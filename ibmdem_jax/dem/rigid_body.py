"""Rigid-body kinematics: a second-order, time-reversible splitting integrator.

Translation is velocity Verlet (kick–drift–kick). Rotation uses the same kick–drift–kick with the
torque kicking the lab-frame angular momentum and the torque-free "drift" done by the symplectic
splitting of Dullweber, Leimkuhler & McLachlan (1997): the free-rotor Hamiltonian
H = Σ L_k²/(2 I_k) (body frame, principal axes) is split into three exact rotations about the body
axes, applied as x(h/2) y(h/2) z(h) y(h/2) x(h/2). Each sub-rotation conserves |L| exactly, so the
scheme keeps |L| to round-off, the energy bounded, and the precession of a symmetric top exact to
O(h²). Euler's equations in the body frame, dL_b/dt = L_b × ω_b, are what the splitting integrates.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._types import Array, Float
from . import quaternion as quat


def _rotate_body_axis(q, L_body, inertia, axis: int, h):
    """Exact flow of H_k = L_k²/(2 I_k) for time h: turn the body by θ about its axis k."""
    theta = h * L_body[..., axis] / inertia[..., axis]
    c, s = jnp.cos(theta), jnp.sin(theta)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    li, lj = L_body[..., i], L_body[..., j]
    # L_b rotates by -θ about axis k
    new_i = c * li + s * lj
    new_j = -s * li + c * lj
    L_body = L_body.at[..., i].set(new_i).at[..., j].set(new_j)
    q = quat.multiply(q, quat.about_axis(axis, theta))
    return q, L_body


def free_rotation(q: Float[Array, "n 4"], L_body: Float[Array, "n 3"], inertia: Float[Array, "n 3"], h):
    """Advance a torque-free rigid body by h (DLM splitting); returns (q, L_body), q renormalized.
    (A body with equal principal moments takes the exact :func:`isotropic_turn` instead.)"""
    half = 0.5 * h
    q, L_body = _rotate_body_axis(q, L_body, inertia, 0, half)
    q, L_body = _rotate_body_axis(q, L_body, inertia, 1, half)
    q, L_body = _rotate_body_axis(q, L_body, inertia, 2, h)
    q, L_body = _rotate_body_axis(q, L_body, inertia, 1, half)
    q, L_body = _rotate_body_axis(q, L_body, inertia, 0, half)
    return quat.normalize(q), L_body


def _turn(half_w):
    """The unit quaternion (cos φ, sin φ ω̂) of a turn by 2φ about ω̂, from φ ω̂ (written with
    sin φ / φ so that a body at rest and its gradient are exact)."""
    phi2 = jnp.sum(half_w**2, axis=-1, keepdims=True)
    small = phi2 < 1e-8
    phi = jnp.sqrt(jnp.where(small, 1.0, phi2))
    cos = jnp.where(small, 1.0 - 0.5 * phi2, jnp.cos(phi))
    sinc = jnp.where(small, 1.0 - phi2 / 6.0, jnp.sin(phi) / phi)
    return jnp.concatenate([cos, sinc * half_w], axis=-1)


def isotropic_turn(q, omega_lab, h):
    """Exact torque-free flow of a body with equal principal moments, whose ω = L / I is constant:
    q ← (cos φ, sin φ ω̂) ⊗ q with φ = |ω| h / 2 (lab frame)."""
    return quat.normalize(quat.multiply(_turn(0.5 * h * omega_lab), q))


def angular_momentum_lab(q, omega_lab, inertia):
    """L = R I Rᵀ ω (lab frame)."""
    R = quat.to_matrix(q)
    w_body = quat.matT_vec(R, omega_lab)
    return quat.mat_vec(R, inertia * w_body)


def omega_from_momentum(q, L_lab, inertia):
    """ω = R I⁻¹ Rᵀ L (lab frame)."""
    R = quat.to_matrix(q)
    L_body = quat.matT_vec(R, L_lab)
    return quat.mat_vec(R, L_body / inertia)


def kinetic_energy(mass, inertia, q, velocity, omega_lab):
    """Translational and rotational kinetic energy per body."""
    R = quat.to_matrix(q)
    w_body = quat.matT_vec(R, omega_lab)
    trans = 0.5 * mass * jnp.sum(velocity**2, -1)
    rot = 0.5 * jnp.sum(inertia * w_body**2, -1)
    return trans, rot
