"""Momentum advection on the MAC grid: flux-form QUICK (face -> face).

Physics contract: returns ``-div(u u_d)`` at the faces of component d, in conservation form, so in a
periodic box the sum over the grid of every component's tendency is zero to round-off (momentum is
conserved). The advected value on each control-volume face is Leonard's QUICK interpolation
(quadratic, upwind-biased: 3/4 upstream + 3/8 downstream - 1/8 far-upstream), second-order overall
and stable with AB2 at any cell Reynolds number below the CFL limit; the advecting velocity is the
linear average of the neighbouring face velocities (exactly divergence-consistent on the MAC grid).

Stencils, along axis a for the control volume of a u_d face (``|`` = CV faces, ``o`` = values)::

    a == d:  u_d faces  k-2   k-1 | k   (CV face at the cell centre between faces k-1 and k)
    a != d:  u_d values j-1   j   | j+1 (CV face at the edge between j and j+1; the advecting
                                         velocity is u_a averaged along d onto the edge)

On a non-periodic boundary face of the CV (a != d) the advected value is the boundary value itself
(the mean of ghost and interior), not a QUICK extrapolation.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from .._types import Array
from .boundaries import assemble, low_face_value, pad_velocity
from .containers import FluidParams, FluidStatic


def quick_face(P, a: int, n: int, velocity):
    """QUICK value on the n + 1 CV faces between padded entries p and p + 1 (p = 1 .. n + 1)."""
    s = lambda i: lax.slice_in_dim(P, i, i + n + 1, axis=a)
    q_m2, q_m1, q_p1, q_p2 = s(0), s(1), s(2), s(3)
    up = 0.75 * q_m1 + 0.375 * q_p1 - 0.125 * q_m2  # flow towards +a
    down = 0.75 * q_p1 + 0.375 * q_m1 - 0.125 * q_p2  # flow towards -a
    return jnp.where(velocity >= 0, up, down)


def advecting_velocity_edge(u, d: int, a: int, static: FluidStatic, params: FluidParams):
    """u_a on the CV faces (edges) of the u_d control volume, a != d: shape n + 1 along a.

    u_a is first extended by its low boundary face along a, then averaged onto the u_d face
    position along d (the high neighbour along d comes from u_a's tangential ghost).
    """
    ua = u[a]
    ua = assemble([low_face_value(ua, a, static, params)], ua, [], a)
    P = pad_velocity(ua, a, d, static, params, g=1)
    n = ua.shape[d]
    return 0.5 * (lax.slice_in_dim(P, 1, n + 1, axis=d) + lax.slice_in_dim(P, 2, n + 2, axis=d))


def advection_face(u, d: int, padded, static: FluidStatic, params: FluidParams):
    """-div(u u_d) at the u_d faces. ``padded[a]`` is u_d padded by 2 along axis a."""
    out: float | Array = 0.0
    for a in range(static.ndim):
        P = padded[a]
        n = u.shape[1 + a]
        if a == d:
            velocity = 0.5 * (lax.slice_in_dim(P, 1, n + 2, axis=a) + lax.slice_in_dim(P, 2, n + 3, axis=a))
            qf = quick_face(P, a, n, velocity)
        else:
            velocity = advecting_velocity_edge(u, d, a, static, params)
            qf = quick_face(P, a, n, velocity)
            if not static.periodic(a):
                mean = lambda i: (
                    0.5 * (lax.slice_in_dim(P, i, i + 1, axis=a) + lax.slice_in_dim(P, i + 1, i + 2, axis=a))
                )
                qf = lax.dynamic_update_slice_in_dim(qf, mean(1).astype(qf.dtype), 0, axis=a)
                qf = lax.dynamic_update_slice_in_dim(qf, mean(n + 1).astype(qf.dtype), n, axis=a)
        flux = velocity * qf
        out = (
            out
            - (lax.slice_in_dim(flux, 1, n + 1, axis=a) - lax.slice_in_dim(flux, 0, n, axis=a)) / static.grid.spacing[a]
        )
    return out
