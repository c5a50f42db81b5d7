"""The gas step: explicit AB2 predictor (QUICK advection + central diffusion + body force) and an
exact pressure projection.

Physics contract (incompressible Navier-Stokes, seed eqs. 3-5, fractional step)::

    u* = u^n + dt [ (1 + w) R(u^n) - w R(u^{n-1}) ] + dt (g + f),   w = dt / (2 dt_prev), R = -div(u u) + nu lap u
    lap_h phi = div_h u* / dt,    u^{n+1} = u* - dt grad_h phi,    p^{n+1} = rho phi

with w = 0 on the first step (forward Euler start). Because R excludes the pressure and u^n is
divergence-free, this is exactly AB2 applied to the projected ODE du/dt = P R(u): second order in
time for velocity, the pressure is first order in time. ``f`` is the hook for an external volume
force (IBM): either pass ``force`` (ndim, *shape) to ``step``, or use ``make_fluid_stages`` and
modify u* between ``predict`` and ``correct`` (Kajishima's direct forcing f = alpha (u_p - u*)/dt).

Builders return pure, jittable, vmappable functions; host-side helpers (``simulate``,
``check_state``) run jitted ``lax.scan`` chunks and raise ``SimulationError`` between them.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import Flag, SimulationError, describe, raise_flag
from .advection import advection_face
from .boundaries import apply_outlet_sponge, pad_velocity, zero_fixed_faces
from .containers import FluidParams, FluidState, FluidStatic
from .diffusion import diffusion_face
from .pressure import make_poisson_solver
from .projection import project
from .timestep import check_time_step, stability_numbers, time_step


def _padded(u, d, static, params):
    return [pad_velocity(u[d], d, a, static, params, g=2) for a in range(static.ndim)]


def advection_tendency(u, static: FluidStatic, params: FluidParams):
    """-div(u u) at every face, (ndim, *shape)."""
    return jnp.stack([advection_face(u, d, _padded(u, d, static, params), static, params) for d in range(static.ndim)])


def diffusion_tendency(u, static: FluidStatic, params: FluidParams):
    """nu lap u at every face, (ndim, *shape)."""
    return jnp.stack([diffusion_face(u, d, _padded(u, d, static, params), static, params) for d in range(static.ndim)])


def body_force(u, static: FluidStatic, params: FluidParams):
    """Gravity as a per-component acceleration broadcast to the faces."""
    g = params.gravity.astype(u.dtype).reshape((static.ndim,) + (1,) * static.ndim)
    return jnp.broadcast_to(g, u.shape)


def make_fluid_stages(static: FluidStatic):
    """``predict(state, params, force=None) -> (u_star, R, dt)`` and
    ``correct(state, u_star, R, dt, params) -> state``: the step split where the IBM forces."""
    solve = make_poisson_solver(static)
    advect = jax.named_call(advection_tendency, name="advect")
    diffuse = jax.named_call(diffusion_tendency, name="diffuse")
    pressure = jax.named_call(project, name="pressure")

    def predict(state: FluidState, params: FluidParams, force=None):
        u = state.u
        dt = time_step(u, static, params)
        R = zero_fixed_faces(advect(u, static, params) + diffuse(u, static, params), static)
        w = jnp.where(state.step == 0, 0.0, dt / (2.0 * state.dt_prev)).astype(u.dtype)
        accel = body_force(u, static, params)
        if force is not None:
            accel = accel + force
        u_star = u + dt * ((1.0 + w) * R - w * state.rhs_prev) + dt * accel
        if static.outlet_sponge > 0:
            u_star = apply_outlet_sponge(u_star, dt, static)
        return zero_fixed_faces(u_star, static), R, dt

    def correct(state: FluidState, u_star, R, dt, params: FluidParams) -> FluidState:
        rho = params.rho.astype(u_star.dtype)
        u, phi = pressure(u_star, dt, static, params, solve, state.p / rho)
        _, _, index = stability_numbers(state.u, dt, static, params)
        err = raise_flag(state.error, index > 1.0 + 1e-4, Flag.CFL_EXCEEDED)
        finite = jnp.all(jnp.isfinite(u)) & jnp.all(jnp.isfinite(phi)) & jnp.isfinite(dt)
        err = raise_flag(err, ~finite, Flag.NON_FINITE)
        first_error = (state.error == 0) & (err != 0)
        return FluidState(
            u=u,
            p=rho * phi,
            rhs_prev=R,
            dt_prev=dt,
            t=state.t + dt,
            step=state.step + 1,
            error=err,
            error_step=jnp.where(first_error, state.step + 1, state.error_step),
        )

    return predict, correct


def make_fluid_step(static: FluidStatic):
    """Build ``step(state, params, force=None) -> state`` (pure, jittable, vmappable).

    ``force``: optional external volume force per unit mass at the faces, (ndim, *shape), e.g. the
    IBM forcing; it is applied once per step after the AB2 extrapolation.
    """
    predict, correct = make_fluid_stages(static)

    def step(state: FluidState, params: FluidParams, force=None) -> FluidState:
        u_star, R, dt = predict(state, params, force)
        return correct(state, u_star, R, dt, params)

    return step


def init_state(static: FluidStatic, u=None, p=None, dtype=None) -> FluidState:
    """A state at rest (or with face velocity ``u``, (ndim, *shape)), t = 0, no errors."""
    dtype = dtype or (jnp.asarray(u).dtype if u is not None else jnp.zeros(()).dtype)
    shape = (static.ndim,) + static.grid.shape
    u = jnp.zeros(shape, dtype) if u is None else jnp.asarray(u, dtype)
    if u.shape != shape:
        raise ValueError(f"initial velocity has shape {u.shape}, expected {shape}")
    p = jnp.zeros(static.grid.shape, dtype) if p is None else jnp.asarray(p, dtype)
    z = jnp.zeros((), dtype)
    i = jnp.zeros((), jnp.int32)
    return FluidState(
        u=zero_fixed_faces(u, static),
        p=p,
        rhs_prev=jnp.zeros(shape, dtype),
        dt_prev=jnp.ones((), dtype),
        t=z,
        step=i,
        error=i,
        error_step=i - 1,
    )


def sample_velocity(static: FluidStatic, fn, dtype=None) -> np.ndarray:
    """Face velocities from ``fn(*coords) -> tuple of components`` sampled at each component's faces."""
    comps = []
    for d in range(static.ndim):
        coords = static.grid.mesh(component=d)
        val = np.asarray(fn(*coords)[d], float)
        comps.append(np.broadcast_to(val, static.grid.shape))
    out = np.stack(comps)
    return out if dtype is None else out.astype(dtype)


