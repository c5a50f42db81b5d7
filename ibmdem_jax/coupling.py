"""The coupled IBM–DEM step: resolved gas + immersed boundary + rigid multi-sphere DEM.

Physics contract (one gas step Δt, seed eqs. 1–9 with the complete particle equations of Uhlmann
2005 / Kempe & Fröhlich 2012)::

    u*, Δt  = gas predictor (AB2 + QUICK + ν∇²u + g)                     [fluid.make_fluid_stages]
    û       = u* − Δt ∇pⁿ/ρ_f                                             (seed eq. 5)
    f       = α (u_p − û)/Δt   at the faces, α from the true shapes at the current poses
    uⁿ⁺¹    = projection of u* + Δt f                                     (seed eqs. 3–4)
    F_i     = −ρ_f Σ f_i ΔV + d/dt(ρ_f ∫ α_i u dV) − ρ_f V g              (fluid load, buoyancy)
    T_i     = −ρ_f Σ r × f_i ΔV + d/dt(ρ_f ∫ α_i r × u dV)               (0 if fluid_torque=False)
    DEM     : ``substeps`` kick–drift–kick steps of Δt/substeps with F_i, T_i held fixed, or
              (``dem_dt_cap`` > 0, multirate) one step per several gas steps (below)

Together with the DEM's m g this is m dv/dt = F_i + m g + F_c: the seed's eq. 7 is its ρ_f/ρ_p → 0
limit (the two added terms are O(ρ_f/ρ_p)). The time derivative of the enclosed momentum is a
backward difference of its values after consecutive projections (lagged one step), which keeps the
explicit scheme stable down to density ratios ~1.5 (measured: validation ``ibm-settling-*``).

``enclosed_fluid=False`` drops the enclosed-momentum term statically (the bed builder does so for
ρ_p/ρ_f > 100, where it is < 1 % of the weight); ``inlet_ramp`` > 0 raises the inlet velocity
linearly from 0 over that time (a gentle start-up instead of an impulsive one).

Multirate DEM (``dem_dt_cap`` > 0, ``substeps`` = 1): when the gas step is shorter than the DEM
needs (the bed: 20 µs gas steps against a 100 µs DEM step), the DEM does not step with every gas
step. The gas impulse ∫F dt, ∫T dt and the lag τ (gas time since the DEM's last step) accumulate;
at the start of a gas step whose Δt would take τ past the cap, the DEM first takes one step of
τ with the mean loads (∫F dt)/τ, (∫T dt)/τ — the momentum the gas gave is handed over exactly —
and the gas step then sees the poses at its own time. In between, the IBM forces towards poses
and velocities up to the cap old (v τ ≈ 0.1 mm = 0.06 Δ in the bed at d_p/Δ = 6). The DEM step
is never longer than the cap (the DEM's stability and collision resolution are those of a DEM
run at the cap); ``make_dem_flush`` brings the DEM to the gas time (the host loop does so at the
end of every chunk, so frames and checkpoints hold synchronised states).

``dem=None`` gives prescribed kinematics: bodies keep their pose and (v, ω) (a fixed or rotating
particle, the drag study); no contact model or neighbour list is compiled.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, NamedTuple, Protocol

import jax
import jax.numpy as jnp

from ._types import Array, Float
from .dem.model import DemStatic, make_dem_step
from .fluid import FluidParams, FluidState, FluidStatic, gradient_centre_to_face, make_fluid_stages
from .ibm import IbmStatic, component_boxes, direct_forcing, enclosed_momentum


class Bodies(NamedTuple):
    """Prescribed-kinematics particles (``dem=None``): pose and rigid-body velocity, held fixed."""

    position: Float[Array, "n 3"]
    orientation: Float[Array, "n 4"]
    velocity: Float[Array, "n 3"]
    angular_velocity: Float[Array, "n 3"]


@dataclasses.dataclass(frozen=True)
class CoupledStatic:
    MODEL: ClassVar[str] = "resolved"  # fluid.model of the scene (the host loop branches on it)
    fluid: FluidStatic
    ibm: IbmStatic
    dem: DemStatic | None = None
    substeps: int = 1
    enclosed_fluid: bool = True  # False: drop d/dt ∫ρ_f u dV (the seed's eq. 7; fine for ρ_p/ρ_f ≫ 1)
    inlet_ramp: float = 0.0  # s: inlet velocity × min(t / inlet_ramp, 1) (0: constant)
    dem_dt_cap: float = 0.0  # s: > 0 = multirate DEM, its steps at most this long (module doc)

    def __post_init__(self):
        if self.substeps < 1:
            raise ValueError(f"DEM substeps per gas step must be >= 1, got {self.substeps}")
        if self.dem_dt_cap < 0 or (self.dem_dt_cap > 0 and self.substeps != 1):
            raise ValueError(
                f"dem_dt_cap = {self.dem_dt_cap} must be >= 0, and > 0 only with substeps = 1 (got {self.substeps})"
            )
        if self.fluid.grid != self.ibm.grid:
            raise ValueError("the IBM and the gas solver must share one grid")


class CoupledParams(NamedTuple):
    fluid: FluidParams
    dem: Any  # DemParams, or None for prescribed kinematics
    # the IBM's time-consistent reference step as a traced value, or None for the static one: a sweep
    # over fluid.viscosity or boundary.inlet_velocity gives each member its own (sweep.build)
    ibm_relax_dt: Any = None


class CoupledState(NamedTuple):
    fluid: FluidState
    bodies: Any  # DemState or Bodies
    fluid_force: Float[Array, "n 3"]  # the load held over the DEM sub-steps (buoyancy included)
    fluid_torque: Float[Array, "n 3"]
    enclosed_p: Float[Array, "n 3"]  # ρ_f ∫ α_i u dV after the last projection
    enclosed_l: Float[Array, "n 3"]  # ρ_f ∫ α_i r × u dV
    dem_lag: Float[Array, ""]  # multirate: gas time since the DEM's last step (0 otherwise)
    impulse_f: Float[Array, "n 3"]  # multirate: ∫ F dt over those gas steps
    impulse_t: Float[Array, "n 3"]  # multirate: ∫ T dt


def init_coupled_state(static: CoupledStatic, params: CoupledParams, fluid: FluidState, bodies):
    """Coupled state with the enclosed fluid momentum of the initial fields and zero fluid loads."""
    boxes = component_boxes(static.ibm, bodies.position, bodies.orientation)
    P, L = enclosed_momentum(static.ibm, boxes, fluid.u, params.fluid.rho)
    z = jnp.zeros_like(bodies.position)
    return CoupledState(fluid, bodies, z, z, P, L, jnp.zeros((), fluid.t.dtype), z, z)


class _Substepped(Protocol):
    """A static with ``substeps`` DEM steps per gas step: CoupledStatic, meso.step.MesoStatic."""

    @property
    def substeps(self) -> int: ...


def _dem_advance(static: _Substepped, dem_step):
    """``advance(bodies, dem_params, dt, force, torque)``: ``substeps`` DEM steps of dt/substeps."""

    def advance(b, dem_params, dt, force, torque):
        dp = dem_params._replace(dt=(dt / static.substeps).astype(dem_params.dt.dtype))
        b, _ = jax.lax.scan(lambda bs, _: (dem_step(bs, dp, force, torque), None), b, None, length=static.substeps)
        return b

    return advance


def _dem_catch_up(advance, state: CoupledState, dem_params, due) -> CoupledState:
    """Multirate: where ``due``, one DEM step of the lag with the mean loads; lag and impulses reset.
    Only the DEM's part of the state goes through the branch (the gas fields would be copied)."""

    def go(part):
        b, lag, imp_f, imp_t = part
        tau = jnp.where(lag > 0, lag, 1.0)
        z = jnp.zeros_like(imp_f)
        return advance(b, dem_params, tau, imp_f / tau, imp_t / tau), jnp.zeros_like(lag), z, z

    b, lag, imp_f, imp_t = jax.lax.cond(
        due, go, lambda part: part, (state.bodies, state.dem_lag, state.impulse_f, state.impulse_t)
    )
    return state._replace(bodies=b, dem_lag=lag, impulse_f=imp_f, impulse_t=imp_t)


