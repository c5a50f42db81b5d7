"""Linear spring–dashpot contact with a tangential spring that keeps its history (seed eqs. 10–15).

For one contacting sphere pair (or sphere–wall pair) with overlap δ > 0, unit normal n pointing from
sphere *i* to its partner, and velocity of *i* relative to the partner at the contact point v:

    f_n = -(k_n δ + η_n v_n) n,                      v_n = v·n  (> 0 approaching)
    ξ  ← rot(ξ) + v_t Δt,  f_t = -k_t ξ - η_t v_t,   v_t = v - v_n n
    |f_t| ≤ μ max(k_n δ + η_n v_n, 0)  (Coulomb, eq. 12; the spring is reset to the cap)
    η = 2 γ sqrt(m* k / n_c),  γ = a / sqrt(1 + a²),  a = -ln(e)/π               (eqs. 13–15)

``rot`` turns the stored tangential displacement into the current tangent plane keeping its length.
m* is the effective mass of the two *bodies* (the body mass for a wall). ``n_c`` is the number of
sphere pairs of the same two bodies in contact at this step ("shared damping"): n_c springs in
parallel have stiffness n_c k, so dividing η by sqrt(n_c) keeps the damping ratio at γ and the
restitution of a flat face-to-face impact at e, as for a single contact. With ``shared=False``
every sphere pair gets the full η (the literal per-sphere model).

Without tension clipping, the normal force may turn slightly attractive just before separation and
the restitution measured at δ = 0 is exactly e (VALIDATION.md); with ``clip_tension`` the force is
max(·, 0) and e rises as in the table there. Friction never acts under tension.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from .._types import Array, Float
from .vec3 import V3


class ContactCoefficients(NamedTuple):
    k_n: Float[Array, ""]
    k_t: Float[Array, ""]
    gamma: Float[Array, ""]  # damping ratio from the restitution coefficient
    mu: Float[Array, ""]


def damping_ratio(restitution):
    """γ(e) = a/sqrt(1+a²), a = -ln(e)/π; e = 1 gives 0, e → 0 gives → 1 (critical)."""
    e = jnp.clip(restitution, 1e-12, 1.0)
    a = -jnp.log(e) / jnp.pi
    return a / jnp.sqrt(1.0 + a * a)


def _rotate_into_plane(xi: V3, n: V3) -> V3:
    """Project ξ onto the plane ⟂ n and restore its length (the plane turned since last step)."""
    old = xi.norm()
    proj = xi - n * xi.dot(n)
    new = proj.norm()
    return proj * jnp.where(new > 0, old / jnp.where(new > 0, new, 1.0), 0.0)


def spring_dashpot(
    overlap,
    normal: V3,
    v_rel: V3,
    v_disp: V3,
    shear: V3,
    m_eff,
    n_share,
    valid,
    coef: ContactCoefficients,
    dt,
    clip_tension: bool = False,
):
    """Force on sphere *i* of each pair and the updated tangential spring ξ (both :class:`V3`).

    ``v_rel`` is the relative contact velocity at the force's time level (used by the dashpots and
    the sliding direction); ``v_disp`` the mid-step velocity that increments the tangential spring,
    so that ξ(t+Δt) = ξ(t) + v_t(t+Δt/2) Δt is second-order accurate. Pairs out of contact return
    zero spring force and a zeroed spring (the history of a pair ends when the spheres separate).

    The normal dashpot jumps to η v_n when a contact starts (and drops from it when it ends). A
    force evaluated at t_{n+1} acts over the kick window [t_{n+1} − Δt/2, t_{n+1} + Δt/2]; the
    dashpot is weighted by the fraction of that window spent in contact, estimated from
    δ/|v_n| (φ = clip(δ/(|v_n| Δt) + 1/2, 0, 1), so also just before a contact and just after it).
    This removes the O(Δt), phase-dependent error of the impulse at contact start and end, and
    makes the force continuous in time (smoother gradients). Resting contacts have φ = 1.
    """
    v_n = v_rel.dot(normal)
    v_t = v_rel - normal * v_n
    share = jnp.maximum(n_share, 1.0)
    eta_n = 2.0 * coef.gamma * jnp.sqrt(m_eff * coef.k_n / share)
    eta_t = 2.0 * coef.gamma * jnp.sqrt(m_eff * coef.k_t / share)
    active = valid & (overlap > 0)
    window = jnp.abs(v_n) * dt
    moving = window > 1e-12  # where-guarded division: finite gradients at v_n = 0 or dt = 0
    phi = jnp.where(
        moving, jnp.clip(overlap / jnp.where(moving, window, 1.0) + 0.5, 0.0, 1.0), (overlap > 0).astype(overlap.dtype)
    )
    near = valid & (phi > 0)
    fn_mag = coef.k_n * jnp.maximum(overlap, 0.0) + phi * eta_n * v_n
    fn_pos = jnp.maximum(fn_mag, 0.0)
    if clip_tension:
        fn_mag = fn_pos
    f_n = normal * (-fn_mag)

    v_disp_t = v_disp - normal * v_disp.dot(normal)
    xi = _rotate_into_plane(shear, normal) + v_disp_t * dt
    f_t = xi * (-coef.k_t) - v_t * eta_t
    ft_mag = f_t.norm()
    cap = coef.mu * fn_pos
    slip = ft_mag > cap
    f_t = f_t * jnp.where(slip, cap / jnp.where(slip, ft_mag, 1.0), 1.0)
    xi = V3.where(slip, (f_t + v_t * eta_t) * (-1.0 / coef.k_t), xi)
    # within the kick window of a contact's start/end (no overlap, φ > 0): the weighted dashpots,
    # friction capped as usual, no spring
    f_t_near = v_t * (-phi * eta_t)
    ftn = f_t_near.norm()
    f_t_near = f_t_near * jnp.where(ftn > cap, cap / jnp.where(ftn > cap, ftn, 1.0), 1.0)
    return (V3.where(active, f_n + f_t, V3.where(near, f_n + f_t_near, 0.0)), V3.where(active, xi, 0.0))
