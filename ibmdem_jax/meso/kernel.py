"""Particle ↔ grid transfer of the unresolved (point-source) model: a volume-conserving, smooth
kernel on the MAC grid.

Physics contract. Each particle's quantity q_i (its volume, its drag) is spread over the nodes of
one of the grid's staggered lattices — the cell centres (gas fraction ε) or the faces of velocity
component d (interphase force) — with the tensor-product quadratic B-spline (triangular-shaped
cloud) of width one cell per axis: w(s) = 3/4 − s² for |s| ≤ 1/2, (3/2 − |s|)²/2 for 1/2 ≤ |s| ≤ 3/2,
s = (x − x_node)/h. The weights of a particle sum to exactly 1 (partition of unity), and are C¹ in
its position, so ε and the drag have continuous gradients with respect to the particle poses.
Near a boundary the weights of nodes beyond it are folded back onto the last node inside (a
mirror), so nothing is lost: Σ_nodes w = 1 holds everywhere and Σ_cells (1 − ε) ΔV = Σ_i V_i to
round-off. Periodic axes wrap. The same weights carry a gas velocity to a particle (interpolation,
the adjoint of spreading), so the momentum the gas loses to drag is exactly what the particles
get (``meso.step``).

Averaging length. A point-source model needs the averaging volume to span a particle or more in
every direction; a thin box (the seed's 20 mm gap holds two 10 mm cylinders) cannot be cut into
cells that large and still have the ≥ 4 cells per axis the gas solver needs. Along an axis whose
cells are smaller than that, the spread field is smoothed by ``passes`` applications of the
[1/4, 1/2, 1/4] filter with mirrored ends (each pass adds h²/2 to the kernel's variance; the filter
matrix is symmetric with unit column sums, so volume and momentum are still conserved exactly and
interpolation through the same filter stays the adjoint of spreading) until the kernel's standard
deviation reaches ``length`` (the equal-volume diameter): passes = ceil((length² − h²/4)/(h²/2)).
"""

from __future__ import annotations

import dataclasses
from typing import cast

import jax
import jax.numpy as jnp
import numpy as np

from ibmdem_jax.fluid.grid import Grid


@dataclasses.dataclass(frozen=True)
class Lattice:
    """Nodes x_k = origin + (k + offset) h along each axis, k = lo .. hi (inclusive): the first and
    last node that may carry weight (a wall face that is held at zero carries none)."""

    grid: Grid
    offset: tuple  # per axis: 0.5 for cell centres, 1.0 along d for the faces of u_d
    lo: tuple  # per axis: first node carrying weight
    hi: tuple  # per axis: last node carrying weight
    periodic: tuple
    passes: tuple = (0, 0, 0)  # per axis: smoothing passes (module doc, "Averaging length")


def smoothing_passes(grid: Grid, length: float) -> tuple:
    """Filter passes per axis that bring the kernel's standard deviation to ``length``."""
    return tuple(max(0, int(np.ceil((length**2 - h * h / 4) / (h * h / 2) - 1e-9))) for h in grid.spacing)


def centre_lattice(grid: Grid, periodic, length: float = 0.0) -> Lattice:
    n = grid.shape
    return Lattice(
        grid, (0.5,) * 3, (0, 0, 0), tuple(m - 1 for m in n), tuple(periodic), smoothing_passes(grid, length)
    )


def face_lattice(grid: Grid, periodic, d: int, high_fixed: bool, length: float = 0.0) -> Lattice:
    """The faces of component d (face k is the high face of cell k); ``high_fixed``: the last face
    is a wall (zero normal velocity), so weight is folded onto the face before it."""
    n = grid.shape
    off = tuple(1.0 if a == d else 0.5 for a in range(3))
    hi = tuple((m - 2 if (a == d and high_fixed) else m - 1) for a, m in enumerate(n))
    return Lattice(grid, off, (0, 0, 0), hi, tuple(periodic), smoothing_passes(grid, length))


def smooth(lat: Lattice, field):
    """The lattice's smoothing filter applied to a node field (symmetric, conservative; identity
    without passes). Nodes outside lo..hi stay zero."""
    for a in range(3):
        m = lat.passes[a]
        if m == 0:
            continue
        lo, hi = lat.lo[a], lat.hi[a]
        n = field.shape[a]
        part = jax.lax.slice_in_dim(field, lo, hi + 1, axis=a)
        for _ in range(m):
            if lat.periodic[a]:
                prev, nxt = jnp.roll(part, 1, axis=a), jnp.roll(part, -1, axis=a)
            else:
                k = part.shape[a]
                first = jax.lax.slice_in_dim(part, 0, 1, axis=a)
                last = jax.lax.slice_in_dim(part, k - 1, k, axis=a)
                prev = jnp.concatenate([first, jax.lax.slice_in_dim(part, 0, k - 1, axis=a)], axis=a)
                nxt = jnp.concatenate([jax.lax.slice_in_dim(part, 1, k, axis=a), last], axis=a)
            part = 0.25 * prev + 0.5 * part + 0.25 * nxt
        pad = [(0, 0)] * field.ndim
        pad[a] = (lo, n - 1 - hi)
        field = jnp.pad(part, pad)
    return field


def _axis_weights(x, a: int, lat: Lattice):
    """Per particle: the three node indices along axis a and their weights, (P, 3) each."""
    h = lat.grid.spacing[a]
    origin = cast(tuple[float, ...], lat.grid.origin)  # never None after Grid.__post_init__
    s = (x - origin[a]) / h - lat.offset[a]
    k0 = jnp.floor(s + 0.5)  # nearest node
    t = s - k0  # in [-1/2, 1/2)
    w = jnp.stack([0.5 * (0.5 - t) ** 2, 0.75 - t * t, 0.5 * (0.5 + t) ** 2], axis=-1)
    k = k0.astype(jnp.int32)[:, None] + jnp.arange(-1, 2, dtype=jnp.int32)[None, :]
    n = lat.grid.shape[a]
    if lat.periodic[a]:
        k = jnp.mod(k, n)
    else:
        k = jnp.clip(k, lat.lo[a], lat.hi[a])  # fold the weight beyond a boundary onto the last node
    return k, w


def weights(lat: Lattice, position) -> tuple[jax.Array, jax.Array]:
    """Flat node indices (P, 27) and weights (P, 27) of every particle on the lattice."""
    ks, ws = zip(*(_axis_weights(position[:, a], a, lat) for a in range(3)))
    nx, ny, nz = lat.grid.shape
    flat = (ks[0][:, :, None, None] * ny + ks[1][:, None, :, None]) * nz + ks[2][:, None, None, :]
    w = ws[0][:, :, None, None] * ws[1][:, None, :, None] * ws[2][:, None, None, :]
    P = position.shape[0]
    return flat.reshape(P, 27), w.reshape(P, 27)


def spread(lat: Lattice, idx, w, q):
    """Σ_i q_i w_ik on the lattice's nodes, smoothed, (nx, ny, nz); q: (P,)."""
    out = jnp.zeros((int(np.prod(lat.grid.shape)),), q.dtype).at[idx.reshape(-1)].add((w * q[:, None]).reshape(-1))
    return smooth(lat, out.reshape(lat.grid.shape))


def gather(lat: Lattice, idx, w, field):
    """The adjoint of ``spread``: Σ_k w_ik (S field)_k per particle, (P,)."""
    return jnp.sum(w * smooth(lat, field).reshape(-1)[idx], axis=1)