def make_dem_flush(static: CoupledStatic):
    """``flush(state, params) -> state``: bring a multirate DEM to the gas time (identity otherwise)."""
    if static.dem is None or static.dem_dt_cap <= 0:
        return lambda state, params: state
    advance = _dem_advance(static, make_dem_step(static.dem))
    return lambda state, params: _dem_catch_up(advance, state, params.dem, state.dem_lag > 0)


def ramped_inlet(static, state, fp: FluidParams) -> FluidParams:
    """The gas params with the inlet (and jet) velocity × min(t / static.inlet_ramp, 1) (both models)."""
    if static.inlet_ramp <= 0:
        return fp
    ramp = jnp.minimum(state.fluid.t / static.inlet_ramp, 1.0).astype(fp.inlet_velocity.dtype)
    return fp._replace(inlet_velocity=fp.inlet_velocity * ramp, jet_velocity=fp.jet_velocity * ramp)


def ibm_stage(static: CoupledStatic, u_star, p, bodies, dt, fp: FluidParams, relax_dt=None):
    """(u* + Δt f, F, T): the IBM forcing of the predicted velocity (û = u* − Δt ∇pⁿ/ρ_f, then
    Kajishima's forcing at the current poses) on the path ``static.ibm.kernels`` selects: the native
    custom call on CPU (:mod:`ibmdem_jax.ibm.native_forcing`, the same function), the pure-JAX
    reference elsewhere."""
    from .ibm import native_forcing

    ibm, fluid = static.ibm, static.fluid
    args = (u_star, p, bodies.position, bodies.orientation, bodies.velocity, bodies.angular_velocity)

    def ref():
        u_hat = u_star - dt * gradient_centre_to_face(p / fp.rho, fluid)
        boxes = component_boxes(ibm, bodies.position, bodies.orientation)
        f, F, T = direct_forcing(
            ibm, boxes, u_hat, bodies.velocity, bodies.angular_velocity, dt, fp.rho, relax_dt, fp.nu
        )
        return u_star + dt * f, F, T

    if not ibm.native:
        return ref()
    return jax.lax.platform_dependent(
        cpu=lambda: native_forcing.forced_velocity(ibm, fluid, *args, dt, fp.rho, relax_dt, fp.nu), default=ref
    )


