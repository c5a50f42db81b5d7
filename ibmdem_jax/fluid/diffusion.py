"""Viscous term on the MAC grid: second-order central Laplacian (face -> face).

Physics contract: returns ``nu * lap(u_d)`` at the u_d faces with the boundary conditions of
``boundaries`` (for constant nu and div u = 0 this equals ``nu div(grad u + grad u^T)``, seed eq. 4).
Stencil along every axis a: ``(q[i-1] - 2 q[i] + q[i+1]) / h_a^2`` on the ghost-padded field; at a
no-slip wall the tangential ghost ``2 U_w - q`` makes the face value U_w (second order globally).
"""

from __future__ import annotations

from jax import lax

from .._types import Array
from .containers import FluidParams, FluidStatic


def diffusion_face(u, d: int, padded, static: FluidStatic, params: FluidParams):
    """nu lap(u_d) at the u_d faces; ``padded[a]`` is u_d padded by 2 ghost layers along axis a."""
    out: float | Array = 0.0
    for a in range(static.ndim):
        P = padded[a]
        n = u.shape[1 + a]
        s = lambda i: lax.slice_in_dim(P, i, i + n, axis=a)
        out = out + (s(1) - 2.0 * s(2) + s(3)) / static.grid.spacing[a] ** 2
    return params.nu.astype(u.dtype) * out