def kinetic_energy(u, static: FluidStatic, rho=1.0):
    """0.5 rho sum_faces u^2 dV (J, or J/(kg/m^3) with rho = 1)."""
    return 0.5 * rho * jnp.sum(u * u) * static.grid.cell_volume


def check_state(state: FluidState) -> None:
    """Host-side: raise ``SimulationError`` naming the step and the cause if a flag is set."""
    err = np.asarray(state.error)
    if not np.any(err):
        return
    idx = np.unravel_index(int(np.argmax(err != 0)), err.shape) if err.ndim else ()
    bits = int(err[idx])
    step = int(np.asarray(state.error_step)[idx])
    where = f" (batch member {tuple(int(i) for i in idx)})" if err.ndim else ""
    raise SimulationError(f"gas solver stopped at step {step}{where}: " + "; ".join(describe(bits)))


@functools.lru_cache(maxsize=64)
def _chunk_runner(step, length: int):
    def run(state, params):
        return jax.lax.scan(lambda s, _: (step(s, params), None), state, None, length=length)[0]

    return jax.jit(run)


def simulate(
    step, state: FluidState, params: FluidParams, n_steps: int, *, static=None, chunk: int = 500, callback=None
) -> FluidState:
    """Host loop: ``n_steps`` steps in jitted ``lax.scan`` chunks, error check after each chunk.

    With ``static`` the time-step settings are checked first (a fixed dt above the stable limit is
    refused before running). ``callback(state)`` runs on the host between chunks.
    """
    if static is not None:
        check_time_step(static, params, state.u)
    done = 0
    while done < n_steps:
        m = min(chunk, n_steps - done)
        state = _chunk_runner(step, m)(state, params)
        check_state(state)
        if callback is not None:
            callback(state)
        done += m
    return state


def simulate_until(
    step, state: FluidState, params: FluidParams, t_end: float, *, static=None, chunk: int = 200, max_steps: int = 10**7
) -> FluidState:
    """Run chunks until t >= t_end (the last chunk may overshoot by < chunk steps; see ``t``)."""
    if static is not None:
        check_time_step(static, params, state.u)
    while float(state.t) < t_end and int(state.step) < max_steps:
        state = _chunk_runner(step, chunk)(state, params)
        check_state(state)
    return state
