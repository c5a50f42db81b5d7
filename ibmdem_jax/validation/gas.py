"""Gas-solver validation cases (``ibmdem validate``): analytic and published incompressible flows.

Each case runs the real solver and compares with a reference from shared/VALIDATION.md or a closed
form: Taylor-Green decay (order of accuracy), plane-channel and square-duct Poiseuille flow, the
Ghia et al. (1982) lid-driven cavity at Re = 100, an inlet/outlet channel (mass balance, developing
boundary layers against Durst et al. 2005), hydrostatic balance with an outlet, momentum in a
periodic box, projection round-off and gradients against finite differences. The helper functions
are public so tests, benchmarks and experiments reuse the same set-ups.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from ..fluid import (
    FluidStatic,
    divergence_face_to_centre,
    init_state,
    kinetic_energy,
    make_fluid_step,
    make_params,
    make_poisson_solver,
    project,
    sample_velocity,
    simulate,
    simulate_until,
)
from ..fluid.timestep import advective_rate, viscous_rate
from ibmdem_jax.fluid.grid import Grid
from .registry import Metric, bound, case

PER = ("periodic", "periodic")

# Ghia, Ghia & Shin (1982) Table I, u on the vertical centreline (VALIDATION.md)
GHIA_Y = np.array([0.9766, 0.9531, 0.8516, 0.7344, 0.6172, 0.5000, 0.4531, 0.2813, 0.1719, 0.1016, 0.0625])
GHIA_U = {
    100: np.array(
        [0.84123, 0.68717, 0.23151, 0.00332, -0.13641, -0.20581, -0.21090, -0.15662, -0.10150, -0.06434, -0.04192]
    ),
    1000: np.array(
        [0.65928, 0.46604, 0.33304, 0.18719, 0.05702, -0.06080, -0.10648, -0.27805, -0.38289, -0.29730, -0.20196]
    ),
}


def fixed_dt_for(static, params, u, t_end, safety=1.0):
    """A fixed step that lands exactly on t_end and respects the adaptive step's limit at u."""
    inv = float(advective_rate(u, static, params)) / float(params.cfl) + float(viscous_rate(static, params)) / float(
        params.viscous_number
    )
    n = int(np.ceil(t_end * inv / safety))
    return t_end / n, n


# ------------------------------------------------------------------ Taylor-Green


def taylor_green_error(n: int, nu: float, t_end: float, cfl: float = 0.4, dtype=jnp.float32):
    """Max face-velocity error of the 2-D Taylor-Green vortex (k = 1, U = 1, box 2 pi) at t_end,
    relative to the decayed amplitude. Returns (error, steps, wall seconds)."""
    L = 2 * np.pi
    static = FluidStatic(Grid.from_extent((L, L), (n, n)), (PER, PER), fixed_dt=True)
    tg = lambda x, y, f=1.0: (-np.cos(x) * np.sin(y) * f, np.sin(x) * np.cos(y) * f)
    u0 = sample_velocity(static, tg)
    params = make_params(static, nu=nu, cfl=cfl, dtype=dtype)
    dt, steps = fixed_dt_for(static, params, jnp.asarray(u0, dtype), t_end)
    params = params._replace(dt=jnp.asarray(dt, dtype))
    state = init_state(static, u0, dtype=dtype)
    t0 = time.perf_counter()
    state = simulate(make_fluid_step(static), state, params, steps, static=static)
    jax.block_until_ready(state.u)
    wall = time.perf_counter() - t0
    decay = np.exp(-2 * nu * t_end)
    exact = sample_velocity(static, lambda x, y: tg(x, y, decay))
    return float(np.abs(np.asarray(state.u, float) - exact).max() / decay), steps, wall


def convergence_slope(ns, errors) -> float:
    return float(-np.polyfit(np.log(ns), np.log(errors), 1)[0])


