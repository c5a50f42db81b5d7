"""Time-step control: advective and viscous stability limits of the explicit AB2 predictor.

Physics contract: with the advective rate A = max over cells of sum_a |u_a| / h_a (|u_a| the larger
of the cell's two a-faces; the local, frozen-coefficient form of the von Neumann bound, docs/gas.md),
floored at sum_a U_b / h_a with U_b the largest boundary speed (so a fluid at rest beside a moving
lid gets a finite step), and the viscous
rate V = nu sum_a 1/h_a^2, the adaptive step is ``dt = min(1 / (A / cfl + V / viscous_number),
max_dt)``. AB2 + QUICK + central diffusion is stable (von Neumann, docs/gas.md) when the stability
index ``S = dt (A / CFL_LIMIT + V / VISCOUS_LIMIT) <= 1`` with CFL_LIMIT = 0.5, VISCOUS_LIMIT =
0.25: the two limits do NOT hold separately (at viscous number 0.2 the advective limit is only
0.2), so they are combined linearly. A fixed step with S > 1 (or cfl / viscous_number above their
limits) is refused on the host before a run; a flow that accelerates past S = 1 is flagged.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._types import Array
from ..errors import SimulationError
from .boundaries import inlet_profile
from .containers import CFL_LIMIT, VISCOUS_LIMIT, FluidParams, FluidStatic


def boundary_speed(static: FluidStatic, params: FluidParams, dtype):
    """Largest speed imposed by a boundary (inlet profile, moving wall)."""
    s = jnp.max(jnp.abs(params.wall_velocity)).astype(dtype)
    if static.inlet_axis is not None:
        s = jnp.maximum(s, jnp.max(jnp.abs(inlet_profile(static, params, dtype))))
    return s


def advective_rate(u, static: FluidStatic, params: FluidParams):
    """max over cells of sum_a |u_a| / h_a (1/s), |u_a| the larger of the cell's low and high a-face
    (the low face of the first cell is taken from the opposite end: harmless, conservative), floored
    at sum_a U_b / h_a, U_b the boundary speed. (Until 2026-12-14 the sum of the per-axis maxima,
    which for jets of different directions in different cells is 1.3-1.6x larger: a smaller step.)"""
    ub = boundary_speed(static, params, u.dtype)
    local: float | Array = 0.0
    for a in range(static.ndim):
        ua = jnp.abs(u[a])
        local = local + jnp.maximum(ua, jnp.roll(ua, 1, axis=a)) / static.grid.spacing[a]
    floor = ub * sum(1.0 / h for h in static.grid.spacing)
    return jnp.maximum(jnp.max(local), floor)


def viscous_rate(static: FluidStatic, params: FluidParams):
    """nu sum_a 1/h_a^2 (1/s)."""
    return params.nu * sum(1.0 / h**2 for h in static.grid.spacing)


def time_step(u, static: FluidStatic, params: FluidParams):
    """The step used by the solver: ``params.dt`` if ``static.fixed_dt``, else the CFL-limited one."""
    if static.fixed_dt:
        return params.dt.astype(u.dtype)
    tiny = jnp.finfo(u.dtype).tiny
    inv = advective_rate(u, static, params) / params.cfl + viscous_rate(static, params) / params.viscous_number
    return jnp.minimum(1.0 / jnp.maximum(inv, tiny), params.max_dt).astype(u.dtype)


def stability_numbers(u, dt, static: FluidStatic, params: FluidParams):
    """(CFL, viscous number, stability index S) of step dt on field u; stable when S <= 1."""
    cfl = dt * advective_rate(u, static, params)
    visc = dt * viscous_rate(static, params)
    return cfl, visc, cfl / CFL_LIMIT + visc / VISCOUS_LIMIT


def stable_dt_limit(u, static: FluidStatic, params: FluidParams) -> float:
    """Largest stable step (S = 1) for field u (host-side, float)."""
    inv = float(advective_rate(u, static, params)) / CFL_LIMIT + float(viscous_rate(static, params)) / VISCOUS_LIMIT
    return 1.0 / max(inv, 1e-300)


def check_time_step(static: FluidStatic, params: FluidParams, u) -> None:
    """Host-side check before a run: raise ``SimulationError`` for an unstable step setting."""
    if static.fixed_dt:
        dt = float(params.dt)
        if not dt > 0.0:
            raise SimulationError(f"fixed time step dt = {dt:g} s must be positive")
        cfl, visc, index = (float(x) for x in stability_numbers(u, params.dt, static, params))
        if index > 1.0:
            raise SimulationError(
                f"fixed time step dt = {dt:.4g} s is above the stable limit "
                f"{stable_dt_limit(u, static, params):.4g} s of AB2 + QUICK: CFL = {cfl:.3g}, "
                f"viscous number = {visc:.3g}, stability index CFL/{CFL_LIMIT} + "
                f"visc/{VISCOUS_LIMIT} = {index:.3g} > 1"
            )
    else:
        cfl, visc = float(params.cfl), float(params.viscous_number)
        if not (0.0 < cfl <= CFL_LIMIT and 0.0 < visc <= VISCOUS_LIMIT):
            raise SimulationError(
                f"params.cfl = {cfl:g} must be in (0, {CFL_LIMIT}] and "
                f"params.viscous_number = {visc:g} in (0, {VISCOUS_LIMIT}]"
            )
    if not np.isfinite(float(params.nu)) or float(params.nu) < 0:
        raise SimulationError(f"viscosity nu = {float(params.nu):g} must be finite and >= 0")
