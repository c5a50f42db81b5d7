"""Kajishima's volume-weighted direct forcing and the fluid loads on the particles (seed eqs. 4–9).

Physics contract, per velocity component d at its faces (Δt the gas step, û the predicted velocity
*including* the previous pressure gradient, as in the seed's eq. 5)::

    u_p,i = v_i + ω_i × r                        (rigid-body velocity of particle i)
    f_i   = s α_i (u_p,i − û) / Δt,   s = 1 / max(Σ_j α_j, 1)
    f     = Σ_i f_i                   (the volume force per unit mass put into the gas)
    F_i   = −ρ_f ΔV Σ f_i,   T_i = −ρ_f ΔV Σ r × f_i

so that u = û + Δt f = (1 − α) û + α ū_p with α = min(Σ α_j, 1) and ū_p the α-weighted particle
velocity: the cap is shared in proportion to α_i and Σ_i F_i = −ρ_f ΔV Σ f exactly (momentum
balance, tested). The loads are the seed's eq. 7–8 integrals; :mod:`ibmdem_jax.coupling` adds the
inertia of the fluid inside the particle and buoyancy (the complete particle equations).
"""

from __future__ import annotations

import jax.numpy as jnp

from .volume_fraction import Box, IbmStatic, gather


def rigid_velocity(box: Box, d: int, velocity, omega):
    """Component d of v + ω × r at the box points, (N, b, b, b)."""
    rx, ry, rz = box.rel
    v = velocity[:, d, None, None, None]
    w = [omega[:, a, None, None, None] for a in range(3)]
    cross = (w[1] * rz - w[2] * ry, w[2] * rx - w[0] * rz, w[0] * ry - w[1] * rx)[d]
    return v + cross


def moments(boxes, values):
    """Σ w and Σ r × (w e_d) per particle for per-component point values ``values[d]`` (N, b, b, b);
    returns (force-like (N, 3), torque-like (N, 3)). The lever-arm sums use the box's separable
    coordinates: Σ r_a w = Σ_k r_a[k] (Σ over the other two axes of w)."""

    def lever(box, w, a):
        other = tuple(x for x in (1, 2, 3) if x != a + 1)
        return jnp.sum(box.rel[a].reshape(w.shape[0], -1) * jnp.sum(w, axis=other), axis=1)

    F, tx, ty, tz = [], 0.0, 0.0, 0.0
    for d, (box, w) in enumerate(zip(boxes, values)):
        F.append(jnp.sum(w, axis=(1, 2, 3)))
        if d == 0:  # r × e_x = (0, r_z, −r_y)
            ty, tz = ty + lever(box, w, 2), tz - lever(box, w, 1)
        elif d == 1:  # r × e_y = (−r_z, 0, r_x)
            tx, tz = tx - lever(box, w, 2), tz + lever(box, w, 0)
        else:  # r × e_z = (r_y, −r_x, 0)
            tx, ty = tx + lever(box, w, 1), ty - lever(box, w, 0)
    return jnp.stack(F, axis=-1), jnp.stack([tx, ty, tz], axis=-1)


def share_factor(static: IbmStatic, A, dt, relax_dt=None):
    """Per-point factor s with f_i = s α_i (u_p,i − û)/Δt: 1/max(A, 1) (the cap shared in proportion
    to α_i), or with ``static.relax_dt`` > 0 the time-consistent fraction β(min(A, 1))/A. A traced
    ``relax_dt`` (a sweep member's own reference step, ``CoupledParams.ibm_relax_dt``) replaces the
    static value; the static one still selects the form.

    β = 1 − exp((Δt/Δt_ref) ln(1 − a)) uses the plain log and exp (about half the cost of
    log1p/expm1 on CPU, and this runs on every grid point of three components each step): the
    absolute error of β is a few float32 ulps of 1, which matters only where α ~ 1e-4 and the
    forcing is negligible."""
    if static.relax_dt <= 0:
        return 1.0 / jnp.maximum(A, 1.0)
    a = jnp.clip(A, 0.0, 1.0 - 1e-6)
    ref = static.relax_dt if relax_dt is None else relax_dt
    beta = jnp.where(A >= 1.0 - 1e-6, 1.0, 1.0 - jnp.exp(dt / ref * jnp.log(1.0 - a)))
    return beta / jnp.maximum(A, 1e-12)