@case(
    "gas-taylor-green",
    "gas",
    "Taylor-Green vortex: order of accuracy (slope 2 +/- 0.2 at Re = 2; QUICK-dominated Re = 100)",
)
def taylor_green_case():
    """At Re = U/(k nu) = 2 the error is the scheme's formal second-order part (central diffusion,
    linear interpolation, AB2): slope 2 +/- 0.2 over 32, 64, 128. At Re = 100 the third-order QUICK
    error dominates these coarse grids, so the slope lies between the formal 2 and QUICK's 3."""
    ns = (32, 64, 128)
    e_visc = [taylor_green_error(n, nu=0.5, t_end=0.5)[0] for n in ns]
    ns_adv = (16, 32, 64)
    e_adv = [taylor_green_error(n, nu=0.01, t_end=1.0)[0] for n in ns_adv]
    return {
        "slope_re2": Metric(convergence_slope(ns, e_visc), 2.0, 0.2, relative=False),
        "slope_re100": Metric(convergence_slope(ns_adv, e_adv), 2.5, 0.7, relative=False),
        "error_re100_n64": bound(e_adv[-1], 1e-4),
    }


# ------------------------------------------------------------------ Poiseuille


def channel_poiseuille(ny: int = 32, dtype=jnp.float32):
    """Body-force-driven plane channel (periodic x, walls y, H = 1, nu = 1, f = 8 so u_max = 1),
    run from rest to t = 1.2 H^2/nu. Returns (max |u - u_exact| / u_max, state, static)."""
    H, nu, f = 1.0, 1.0, 8.0
    static = FluidStatic(Grid((4, ny), (0.25, H / ny)), (PER, ("wall", "wall")))
    params = make_params(static, nu=nu, gravity=(f, 0.0), dtype=dtype)
    state = simulate_until(
        make_fluid_step(static), init_state(static, dtype=dtype), params, 1.2 * H * H / nu, static=static, chunk=500
    )
    y = static.grid.centres(1)
    exact = f / (2 * nu) * y * (H - y)
    u = np.asarray(state.u[0], float)
    return float(np.abs(u - exact[None, :]).max() / exact.max()), state, static


