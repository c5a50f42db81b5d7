"""Bed diagnostics (pure, jittable, differentiable).

Bed height: H = 2⟨z⟩, twice the mean height of the body centres of mass. For a bed of uniform
solid fraction resting on z = 0 this is its surface height; unlike a "highest particle" rule it is
smooth in the particle positions, so d H / d μ exists for calibration.
"""
from __future__ import annotations

import jax.numpy as jnp

from .dem import rigid_body
from .dem.model import DemParams, DemStatic, DemState, _mass_props


def bed_height(position) -> jnp.ndarray:
    return 2.0 * jnp.mean(position[:, 2])


def rms_velocity(velocity) -> jnp.ndarray:
    return jnp.sqrt(jnp.mean(jnp.sum(velocity ** 2, -1)))


def frame_diagnostics(static: DemStatic, params: DemParams, state: DemState) -> dict:
    m, inertia = _mass_props(static, params)
    tr, rot = rigid_body.kinetic_energy(m, jnp.broadcast_to(inertia, state.position.shape),
                                        state.orientation, state.velocity, state.angular_velocity)
    return {"bed_height": bed_height(state.position), "kinetic_energy": jnp.sum(tr),
            "rotational_energy": jnp.sum(rot), "rms_velocity": rms_velocity(state.velocity)}