def forcing_weight(static: IbmStatic, box: Box, u_hat_d, up, nu):
    """The per-point forcing weight that replaces α_i (module doc): α itself (Kajishima), the
    sharpened 1 − (1 − α)^m, or with ``static.adaptive_re`` > 0 the local m = 1 + (M − 1)/(1 + Re_Δ/Re_c),
    Re_Δ = |û − u_p| Δ/ν, with the ramp shifted inward by retraction · (m − 1)/(M − 1) cells."""
    al = box.alpha
    if static.sharpness == 1:
        return al
    if static.adaptive_re == 0.0:
        return 1.0 - (1.0 - al) ** static.sharpness
    if nu is None:
        raise ValueError("the adaptive IBM forcing needs the gas viscosity nu")
    M = float(static.sharpness)
    re = jnp.abs(gather(static, box, u_hat_d) - up) * (static.h / nu)
    m = 1.0 + (M - 1.0) / (1.0 + re / static.adaptive_re)
    shifted = jnp.clip(al - static.retraction * (m - 1.0) / ((M - 1.0) * static.ramp), 0.0, 1.0)
    shifted = jnp.where(al >= 1.0, 1.0, shifted)
    keep = jnp.where(shifted < 1.0, 1.0 - shifted, 1.0)
    return jnp.where(shifted < 1.0, 1.0 - jnp.exp(m * jnp.log(keep)), 1.0)


def direct_forcing(static: IbmStatic, boxes, u_hat, velocity, omega, dt, rho_f, relax_dt=None, nu=None):
    """The gas forcing field f (3, *shape) per unit mass and the particle loads (F, T), (N, 3) each.
    ``relax_dt``: see ``share_factor``; ``nu``: the gas viscosity (needed by the adaptive forcing).

    ``u_hat`` (3, *shape): predicted face velocity including the old pressure gradient. Per
    component one two-wide scatter builds A = Σ α_i and B = Σ α_i u_p,i on the grid, the gas force is
    f = s (B − A û)/Δt there, and one two-wide gather brings s and û back to the box points."""
    n = static.grid.n_cells
    f_points, f_field = [], []
    for d, box in enumerate(boxes):
        up = rigid_velocity(box, d, velocity, omega)
        box = box._replace(alpha=forcing_weight(static, box, u_hat[d], up, nu))
        idx = box.index.reshape(-1)
        AB = (
            jnp.zeros((n, 2), up.dtype)
            .at[idx]
            .add(jnp.stack([box.alpha, box.alpha * up], -1).reshape(-1, 2), mode="drop")
        )
        A, B = AB[:, 0], AB[:, 1]
        uh = u_hat[d].reshape(-1)
        s = share_factor(static, A, dt, relax_dt)
        f_field.append((s * (B - A * uh) / dt).reshape(static.grid.shape))
        back = jnp.take(jnp.stack([s, uh], -1), box.index, axis=0, mode="fill", fill_value=0)
        f_points.append(back[..., 0] * box.alpha * (up - back[..., 1]) / dt)
    F, T = moments(boxes, f_points)
    scale = -rho_f * static.grid.cell_volume
    return jnp.stack(f_field), scale * F, scale * T


def enclosed_momentum(static: IbmStatic, boxes, u, rho_f):
    """ρ_f ∫ α_i u dV and ρ_f ∫ α_i r × u dV per particle: the momentum of the fluid inside each
    particle (its rate of change is the 'internal fluid inertia' of the complete particle equations)."""
    vals = [box.alpha * gather(static, box, u[d]) for d, box in enumerate(boxes)]
    P, L = moments(boxes, vals)
    scale = rho_f * static.grid.cell_volume
    return scale * P, scale * L
