"""Exact projection onto discretely divergence-free MAC fields.

Physics contract: ``project(u_star, dt)`` returns ``(u, phi)`` with ``u = u_star - dt grad_h phi``
and ``div_h u = 0`` at every cell to the round-off of the Poisson solve (fast path:
``max |div_h u| * h / U`` of order 1e-6 in float32 and 1e-14 in float64), where ``div_h`` is
face -> centre and ``grad_h`` centre -> face. Normal velocities on walls and inlets are left
unchanged (Neumann phi; stored high-side wall faces are set to zero first); the outlet face velocity is corrected with phi = 0 on the face, so the
outflow equals the inflow to round-off.

Stencils (axis d; face k is the high face of cell k)::

    div_h:   (u_d[c] - u_d[c-1]) / h_d       (u_d[-1] = low boundary face value)
    grad_h:  (phi[k+1] - phi[k]) / h_d       (phi[n] = ghost: wrap / Neumann / -phi[n-1])
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from .boundaries import assemble, low_face_value, pad_pressure_high, zero_fixed_faces
from .containers import FluidParams, FluidStatic


def divergence_face_to_centre(u, static: FluidStatic, params: FluidParams):
    """div_h u at cell centres (u: (ndim, *shape) face velocities)."""
    out = 0.0
    for d in range(static.ndim):
        q = u[d]
        n = q.shape[d]
        prev = assemble([low_face_value(q, d, static, params)], lax.slice_in_dim(q, 0, n - 1, axis=d), [], d)
        out = out + (q - prev) / static.grid.spacing[d]
    return out


def gradient_centre_to_face(phi, static: FluidStatic):
    """grad_h phi at the faces, (ndim, *shape); zero on high-side walls (Neumann)."""
    comps = []
    for d in range(static.ndim):
        n = phi.shape[d]
        P = pad_pressure_high(phi, d, static)
        comps.append(
            (lax.slice_in_dim(P, 1, n + 1, axis=d) - lax.slice_in_dim(P, 0, n, axis=d)) / static.grid.spacing[d]
        )
    return jnp.stack(comps)


def project(u_star, dt, static: FluidStatic, params: FluidParams, solve, phi0=None):
    """Project u_star onto div_h u = 0; returns (u, phi) with u = u_star - dt grad_h phi."""
    u_star = zero_fixed_faces(u_star, static)
    rhs = divergence_face_to_centre(u_star, static, params) / dt
    if static.outlet_axis is None:
        rhs = rhs - jnp.mean(rhs)  # compatibility of the Neumann / periodic problem
    phi = solve(rhs, phi0)
    u = u_star - dt * gradient_centre_to_face(phi, static)
    return zero_fixed_faces(u, static), phi
