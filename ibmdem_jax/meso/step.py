"""The unresolved (mesoscopic, point-source) CFD-DEM step: volume-averaged gas on coarse cells,
drag closures, the same DEM.

Physics contract (Zhou et al. 2010's model B, the gas pressure acting on the gas only; ε the gas
fraction, U = ε u the superficial velocity, stored on the MAC faces)::

    ∂ε/∂t + ∇·U = 0
    ε (∂u/∂t + u·∇u) = −∇p/ρ_f + ε ν ∇²u + ε g − Σ_i K_i (u_i − v_i) δ_i / ρ_f
    particle i:  F_i = K_i (u_i − v_i) − ρ_f V_i g   (drag + buoyancy)
                 T_i = 0, or with ``rotational_drag`` the spin's drag −π μ d_v³ f (ω_i − ½ ∇×u)
                 (``rotation``: Stokes' exact torque, Dennis et al. 1980's correction)

ε from the particles' volumes (``kernel``: quadratic B-spline, volume conserved to round-off),
floored at ``drag.EPS_MIN`` where it divides; K_i from the closure (``drag``) at the particle's ε
and slip |u_i − v_i| of the step's start. One gas step Δt:

1. u = U/ε at the faces; the gas solver's AB2 predictor (QUICK advection, diffusion, gravity) on u
   gives the interstitial tendency R, and U* = U + ε Δt (AB2 R + g) — the non-conservative form
   above, ε ∇·τ for the stress (the ∇ε·τ term dropped: it lives in the cell or two at the bed's
   surface and the walls, where the drag dominates it by orders of magnitude);
2. drag, semi-implicit (so the step is not bounded by the particles' response time m/K), with the
   pressure gradient of the last step inside (an incremental pressure correction: without it the
   steady pressure gradient and drag come out 1/(1 + Δt A) too small, a splitting error that was
   half the bed's weight at 2.8 m/s): U** = (U* − Δt ∇pⁿ/ρ_f + Δt S)/(1 + Δt A) face by face, A = Σ_i K_i w_i / (ρ_f ΔV ε), S = Σ_i K_i w_i v_i /
   (ρ_f ΔV) with the kernel weights w_i of each face; the particle force uses u_i = Σ w_i U**/ε with
   the same weights, so what the gas loses Σ ρ_f ΔV (U* − U**) = Δt Σ_i K_i (u_i − v_i) exactly;
3. projection of the increment with the gas-fraction source: ∇² δφ = (∇·U** + (εⁿ − εⁿ⁻¹) /
   Δt_prev)/Δt, U^{n+1} = U** − Δt ∇δφ, p^{n+1} = pⁿ + ρ_f δφ (ε^{n−1}: the gas fraction of the previous step; a one-step lag,
   the usual explicit coupling);
4. ``substeps`` DEM steps of Δt/substeps with F_i held.

The gas step is the solver's CFL step (interstitial velocity), capped also by the particles: they
travel at most cfl × the smallest cell per step, and Δt ≤ 0.2 m/K (``PARTICLE_RESPONSE``: the drag
is held over the step on the particle side, which is explicit there). For the seed's cylinders in
a bed m/K ≈ 0.1 s, far above the gas step; for a 2 mm glass sphere in water it is 50 ms.

Approximations named: the boundary ghosts of u use the superficial boundary values (an inlet at
u_s, not u_s/ε: the first cell above the distributor); the cell is the averaging volume (2 d_p in
the seed's comparison), so nothing below it is resolved — in particular the no-slip walls act on U
through one cell (the seed's Fig. 14 point).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from .. import errors
from .._types import Array, Float
from ..coupling import CoupledParams, _dem_advance, ramped_inlet
from ..dem.model import DemState, DemStatic, make_dem_step
from ..fluid import FluidState, FluidStatic, gradient_centre_to_face, make_fluid_stages, make_poisson_solver
from ..fluid.boundaries import fixed_face_index, low_face_value, zero_fixed_faces
from ..fluid.projection import divergence_face_to_centre
from ..fluid.timestep import stability_numbers
from . import drag, rotation
from .kernel import centre_lattice, face_lattice, gather, spread, weights

MesoParams = CoupledParams
PARTICLE_RESPONSE = 0.2


@dataclasses.dataclass(frozen=True)
class MesoStatic:
    MODEL: ClassVar[str] = "unresolved"  # fluid.model of the scene (the host loop branches on it)
    fluid: FluidStatic
    dem: DemStatic
    closure: str = "gidaspow"
    substeps: int = 1
    volume: float = 0.0  # particle volume V (m³)
    d_v: float = 0.0  # equal-volume sphere diameter (m)
    psi: float = 1.0  # sphericity
    inlet_ramp: float = 0.0
    dem_dt_cap: float = 0.0  # (no multirate DEM in this model; for the host loop's checks)
    enclosed_fluid: bool = False
    rotational_drag: bool = False  # the spin's drag torque (module ``rotation``); off: no fluid torque
    inertia_per_mass_mean: float = 0.0  # mean principal moment ÷ mass (m²): the spin's relaxation over a step

    def __post_init__(self):
        if self.closure not in drag.CLOSURES:
            raise ValueError(f"closure must be one of {drag.CLOSURES}, got {self.closure!r}")
        if self.substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {self.substeps}")

    @property
    def periodic(self) -> tuple:
        return tuple(self.fluid.periodic(a) for a in range(3))


class MesoState(NamedTuple):
    fluid: FluidState  # u: superficial velocity U = ε u on the faces
    bodies: DemState
    fluid_force: Float[Array, "n 3"]  # drag + buoyancy held over the DEM sub-steps
    fluid_torque: Float[Array, "n 3"]  # zero, or the rotational drag (``rotational_drag``)
    eps: Float[Array, "nx ny nz"]  # gas fraction at the particles of the last step


def gas_fraction(static: MesoStatic, position, centre_weights=None):
    """ε at the cell centres (unclipped): 1 − Σ_i V_i w_ic / ΔV (smoothed to the averaging length d_v);
    ``centre_weights``: the particles' (idx, w) on the centre lattice, when the caller has them."""
    lat = centre_lattice(static.fluid.grid, static.periodic, static.d_v)
    idx, w = weights(lat, position) if centre_weights is None else centre_weights
    phi = spread(lat, idx, w, jnp.full(position.shape[:1], static.volume, position.dtype))
    return 1.0 - phi / static.fluid.grid.cell_volume


