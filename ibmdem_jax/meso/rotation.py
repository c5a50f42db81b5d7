"""Rotational drag of a point particle (the unresolved model's ``fluid.rotational_drag`` option).

A point-source particle feels no fluid torque from the resolved flow (there is none at its scale:
the seed's point about the mesoscopic model). The option adds the torque of a sphere of the
particle's equal-volume diameter d_v spinning relative to the local gas rotation::

    Ω_rel = ω_p − ½ (∇ × u)(x_p)                     (u: the interstitial gas velocity)
    T_p   = −π μ_f d_v³ f(Re_r) Ω_rel,   Re_r = ρ_f d_v² |Ω_rel| / μ_f

with π μ d³ = 8 π μ a³ the exact Stokes-flow torque on a rotating sphere (Lamb; Happel & Brenner),
and f the correction of Dennis, Singh & Ingham (1980, J. Fluid Mech. 101, 257) for 32 < Re_r <
1000 as it is used in CFD-DEM (Sommerfeld's form C_R = 12.9 Re_r^−½ + 128.4 Re_r^−1 against the
Stokes C_R = 64 π / Re_r): f = C_R Re_r / (64 π), 1 below Re_r = 32 (where the two meet to 0.1 %),
held at its Re_r = 1000 value above. The Reynolds number is written so that the Stokes limit is
exact with T = ½ ρ_f (d/2)⁵ C_R |Ω| Ω; the literature's definitions of Re_r differ by factors of
4, so only the Stokes limit is a reference here. The reaction torque on the gas is not applied
(it would be a curl source ½ ∇ × T δ; at these cell sizes it is far below the drag's force), so the
option changes the particles' spin, not the gas: state it wherever angular momentum is compared.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._types import Array, Float

RE_STOKES = 32.0
RE_MAX = 1000.0


def correction(re_r):
    """f(Re_r) = C_R / C_R,Stokes (module doc): 1 up to Re_r = 32, Dennis et al. above."""
    re = jnp.clip(re_r, RE_STOKES, RE_MAX)
    return jnp.where(re_r <= RE_STOKES, 1.0, (12.9 / jnp.sqrt(re) + 128.4 / re) * re / (64.0 * np.pi))


def torque(
    omega_p: Float[Array, "n 3"], gas_vorticity_p: Float[Array, "n 3"], mu, rho, d_v: float, inertia=None, dt=None
):
    """The rotational drag torque (N·m, lab frame) on each particle (module doc).

    With ``inertia`` (a scalar moment, kg m²) and ``dt``: the torque to hold over a step of ``dt``
    that relaxes Ω_rel as exactly as the exponential e^(−c dt / I) does (c = π μ d³ f): −c Ω_rel
    (1 − e^(−x))/x, x = c dt / I — stable at any step (the spin's relaxation time of a 2 mm sphere
    in water is 0.17 s, of a 10 mm cylinder in air 100 s)."""
    rel = omega_p - 0.5 * gas_vorticity_p
    mag = jnp.sqrt(jnp.sum(rel * rel, axis=1) + 1e-300)
    re_r = rho * d_v**2 * mag / mu
    c = np.pi * mu * d_v**3 * correction(re_r)
    if inertia is not None:
        x = c * dt / inertia
        c = c * jnp.where(x > 1e-6, -jnp.expm1(-x) / jnp.maximum(x, 1e-30), 1.0 - 0.5 * x)
    return -c[:, None] * rel


def centre_vorticity(u_c: Float[Array, "3 nx ny nz"], spacing, periodic) -> Float[Array, "3 nx ny nz"]:
    """∇ × u at the cell centres from cell-centre velocities: central differences (periodic axes
    wrap; at the other ends one-sided), exact for linear fields."""

    def ddx(f, a):
        h = spacing[a]
        if periodic[a]:
            return (jnp.roll(f, -1, axis=a) - jnp.roll(f, 1, axis=a)) / (2 * h)
        return jnp.gradient(f, h, axis=a)

    ux, uy, uz = u_c
    return jnp.stack([ddx(uz, 1) - ddx(uy, 2), ddx(ux, 2) - ddx(uz, 0), ddx(uy, 0) - ddx(ux, 1)])


def centre_velocity(u_f: Float[Array, "3 nx ny nz"], low_rows) -> Float[Array, "3 nx ny nz"]:
    """Cell-centre velocity from the MAC face velocities (component d at each cell's high face);
    ``low_rows[d]``: the values on the domain's low boundary faces of axis d, with axis d of length 1
    (``fluid.boundaries.low_face_value``)."""
    out = []
    for d in range(3):
        q = u_f[d]
        low = jnp.concatenate([low_rows[d], jnp.take(q, jnp.arange(q.shape[d] - 1), axis=d)], axis=d)
        out.append(0.5 * (q + low))
    return jnp.stack(out)
