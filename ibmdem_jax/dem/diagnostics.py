"""Bed diagnostics (pure, jittable, differentiable).

Bed height: H = 2⟨z⟩, twice the mean height of the body centres of mass. For a bed of uniform
solid fraction resting on z = 0 this is its surface height; unlike a "highest particle" rule it is
smooth in the particle positions, so d H / d μ exists for calibration. Surface height: the mean
centre height of the highest 20 % of the bodies (the top layer; it sees the heap's shape, which
2⟨z⟩ averages away).

Pressure drop (coupled scenes): Δp = ⟨p⟩(first cell layer, at the bottom of the plenum: z = −plenum + Δ/2)
− ⟨p⟩(z_tap), the mean over
the horizontal cross-section of the cell-centre pressure; ⟨p⟩(z_tap) is linearly interpolated
between the two cell-centre layers around z_tap (default 0.2 m, DESIGN §2's upper tap) and z_tap is
clipped to [Δ/2, top cell centre]. It includes the gas's own hydrostatic head ρ_f g (z_tap − Δ/2)
(≈ 2.3 Pa for air over 0.2 m), which is not subtracted.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ibmdem_jax.dem import rigid_body
from ibmdem_jax.dem.model import DemParams, DemStatic, DemState, _mass_props


SURFACE_FRACTION = 0.2


def bed_height(position) -> jnp.ndarray:
    return 2.0 * jnp.mean(position[:, 2])


def surface_height(position) -> jnp.ndarray:
    """Height of the bed's surface layer: the mean centre height of the highest
    ``SURFACE_FRACTION`` (20 %) of the bodies, at least one. Piecewise smooth in the positions (the
    gradient of a sort is a permutation), unlike the single highest body."""
    z = position[:, 2]
    k = max(1, int(round(SURFACE_FRACTION * z.shape[0])))
    return jnp.mean(jnp.sort(z)[-k:])


def rms_velocity(velocity) -> jnp.ndarray:
    return jnp.sqrt(jnp.mean(jnp.sum(velocity**2, -1)))


def frame_diagnostics(static: DemStatic, params: DemParams, state: DemState) -> dict:
    m, inertia = _mass_props(static, params)
    tr, rot = rigid_body.kinetic_energy(
        m, jnp.broadcast_to(inertia, state.position.shape), state.orientation, state.velocity, state.angular_velocity
    )
    return {
        "bed_height": bed_height(state.position),
        "surface_height": surface_height(state.position),
        "kinetic_energy": jnp.sum(tr),
        "rotational_energy": jnp.sum(rot),
        "rms_velocity": rms_velocity(state.velocity),
    }


def pressure_tap_weights(grid, z_tap: float):
    """(k0, k1, w1, z_used): ⟨p⟩(z_tap) = (1 − w1) ⟨p⟩_k0 + w1 ⟨p⟩_k1 over the cell-centre layers (host)."""
    zc = grid.centres(2)
    z = min(max(float(z_tap), zc[0]), zc[-1])
    k0 = int(min(max(np.searchsorted(zc, z, side="right") - 1, 0), len(zc) - 2))
    w1 = (z - zc[k0]) / (zc[k0 + 1] - zc[k0])
    return k0, k0 + 1, float(w1), float(z)


def layer_pressure_drop(layer, grid, z_tap: float = 0.2):
    """Δp between the first layer and z_tap of layer-mean pressures ``layer`` (..., nz), jnp or np."""
    k0, k1, w1, _ = pressure_tap_weights(grid, z_tap)
    return layer[..., 0] - ((1.0 - w1) * layer[..., k0] + w1 * layer[..., k1])


def pressure_drop(p, grid, z_tap: float = 0.2):
    """Δp between the first cell layer and z_tap (see the module docstring); p: (nx, ny, nz)."""
    return layer_pressure_drop(jnp.mean(p, axis=(0, 1)), grid, z_tap)