def face_average(eps, static: MesoStatic):
    """ε at the faces of each component (mean of the two cells; the last face: its cell)."""
    out = []
    for d in range(3):
        nxt = (
            jnp.roll(eps, -1, axis=d)
            if static.fluid.periodic(d)
            else jnp.concatenate(
                [
                    jax.lax.slice_in_dim(eps, 1, eps.shape[d], axis=d),
                    jax.lax.slice_in_dim(eps, eps.shape[d] - 1, eps.shape[d], axis=d),
                ],
                axis=d,
            )
        )
        out.append(0.5 * (eps + nxt))
    return jnp.stack(out)


def init_meso_state(static: MesoStatic, params: MesoParams, fluid: FluidState, bodies) -> MesoState:
    z = jnp.zeros_like(bodies.position)
    return MesoState(fluid, bodies, z, z, gas_fraction(static, bodies.position).astype(fluid.u.dtype))


def make_meso_step(static: MesoStatic):
    """Build ``step(state, params) -> state`` (pure; jit/vmap/grad-able); see the module doc."""
    fs = static.fluid
    predict, _ = make_fluid_stages(fs)
    solve = make_poisson_solver(fs)
    advance = _dem_advance(static, make_dem_step(static.dem))
    faces = [
        face_lattice(fs.grid, static.periodic, d, fixed_face_index(fs, d) is not None, static.d_v) for d in range(3)
    ]
    lat_c = centre_lattice(fs.grid, static.periodic, static.d_v)
    dV = fs.grid.cell_volume

    def step(state: MesoState, params: MesoParams) -> MesoState:
        fp = ramped_inlet(static, state, params.fluid)
        rho = fp.rho.astype(state.fluid.u.dtype)
        b = state.bodies
        x, v = b.position, b.velocity
        Wc = weights(lat_c, x)  # the centre lattice's weights: ε and ε at the particles
        eps_c = gas_fraction(static, x, Wc)
        eps_f = jnp.clip(face_average(eps_c, static), drag.EPS_MIN, 1.0)
        U = state.fluid.u
        u = U / eps_f
        with jax.named_scope("meso_drag_coefficients"):
            W = [weights(lat, x) for lat in faces]
            eps_p = gather(lat_c, *Wc, eps_c)
            u_old = jnp.stack([gather(faces[d], *W[d], u[d]) for d in range(3)], axis=1)
            slip = jnp.sqrt(jnp.sum((u_old - v) ** 2, axis=1))
            K = drag.coefficient(static.closure, eps_p, slip, static.d_v, static.psi, rho, fp.nu * rho, static.volume)
            # the particles bound the step too: they move at most cfl cells, and the drag held over the
            # step changes their velocity by at most ~ PARTICLE_RESPONSE of its relaxation (Δt ≤ 0.2 m/K)
            m = params.dem.density * static.volume
            h_min = min(fs.grid.spacing)
            v_max = jnp.max(jnp.sqrt(jnp.sum(v * v, axis=1)))
            cap = jnp.minimum(fp.cfl * h_min / jnp.maximum(v_max, 1e-12), PARTICLE_RESPONSE * m / jnp.max(K))
            fp = fp._replace(max_dt=jnp.minimum(fp.max_dt, cap).astype(fp.max_dt.dtype))
        with jax.named_scope("meso_predict"):
            u_star, R, dt = predict(state.fluid._replace(u=u), fp)
            U_star = zero_fixed_faces(U + eps_f * (u_star - u), fs)
        with jax.named_scope("meso_drag"):
            A = jnp.stack([spread(faces[d], *W[d], K) for d in range(3)]) / (rho * dV * eps_f)
            S = jnp.stack([spread(faces[d], *W[d], K * v[:, d]) for d in range(3)]) / (rho * dV)
            grad_p = gradient_centre_to_face(state.fluid.p / rho, fs)  # incremental: p^n in the predictor
            U2 = zero_fixed_faces((U_star - dt * grad_p + dt * S) / (1.0 + dt * A), fs)
            u_new = jnp.stack([gather(faces[d], *W[d], U2[d] / eps_f[d]) for d in range(3)], axis=1)
            force = K[:, None] * (u_new - v) - rho * static.volume * fp.gravity.astype(U.dtype)
        with jax.named_scope("meso_pressure"):
            dt_prev = jnp.where(state.fluid.step == 0, dt, state.fluid.dt_prev)
            rhs = (divergence_face_to_centre(U2, fs, fp) + (eps_c - state.eps) / dt_prev) / dt
            if fs.outlet_axis is None:
                rhs = rhs - jnp.mean(rhs)
            dphi = solve(rhs, None)
            U_new = zero_fixed_faces(U2 - dt * gradient_centre_to_face(dphi, fs), fs)
            phi = state.fluid.p / rho + dphi
        f = state.fluid
        _, _, index = stability_numbers(u, dt, fs, fp)
        err = errors.raise_flag(f.error, index > 1.0 + 1e-4, errors.Flag.CFL_EXCEEDED)
        finite = jnp.all(jnp.isfinite(U_new)) & jnp.all(jnp.isfinite(phi)) & jnp.all(jnp.isfinite(force))
        err = errors.raise_flag(err, ~finite, errors.Flag.NON_FINITE)
        first = (f.error == 0) & (err != 0)
        fluid = FluidState(
            u=U_new,
            p=rho * phi,
            rhs_prev=R,
            dt_prev=dt,
            t=f.t + dt,
            step=f.step + 1,
            error=err,
            error_step=jnp.where(first, f.step + 1, f.error_step),
        )
        if static.rotational_drag:
            u_c = rotation.centre_velocity(u, [low_face_value(u[d], d, fs, fp) for d in range(3)])
            vort = rotation.centre_vorticity(u_c, fs.grid.spacing, static.periodic)
            vort_p = jnp.stack([gather(lat_c, *Wc, vort[c]) for c in range(3)], axis=1)
            inertia = params.dem.density * static.volume * static.inertia_per_mass_mean
            torque = rotation.torque(b.angular_velocity, vort_p, fp.nu * rho, rho, static.d_v, inertia, dt).astype(
                force.dtype
            )
        else:
            torque = jnp.zeros_like(force)
        b = advance(b, params.dem, dt, force, torque)
        return MesoState(fluid, b, force, torque, eps_c)

    return step