def make_coupled_step(static: CoupledStatic):
    """Build ``step(state, params) -> state`` (pure; jit/vmap/grad-able)."""
    predict, correct = make_fluid_stages(static.fluid)
    advance = _dem_advance(static, make_dem_step(static.dem)) if static.dem is not None else None
    multirate = advance is not None and static.dem_dt_cap > 0
    volume = float(static.ibm.geometry.volume)

    def step(state: CoupledState, params: CoupledParams) -> CoupledState:
        fp = ramped_inlet(static, state, params.fluid)
        u_star, R, dt = predict(state.fluid, fp)
        if multirate:  # catch the DEM up first if this gas step would take its lag past the cap
            due = (state.dem_lag > 0) & (state.dem_lag + dt > static.dem_dt_cap * (1.0 + 1e-6))
            state = _dem_catch_up(advance, state, params.dem, due)
        b = state.bodies
        with jax.named_scope("ibm"):
            if static.enclosed_fluid:  # the boxes are needed again for the enclosed momentum
                u_hat = u_star - dt * gradient_centre_to_face(state.fluid.p / fp.rho, static.fluid)
                boxes = component_boxes(static.ibm, b.position, b.orientation)
                f, F_ibm, T_ibm = direct_forcing(
                    static.ibm, boxes, u_hat, b.velocity, b.angular_velocity, dt, fp.rho, params.ibm_relax_dt, fp.nu
                )
                u_forced = u_star + dt * f
            else:
                u_forced, F_ibm, T_ibm = ibm_stage(static, u_star, state.fluid.p, b, dt, fp, params.ibm_relax_dt)
        fluid = correct(state.fluid, u_forced, R, dt, fp)
        with jax.named_scope("ibm_loads"):
            if static.enclosed_fluid:
                P, L = enclosed_momentum(static.ibm, boxes, fluid.u, fp.rho)
                force = F_ibm + (P - state.enclosed_p) / dt
                torque = T_ibm + (L - state.enclosed_l) / dt
            else:
                P, L, force, torque = state.enclosed_p, state.enclosed_l, F_ibm, T_ibm
            force = force - fp.rho * volume * fp.gravity
            if not static.ibm.fluid_torque:
                torque = jnp.zeros_like(torque)
        lag, imp_f, imp_t = state.dem_lag, state.impulse_f, state.impulse_t
        if multirate:
            lag, imp_f, imp_t = lag + dt, imp_f + dt * force, imp_t + dt * torque
        elif advance is not None:
            b = advance(b, params.dem, dt, force, torque)
        return CoupledState(fluid, b, force, torque, P, L, lag, imp_f, imp_t)

    return step