def duct_exact(y, z, a, b, G, nu, terms=41):
    """Fully developed rectangular-duct flow (-a<y<a, -b<z<b) driven by body force G: the classical
    Fourier-series solution (e.g. White, Viscous Fluid Flow, sec. 3-3)."""
    s = 0.0
    for i in range(1, 2 * terms, 2):
        s = (
            s
            + (-1) ** ((i - 1) // 2)
            * (1 - np.cosh(i * np.pi * z / (2 * a)) / np.cosh(i * np.pi * b / (2 * a)))
            * np.cos(i * np.pi * y / (2 * a))
            / i**3
        )
    return 16 * a * a * G / (nu * np.pi**3) * s


def duct_poiseuille(n: int = 24, dtype=jnp.float32):
    """Square duct (periodic x, no-slip y and z, side 1), body force G = 1, nu = 1, from rest to
    t = 0.7 W^2/nu. Returns (max |u - u_exact| / u_max, static)."""
    W, nu, G = 1.0, 1.0, 1.0
    static = FluidStatic(Grid((4, n, n), (0.25, W / n, W / n)), (PER, ("wall", "wall"), ("wall", "wall")))
    params = make_params(static, nu=nu, gravity=(G, 0.0, 0.0), dtype=dtype)
    state = simulate_until(
        make_fluid_step(static), init_state(static, dtype=dtype), params, 0.7 * W * W / nu, static=static, chunk=500
    )
    yc = static.grid.centres(1) - W / 2
    exact = duct_exact(yc[:, None], yc[None, :], W / 2, W / 2, G, nu)
    u = np.asarray(state.u[0, 0], float)
    return float(np.abs(u - exact).max() / exact.max()), static


@case("gas-poiseuille", "gas", "Plane channel and square duct Poiseuille flow vs analytic (0.5 %)")
def poiseuille_case():
    e_channel, _, _ = channel_poiseuille()
    e_duct, _ = duct_poiseuille()
    return {"channel_max_rel_error": bound(e_channel, 0.005), "duct_max_rel_error": bound(e_duct, 0.005)}


# ------------------------------------------------------------------ lid-driven cavity


def cavity(n: int, re: float, t_end: float, dtype=jnp.float32, chunk: int = 500):
    """2-D lid-driven cavity (unit box, lid u = 1 at the top, nu = 1/Re) run to t_end.
    Returns (state, static, u on the vertical centreline at GHIA_Y)."""
    static = FluidStatic(Grid.from_extent((1.0, 1.0), (n, n)), (("wall", "wall"), ("wall", "wall")))
    lid = np.zeros((2, 2, 2))
    lid[1, 1, 0] = 1.0
    params = make_params(static, nu=1.0 / re, wall_velocity=lid, dtype=dtype)
    state = simulate_until(
        make_fluid_step(static), init_state(static, dtype=dtype), params, t_end, static=static, chunk=chunk
    )
    return state, static, centreline_u(state, static)


def centreline_u(state, static, y=GHIA_Y):
    """u(x = 0.5, y) from the faces at x = 0.5 (n even), linear in y with the wall values 0 and 1."""
    n = static.grid.shape[0]
    u = np.asarray(state.u[0], float)[n // 2 - 1]
    yc = static.grid.centres(1)
    return np.interp(y, np.concatenate([[0.0], yc, [1.0]]), np.concatenate([[0.0], u, [1.0]]))


@case("gas-cavity-re100", "gas", "Lid-driven cavity Re = 100 at 64^2 vs Ghia et al. 1982 (0.02 U_lid)")
def cavity_re100_case():
    state, _, u = cavity(64, 100.0, 15.0)
    err = np.abs(u - GHIA_U[100])
    return {"max_abs_error_u_lid": bound(err.max(), 0.02), "mean_abs_error_u_lid": bound(err.mean(), 0.01)}


# ------------------------------------------------------------------ inlet / outlet


def inlet_channel(re: float = 50.0, ny: int = 16, length: float = 8.0, t_end: float = 20.0, dtype=jnp.float32):
    """Plane channel H = 1 with a uniform inlet (U = 1, x low), pressure outlet (x high), no-slip
    walls; Re = U H / nu. Returns (state, static, params)."""
    nx = int(round(length * ny))
    static = FluidStatic(Grid((nx, ny), (1.0 / ny, 1.0 / ny)), (("inlet", "outlet"), ("wall", "wall")))
    params = make_params(static, nu=1.0 / re, inlet_velocity=1.0, dtype=dtype)
    state = simulate_until(
        make_fluid_step(static), init_state(static, dtype=dtype), params, t_end, static=static, chunk=500
    )
    return state, static, params


def durst_development_length(re: float) -> float:
    """Durst et al. (2005, J. Fluids Eng. 127:1154) plane channel: L_99 / H = 0.631/(1+0.044 Re) + 0.0442 Re."""
    return 0.631 / (1 + 0.044 * re) + 0.0442 * re


def inlet_channel_metrics(state, static, params):
    g = static.grid
    u = np.asarray(state.u[0], float)
    hy = g.spacing[1]
    q_in = float(params.inlet_velocity) * g.extent[1]
    q_out = float(u[-1].sum() * hy)
    s = g.centres(1) / g.extent[1]
    dev = u[int(0.85 * g.shape[0])]
    profile_err = np.abs(dev - 6 * s * (1 - s)).max() / 1.5
    ny = g.shape[1]
    uc = 0.5 * (u[:, ny // 2 - 1] + u[:, ny // 2])  # centreline (mean of the middle cells)
    uc_inf = uc[int(0.85 * g.shape[0])]
    x = g.faces(0)
    k = int(np.argmax(uc >= 0.99 * uc_inf))
    x99 = np.interp(0.99 * uc_inf, uc[k - 1 : k + 1], x[k - 1 : k + 1])
    delta_star = (1.0 - u / uc[:, None]).sum(axis=1) * hy / 2  # displacement thickness per wall
    monotone = bool(np.all(np.diff(uc[: int(0.5 * g.shape[0])]) > -1e-6))
    return {
        "mass_imbalance": abs(q_out - q_in) / q_in,
        "developed_profile_error": profile_err,
        "x99_over_H": x99,
        "centreline_monotone": monotone,
        "delta_star": delta_star,
        "div_max": float(np.abs(np.asarray(divergence_face_to_centre(state.u, static, params))).max()),
    }


@case(
    "gas-inlet-outlet",
    "gas",
    "Uniform inlet into a plane channel: mass balance, developing wall layers (Durst 2005), Poiseuille exit",
)
def inlet_outlet_case():
    re = 50.0
    state, static, params = inlet_channel(re=re)
    m = inlet_channel_metrics(state, static, params)
    return {
        "mass_imbalance": bound(m["mass_imbalance"], 1e-5),
        "developed_profile_error": bound(m["developed_profile_error"], 0.01),
        "development_length_L99_over_H": Metric(m["x99_over_H"], durst_development_length(re), 0.15),
        "centreline_accelerates_monotonically": bound(0.0 if m["centreline_monotone"] else 1.0, 0.0),
    }


def hydrostatic(dtype=jnp.float32, steps: int = 200):
    """Box 0.1 x 0.1 x 0.2 m, free-slip side walls, uniform inlet 0.1 m/s at the bottom, outlet at the
    top, gravity -9.81 z, air density: exact answer u = (0, 0, U_in), p = rho g (H - z)."""
    static = FluidStatic(Grid((8, 8, 16), (0.0125,) * 3), (("slip", "slip"), ("slip", "slip"), ("inlet", "outlet")))
    params = make_params(static, nu=1.5e-5, rho=1.205, gravity=(0.0, 0.0, -9.81), inlet_velocity=0.1, dtype=dtype)
    state = simulate(make_fluid_step(static), init_state(static, dtype=dtype), params, steps, static=static)
    z = static.grid.centres(2)
    H = static.grid.extent[2]
    p_exact = 1.205 * 9.81 * (H - z)
    u = np.asarray(state.u, float)
    u_err = max(np.abs(u[0]).max(), np.abs(u[1]).max(), np.abs(u[2] - 0.1).max()) / 0.1
    p_err = np.abs(np.asarray(state.p, float) - p_exact[None, None, :]).max() / (1.205 * 9.81 * H)
    return u_err, p_err


@case("gas-hydrostatic", "gas", "Gravity with an outlet: hydrostatic pressure and uniform plug flow exact")
def hydrostatic_case():
    u_err, p_err = hydrostatic()
    return {"velocity_rel_error": bound(u_err, 1e-5), "pressure_rel_error": bound(p_err, 1e-5)}


# ------------------------------------------------------------------ conservation and round-off


def random_solenoidal(static, params, key, amplitude=1.0, dtype=jnp.float32):
    """A random divergence-free face field (projected white noise, smoothed)."""
    u = amplitude * jax.random.normal(key, (static.ndim,) + static.grid.shape, dtype)
    u, _ = project(u, jnp.asarray(1.0, dtype), static, params, make_poisson_solver(static))
    return u


def periodic_momentum(n: int = 16, steps: int = 50, dtype=jnp.float32):
    """Random solenoidal field in a 3-D periodic box at Re_cell ~ 100; returns (drift of total momentum
    relative to sum |u|, kinetic energy ratio final/initial, final state)."""
    static = FluidStatic(Grid((n, n, n), (1.0 / n,) * 3), (PER, PER, PER))
    params = make_params(static, nu=1e-3, dtype=dtype)
    u0 = random_solenoidal(static, params, jax.random.PRNGKey(0), dtype=dtype)
    u0 = u0 + jnp.asarray([0.3, -0.2, 0.1], dtype).reshape(3, 1, 1, 1)  # net momentum to conserve
    state = simulate(make_fluid_step(static), init_state(static, u0, dtype=dtype), params, steps, static=static)
    m0 = np.asarray(u0, np.float64).sum(axis=(1, 2, 3))
    m1 = np.asarray(state.u, np.float64).sum(axis=(1, 2, 3))
    scale = np.abs(np.asarray(u0, np.float64)).sum()
    ke = float(kinetic_energy(state.u, static)) / float(kinetic_energy(u0, static))
    return float(np.abs(m1 - m0).max() / scale), ke, state


@case("gas-periodic-momentum", "gas", "3-D periodic box: total momentum conserved to round-off")
def periodic_momentum_case():
    drift, ke, state = periodic_momentum()
    return {"momentum_drift_rel": bound(drift, 1e-6), "energy_not_created": bound(ke, 1.0)}


def projection_divergence(static, dtype=jnp.float32, seed=1):
    """max |div_h u| h / max|u| after one projection of a random field."""
    params = make_params(static, nu=0.0, inlet_velocity=1.0, jet_velocity=2.0, dtype=dtype)
    solve = make_poisson_solver(static)

    @jax.jit
    def run(u):
        u, _ = project(u, jnp.asarray(0.1, dtype), static, params, solve)
        div = divergence_face_to_centre(u, static, params)
        return jnp.abs(div).max() * min(static.grid.spacing) / jnp.abs(u).max()

    return float(run(jax.random.normal(jax.random.PRNGKey(seed), (static.ndim,) + static.grid.shape, dtype)))


PROJECTION_LAYOUTS = {
    "periodic": (PER, PER, PER),
    "walls": (("wall", "wall"), ("slip", "slip"), ("wall", "wall")),
    "bed": (("wall", "wall"), ("wall", "wall"), ("inlet", "outlet")),
    "channel": (PER, ("wall", "wall"), ("inlet", "outlet")),
}


@case("gas-projection", "gas", "Divergence after projection at round-off, float32 and float64, 4 layouts")
def projection_case():
    grid = Grid((12, 10, 16), (0.1, 0.12, 0.08))
    out = {}
    for name, bc in PROJECTION_LAYOUTS.items():
        for solver in ("fast", "cg"):
            st = FluidStatic(grid, bc, pressure_solver=solver, cg_tol=1e-7 if solver == "cg" else 1e-6)
            tag = f"{name}_{solver}"
            out[f"div_f32_{tag}"] = bound(projection_divergence(st, jnp.float32), 2e-5 if solver == "fast" else 1e-4)
        with jax.enable_x64(True):
            st = FluidStatic(grid, bc)
            out[f"div_f64_{name}_fast"] = bound(projection_divergence(st, jnp.float64), 1e-12)
    return out


# ------------------------------------------------------------------ gradients


def ke_after_steps(static, steps, u0):
    step = make_fluid_step(static)

    def ke(params):
        state = jax.lax.fori_loop(0, steps, lambda i, s: step(s, params), init_state(static, u0))
        return kinetic_energy(state.u, static)

    return jax.jit(ke)


def gradient_checks(steps: int = 10):
    """d KE / d nu (periodic Taylor-Green) and d KE / d U_in (inlet channel) after ``steps`` steps,
    autodiff vs central finite differences, float64. Returns {name: (grad, fd)}."""
    out = {}
    with jax.enable_x64(True):
        st = FluidStatic(Grid.from_extent((2 * np.pi,) * 2, (16, 16)), (PER, PER), fixed_dt=True)
        u0 = jnp.asarray(
            sample_velocity(st, lambda x, y: (-np.cos(x) * np.sin(y) + 0.3 * np.sin(2 * y), np.sin(x) * np.cos(y)))
        )
        f = ke_after_steps(st, steps, u0)
        p = make_params(st, nu=0.05, dt=0.02)
        g = jax.grad(f)(p).nu
        eps = 1e-5
        fd = (f(p._replace(nu=p.nu + eps)) - f(p._replace(nu=p.nu - eps))) / (2 * eps)
        out["dke_dnu"] = (float(g), float(fd))

        st = FluidStatic(Grid((24, 8), (1 / 8, 1 / 8)), (("inlet", "outlet"), ("wall", "wall")), fixed_dt=True)
        f = ke_after_steps(st, steps, jnp.zeros((2, 24, 8)))
        p = make_params(st, nu=0.02, inlet_velocity=1.0, dt=0.02)
        g = jax.grad(f)(p)
        eps = 1e-5
        fd_u = (
            f(p._replace(inlet_velocity=p.inlet_velocity + eps)) - f(p._replace(inlet_velocity=p.inlet_velocity - eps))
        ) / (2 * eps)
        fd_nu = (f(p._replace(nu=p.nu + eps)) - f(p._replace(nu=p.nu - eps))) / (2 * eps)
        out["dke_dinlet"] = (float(g.inlet_velocity), float(fd_u))
        out["dke_dnu_channel"] = (float(g.nu), float(fd_nu))
    return out


@case("gas-gradients", "gas", "jax.grad of kinetic energy after N steps vs central differences (x64)")
def gradients_case():
    return {name: Metric(g, fd, 1e-5) for name, (g, fd) in gradient_checks().items()}
