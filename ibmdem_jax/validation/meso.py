"""Validation of the unresolved (point-source) model (``ibmdem validate meso-*``): the kernel's
volume conservation, momentum conservation of the drag exchange, a packed bed against Ergun, a
settling particle against its closure's force balance, and the fluidized H0 = 50 mm bed's
pressure balance. References: analytic, or the closure itself (docs/meso.md)."""

from __future__ import annotations

import tempfile
from typing import TYPE_CHECKING, cast

import jax
import jax.numpy as jnp
import numpy as np

from ibmdem_jax.report import analysis
from ibmdem_jax.scene import build as scenes
from .registry import Metric, bound, case

if TYPE_CHECKING:
    from ibmdem_jax.scene.coupled import Coupled

AIR = {"density": 1.205, "viscosity": 1.81e-5}


def _lattice_bed(nx=4, ny=4, nz=16, d=0.01, rho_p=2500.0, u_s=1.0, height=0.3, closure="gidaspow", end=0.3):
    """A simple cubic packing of spheres (touching, ε = 1 − π/6) resting on the floor of a box
    periodic in x and y, air through it from below."""
    pos = [[(i + 0.5) * d, (j + 0.5) * d, (k + 0.5) * d] for k in range(nz) for j in range(ny) for i in range(nx)]
    return {
        "domain": {"size": [nx * d, ny * d, height], "periodic": ["x", "y"]},
        "particles": {"shape": "sphere", "diameter": d, "density": rho_p, "fill": "list", "positions": pos},
        "contact": {"k_n": 2e4, "k_t": 6.4e3},
        "time": {"end": end},
        "fluid": {"model": "unresolved", "closure": closure, **AIR},
        "boundary": {"inlet_velocity": u_s, "ramp_time": 0.02},
        "output": {"interval": 0.01, "pressure_tap_height": height * 0.9},
    }


def _run(raw, t_end=None):
    from ibmdem_jax.run.coupled import run

    sc = scenes.build(raw)
    c = sc.coupled
    state, summary = run(
        c.static,
        c.params,
        c.state,
        t_end or raw["time"]["end"],
        output_interval=raw["output"]["interval"],
        progress=False,
    )
    return sc, state, summary


def packed_bed_gradients(velocities, closure: str = "gidaspow", end: float = 0.6) -> list[dict]:
    """Interior −dp/dz of the lattice packed bed (16 layers, H = 160 mm = 8 cells: the layer-mean
    pressure's slope over the cell centres in [0.2 H, 0.8 H], gas head removed) and Ergun's at those
    cells' mean gas fraction; also the whole bed's Δp (bottom cell to the freeboard) against Ergun
    over H at the packing's ε = 1 − π/6, which the kernel's smoothing at the bed's surface and the
    folding at the distributor lower (docs/meso.md). One entry per superficial velocity; the
    velocities run as one vmapped sweep of ``boundary.inlet_velocity`` (one compile, one batch)."""
    from ..meso.step import gas_fraction
    from ibmdem_jax.run import sweep

    raw = _lattice_bed(closure=closure, end=end)
    batch, final, _ = sweep.run_batch(raw, {"boundary.inlet_velocity": [float(u) for u in velocities], "mode": "zip"})
    sc = batch.scene
    st = sc.coupled.static
    g = st.fluid.grid
    z = (np.arange(g.shape[2]) + 0.5) * g.spacing[2]
    H = 16 * 0.01
    inside = (z >= 0.2 * H) & (z <= 0.8 * H)
    top = int(np.argmax(z > H + g.spacing[2]))
    x0 = np.asarray(sc.state.position)
    out = []
    for b, u_s in enumerate(velocities):
        state = jax.tree_util.tree_map(lambda a: a[b], final)
        p = np.asarray(state.fluid.p, np.float64).mean(axis=(0, 1))
        eps = np.asarray(gas_fraction(st, state.bodies.position), np.float64).mean(axis=(0, 1))
        e_in = float(eps[inside].mean())
        # model B: the gas carries ε of its own weight (the particles' buoyancy the rest)
        slope = -np.polyfit(z[inside], p[inside], 1)[0] - e_in * AIR["density"] * 9.81
        ref = float(analysis.ergun_gradient(u_s, e_in, 0.01, 1.0, AIR["density"], AIR["viscosity"]))
        moved = float(np.max(np.abs(np.asarray(state.bodies.position) - x0)))
        dp = float(p[0] - p[top] - AIR["density"] * 9.81 * np.sum(eps[:top]) * g.spacing[2])
        ergun_bed = float(analysis.ergun_gradient(u_s, 1 - np.pi / 6, 0.01, 1.0, AIR["density"], AIR["viscosity"])) * H
        out.append(
            {"gradient": float(slope), "ergun": ref, "eps": e_in, "moved": moved, "dp_bed": dp, "ergun_bed": ergun_bed}
        )
    return out


@case(
    "meso-volume",
    "meso",
    "Unresolved model: Σ (1 − ε) ΔV = Σ V_p to round-off for 300 random spheres "
    "and cylinders, walls and periodic faces included; ε is smooth (finite gradient) in the positions",
)
def _volume():
    from ..meso.step import MesoStatic, gas_fraction

    out = {}
    for shape, periodic in (("sphere", []), ("cylinder", ["x"])):
        raw = {
            "domain": {"size": [0.15, 0.02, 0.3], "periodic": periodic},
            "particles": {"shape": shape, "diameter": 0.01, "density": 900.0, "count": 4},
            "time": {"end": 0.1},
            "fluid": {"model": "unresolved"},
        }
        sc = scenes.build(raw)
        st: MesoStatic = sc.coupled.static
        rng = np.random.default_rng(1)
        x = rng.uniform([0, 0, 0], [0.15, 0.02, 0.3], (300, 3)).astype(np.float32)
        eps = np.asarray(gas_fraction(st, jnp.asarray(x)), np.float64)
        total = float(((1 - eps) * st.fluid.grid.cell_volume).sum())
        out[f"volume_error_{shape}"] = bound(abs(total / (300 * st.volume) - 1.0), 1e-5)
        grad = jax.grad(lambda x: jnp.sum(gas_fraction(st, x) ** 2))(jnp.asarray(x))
        out[f"gradient_finite_{shape}"] = bound(float(~np.all(np.isfinite(np.asarray(grad)))), 0.0)
    return out


@case(
    "meso-momentum",
    "meso",
    "Unresolved model: gas + particle momentum conserved by the drag exchange "
    "(fully periodic box, no gravity, 40 spheres thrown through still air, float64): in one step the gas "
    "gains exactly the impulse the particles are handed (1e-12 of their momentum: round-off); gas + particles "
    "over 100 steps within 1e-4 (the non-conservative advection form, the DEM's half-sub-step lag)",
)
def _momentum():
    raw = {
        "domain": {"size": [0.08, 0.08, 0.16], "periodic": ["x", "y", "z"], "gravity": [0.0, 0.0, 0.0]},
        "particles": {
            "shape": "sphere",
            "diameter": 0.004,
            "density": 500.0,
            "count": 40,
            "spacing": 0.02,
            "velocity_jitter": 1.0,
            "seed": 2,
        },
        "contact": {"k_n": 100.0},
        "time": {"end": 0.05},
        "fluid": {"model": "unresolved", "cell_size": 0.01, **AIR},
        "output": {"interval": 0.05},
    }
    from ..meso.step import make_meso_step

    prev = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)  # round-off of float64: the exchange is exact algebra
    try:
        return _momentum_x64(raw, make_meso_step)
    finally:
        jax.config.update("jax_enable_x64", prev)


def _momentum_x64(raw, make_meso_step):
    sc = scenes.build(raw)
    c = sc.coupled
    step = make_meso_step(c.static)
    run = jax.jit(lambda s: jax.lax.fori_loop(0, 100, lambda _, s: step(s, c.params), s))
    m = 500.0 * np.pi / 6 * 0.004**3
    dV = c.static.fluid.grid.cell_volume

    def total(s):
        gas = AIR["density"] * dV * np.asarray(s.fluid.u, np.float64).sum(axis=(1, 2, 3))
        return gas + m * np.asarray(s.bodies.velocity, np.float64).sum(axis=0)

    s1 = run(c.state)
    p0 = m * np.abs(np.asarray(c.state.bodies.velocity, np.float64)).sum()
    one = jax.jit(step)(c.state, c.params)
    # the exchange: what the gas gained against the impulse the particles were handed (dt F_i; the
    # DEM's kick-drift-kick applies it with a half-sub-step lag, which telescopes over steps)
    gas = AIR["density"] * dV * np.asarray(one.fluid.u, np.float64).sum(axis=(1, 2, 3))
    handed = float(one.fluid.dt_prev) * np.asarray(one.fluid_force, np.float64).sum(axis=0)
    exchange = float(np.abs(gas + handed).max() / p0)
    drift = float(np.abs(total(s1) - total(c.state)).max() / p0)
    slowed = float(np.abs(np.asarray(s1.bodies.velocity)).sum() / np.abs(np.asarray(c.state.bodies.velocity)).sum())
    return {
        "one_step_exchange": bound(exchange, 1e-12),
        "momentum_drift_100_steps": bound(drift, 1e-4),
        "particles_slowed_by_drag": bound(slowed, 0.999),
    }


@case(
    "meso-ergun",
    "meso",
    "Unresolved model, Gidaspow closure: a simple cubic packed bed of 10 mm spheres "
    "(periodic in x, y; 16 layers, 256 spheres) at u_s = 0.1, 0.5, 1.0, 1.5 m/s: interior −dp/dz against Ergun at the "
    "cells' gas fraction, 3 % (the four velocities as one batch, 0.6 s: the gas step of the 1 m/s scene for all)",
)
def _ergun():
    """Gidaspow is Ergun below ε = 0.8, so the only errors are the discrete gradient and ε's
    variation between cells. The steady state is reached slowly at low velocity: at 0.1 m/s the
    interior gradient is −12 % at 0.3 s, −1.0 % at 0.6 s, −0.03 % at 0.9 s with 0.63 ms gas steps
    (the pressure's incremental correction relaxes at the rate of the drag, which is weakest there),
    and sooner with larger steps (−2 % at 0.3 s with 6 ms); 1.5 m/s is within 0.03 % by 0.6 s."""
    out = {}
    velocities = (0.1, 0.5, 1.0, 1.5)
    for u, r in zip(velocities, packed_bed_gradients(velocities, end=0.6)):
        out[f"gradient_over_ergun_u{u:g}"] = Metric(r["gradient"], r["ergun"], 0.03)
        out[f"bed_stays_packed_u{u:g}"] = bound(r["moved"], 0.5e-3)
    return out


def closure_slip(closure, eps, d, psi, rho, mu, volume, weight):
    """The slip s with K(ε, s) s = weight (bisection on the closure; the terminal slip)."""
    from ..meso import drag

    lo, hi = 1e-6, 100.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        f = float(drag.coefficient(closure, jnp.asarray(eps), jnp.asarray(mid), d, psi, rho, mu, volume)) * mid
        lo, hi = (mid, hi) if f < weight else (lo, mid)
    return 0.5 * (lo + hi)


@case(
    "meso-settling",
    "meso",
    "Unresolved model: a 2 mm glass sphere settling in water (Re ≈ 600) reaches "
    "the slip of its closure's force balance K(ε, s) s = (ρ_p − ρ_f) V g within 2 % (each closure)",
)
def _settling():
    from ..meso.kernel import centre_lattice, face_lattice, gather, weights
    from ..meso.step import face_average, gas_fraction
    from ..fluid.boundaries import fixed_face_index

    out = {}
    for closure in ("gidaspow", "di_felice", "beetstra"):
        raw = {
            "domain": {"size": [0.04, 0.04, 0.3], "walls": ["x-", "x+", "y-", "y+", "z-", "z+"]},
            "particles": {
                "shape": "sphere",
                "diameter": 0.002,
                "density": 2500.0,
                "fill": "list",
                "positions": [[0.02, 0.02, 0.27]],
            },
            "contact": {"k_n": 10.0},
            "time": {"end": 0.35},
            "fluid": {"model": "unresolved", "closure": closure, "density": 1000.0, "viscosity": 1e-3},
            "boundary": {"faces": {"z-": "wall", "z+": "wall"}},
            "output": {"interval": 0.05},
        }
        sc, state, _ = _run(raw)
        st = sc.coupled.static
        x = state.bodies.position
        eps_c = gas_fraction(st, x)
        eps_f = jnp.clip(face_average(eps_c, st), 0.3, 1.0)
        u = state.fluid.u / eps_f
        per = st.periodic
        lats = [
            face_lattice(st.fluid.grid, per, d, fixed_face_index(st.fluid, d) is not None, st.d_v) for d in range(3)
        ]
        u_p = np.array([float(gather(lats[d], *weights(lats[d], x), u[d])[0]) for d in range(3)])
        lat_c = centre_lattice(st.fluid.grid, per, st.d_v)
        eps_p = float(gather(lat_c, *weights(lat_c, x), eps_c)[0])
        v = np.asarray(state.bodies.velocity)[0]
        slip = float(np.linalg.norm(u_p - v))
        V = st.volume
        ref = closure_slip(closure, eps_p, st.d_v, st.psi, 1000.0, 1e-3, V, (2500.0 - 1000.0) * V * 9.81)
        out[f"slip_{closure}"] = Metric(slip, ref, 0.02)
    return out


def spin_down(omega0: float, t_end: float = 0.2, rotational_drag: bool = True) -> dict:
    """A 2 mm glass sphere spinning at ``omega0`` (about x and z) in water at rest (periodic box, no
    gravity): its spin after ``t_end`` and the Stokes prediction ω₀ exp(−t π μ d³ / I)."""
    d, rho_p, mu = 0.002, 2500.0, 1e-3
    w0 = [omega0 / np.sqrt(2), 0.0, omega0 / np.sqrt(2)]
    raw = {
        "domain": {"size": [0.016, 0.016, 0.016], "periodic": ["x", "y", "z"], "gravity": [0.0, 0.0, 0.0]},
        "particles": {
            "shape": "sphere",
            "diameter": d,
            "density": rho_p,
            "fill": "list",
            "positions": [[0.008, 0.008, 0.008]],
            "angular_velocities": [w0],
        },
        "contact": {"k_n": 10.0},
        "time": {"end": t_end},
        "fluid": {
            "model": "unresolved",
            "density": 1000.0,
            "viscosity": mu,
            "cell_size": 0.004,
            "rotational_drag": rotational_drag,
        },
        "output": {"interval": t_end / 4},
    }
    sc, state, _ = _run(raw)
    inertia = rho_p * np.pi / 6 * d**3 * d**2 / 10
    tau = inertia / (np.pi * mu * d**3)
    w = np.asarray(state.bodies.angular_velocity)[0]
    t = float(state.fluid.t)
    return {
        "omega": float(np.linalg.norm(w)),
        "stokes": omega0 * float(np.exp(-t / tau)),
        "tau_s": tau,
        "t": t,
        "direction_error": float(np.linalg.norm(w / np.linalg.norm(w) - np.asarray(w0) / omega0)),
        "gas_speed_max": float(jnp.max(jnp.abs(state.fluid.u))),
        "re_r0": 1000.0 * d**2 * omega0 / mu,
    }


@case(
    "meso-rotational-drag",
    "meso",
    "Unresolved model with fluid.rotational_drag: a 2 mm glass sphere spinning "
    "in water at rest (Re_r = 20, Stokes regime) spins down as exp(−t π μ d³ / I) — Lamb's torque 8π μ a³ ω "
    "(1 % after ≈ 2 relaxation times; direction kept; gas left at rest: the reaction torque is not applied)",
)
def _rotational_drag():
    r = spin_down(5.0)
    return {
        "omega_over_stokes": Metric(r["omega"], r["stokes"], 0.01),
        "direction_error": bound(r["direction_error"], 1e-4),
        "gas_speed_max_m_s": bound(r["gas_speed_max"], 1e-9),
    }


@case(
    "meso-bed-weight",
    "meso",
    "Unresolved model, the H0 = 50 mm bed at u_s = 2.8 m/s (seed's box, 20 mm "
    "cells, Gidaspow), 2 s, over 0.5–2 s: the particles' vertical momentum balance (time-mean Δp + wall/floor "
    "contact push − momentum change) closes on the buoyant weight (5 %); Δp alone carries 85–105 % of it "
    "(the definitions of the resolved bed-weight-balance case)",
    tier="slow",
    reason="≈ 1.5 min on 2 cores (2 s of the bed); the default set checks the model's conservation, Ergun and settling",
)
def _bed_weight():
    # Until 2026-12-17 (same day) the case bounded Δp/W alone over 0.3–1 s by 10 %: 0.923 in one run,
    # 0.886 in a fresh clone's (its own pour): a 0.7 s window of a slugging bed is a sample, and the
    # walls and floor of a bed two particles deep carry part of the weight — the resolved case's lesson.
    from ibmdem_jax.report.bed import momentum_balance
    from ibmdem_jax.studies.packed_bed import ROOT, ensure_packing
    from ibmdem_jax.run import coupled as coupled_run

    packing = ensure_packing("pour_h50")
    raw, _ = scenes.read(ROOT / "experiments" / "bed_h50_meso.toml")
    raw["particles"]["packing"] = str(packing)
    raw["time"]["end"] = 2.0
    raw["output"]["fields_every"] = 0
    sc = scenes.build(raw, base_dir=ROOT / "experiments")
    with tempfile.TemporaryDirectory() as d:
        out = f"{d}/meso.h5"
        coupled_run.run_scene(sc, out, progress=False)
        mb = momentum_balance(out, 0.5)
    return {
        "momentum_balance_closure": Metric(mb["closure"], 1.0, 0.05),
        "dp_over_weight": Metric(mb["dp"], 0.95, 0.10, relative=False),
    }


def bed_balance(path, sc, t0: float) -> dict:
    """Time means over t >= t0 of an unresolved bed run: Δp from the distributor to the upper tap,
    less the gas head (ρ_f g ∫ε dz: model B), over the buoyant weight per area; and the particles'
    fluid force over their weight. The distributor's pressure is the bottom cell layer's: the inlet
    face has a zero-gradient pressure ghost, and the drag of the particles below the first face is
    carried by that face (the kernel folds it there), so the bottom cell's p is the model's
    pressure at z = 0 (a linear extrapolation over the first half cell overshoots by that drag)."""
    import h5py

    g = sc.coupled.static.fluid.grid
    with h5py.File(path) as f:
        t = f["time"][:]
        F = f["particles/fluid_force"][:, :, 2].sum(axis=1)
        tf = f["fields/time"][:]
        p = f["fields/pressure"][:].mean(axis=(1, 2))  # (snapshots, nz)
        eps = 1.0 - f["fields/solid_fraction"][:].mean(axis=(1, 2))
        z_tap = float(f["diagnostics/pressure_drop"].attrs["z_tap"])
    rho_f = sc.coupled.info["rho_f"]
    z = (np.arange(g.shape[2]) + 0.5) * g.spacing[2]
    p0 = p[:, 0]
    p_tap = np.array([np.interp(z_tap, z, row) for row in p])
    k_tap = int(np.searchsorted(z, z_tap))
    dp = p0 - p_tap - rho_f * 9.81 * g.spacing[2] * eps[:, :k_tap].sum(axis=1)  # model B: the gas's ε share
    n, V = sc.static.n_bodies, sc.coupled.static.volume
    rho_p = float(sc.params.density)
    W = n * V * (rho_p - rho_f) * 9.81
    area = g.shape[0] * g.spacing[0] * g.shape[1] * g.spacing[1]
    late, late_f = t >= t0, tf >= t0
    return {
        "dp_over_weight": float(dp[late_f].mean() / (W / area)),
        "force_over_weight": float(F[late].mean() / (n * V * rho_p * 9.81)),
        "dp_mean_pa": float(dp[late_f].mean()),
        "weight_per_area_pa": W / area,
    }


def umf_sweep(
    velocities=(0.4, 0.8, 1.2, 1.6),
    t_end: float = 0.3,
    cell_size=None,
    packing: str = "pour_h50",
    height: float | None = None,
    tap: float = 0.2,
) -> dict:
    """The packed branch of a poured bed's Δp(u_s) with the unresolved model (Gidaspow; default the
    H0 = 50 mm packing): one compiled scene, the inlet velocity a parameter; Δp = ⟨p⟩(bottom cell)
    − ⟨p⟩(``tap``) − the gas head, time-averaged over the last third; a u + b u² fitted through the
    points with Δp below the weight meets the buoyant weight per area at U_mf. ``packing``: the
    name of ``experiments/<packing>.toml`` (poured when missing), ``height``: the box height (m;
    default the scene's 0.3); the bed takes the pour's contact springs (``pour_h200`` has stiffer ones
    than Table 1, so its deepest contacts stay within the file-packing overlap). Also returned: the
    packing's mean voidage over its settled height 2⟨z⟩ and Ergun's U_mf there (the closure's own
    value for a bed deep enough to have no surface)."""
    from ibmdem_jax.run import coupled as coupled_run
    from ibmdem_jax.studies.packed_bed import ROOT, crossing, ensure_packing, fit_quadratic
    from ibmdem_jax.dem.diagnostics import pressure_drop

    path = ensure_packing(packing)
    raw, _ = scenes.read(ROOT / "experiments" / "bed_h50_meso.toml")
    raw["particles"]["packing"] = str(path)
    raw["boundary"]["ramp_time"] = 0.05
    if height is not None:
        raw["domain"]["size"][2] = height
    pour, _ = scenes.read(ROOT / "experiments" / f"{packing}.toml")
    raw["contact"].update({k: pour["contact"][k] for k in ("k_n", "k_t") if k in pour.get("contact", {})})
    if cell_size is not None:
        raw["fluid"]["cell_size"] = cell_size
    sc = scenes.build(raw, base_dir=ROOT / "experiments")
    c = cast("Coupled", sc.coupled)  # a [fluid] scene
    n, V = sc.static.n_bodies, c.static.volume
    rho_f, rho_p = c.info["rho_f"], float(sc.params.density)
    g = c.static.fluid.grid
    area = g.shape[0] * g.spacing[0] * g.shape[1] * g.spacing[1]
    W = n * V * (rho_p - rho_f) * 9.81 / area
    dps = []
    for u in velocities:
        params = c.params._replace(
            fluid=c.params.fluid._replace(inlet_velocity=jnp.asarray(u, c.params.fluid.inlet_velocity.dtype))
        )
        samples = []
        state = c.state
        for k in range(6):
            state, _ = coupled_run.run(
                c.static, params, state, t_end * (k + 1) / 6, output_interval=t_end / 6, progress=False
            )
            if k >= 4:
                samples.append(float(pressure_drop(state.fluid.p, g, tap)) - rho_f * 9.81 * tap)
        dps.append(float(np.mean(samples)))
    dps = np.asarray(dps)
    packed = dps < 0.95 * W
    a, b = fit_quadratic(np.asarray(velocities)[packed], dps[packed])
    umf = crossing(a, b, W)
    d_v, mu = c.info["equal_volume_diameter"], rho_f * c.info["nu"]
    ref = float(analysis.wen_yu_umf(d_v, rho_p, rho_f, mu))
    H = 2.0 * float(np.mean(np.asarray(c.state.bodies.position)[:, 2]))
    eps = 1.0 - n * V / (area * H)
    ergun = float(analysis.ergun_umf(eps, d_v, float(c.info["sphericity"]), rho_p, rho_f, mu))
    return {
        "umf": umf,
        "wen_yu": ref,
        "ergun_at_packing": ergun,
        "voidage": eps,
        "bed_height": H,
        "dp": dps.tolist(),
        "weight_pa": W,
        "velocities": list(velocities),
    }


@case(
    "meso-umf",
    "meso",
    "Unresolved model (Gidaspow), the H0 = 50 mm packing: U_mf where the packed "
    "branch of Δp(u_s) (0.4–1.6 m/s) meets the buoyant weight per area, against Wen & Yu (1966), 10 %",
    tier="not-met",
    reason="cells of two particle diameters in a box two particles deep: the filtered drag "
    "closures over-predict U_mf by ≈ 20 % (2.19 vs 1.80 m/s; the seed's own conclusion, docs/meso.md)",
)
def _umf():
    r = umf_sweep()
    return {"umf_over_wen_yu": Metric(r["umf"], r["wen_yu"], 0.10)}


@case(
    "meso-umf-deep",
    "meso",
    "Unresolved model (Gidaspow), 470 cylinders poured about 190 mm (eight "
    "cells) deep in the seed's box: U_mf where the packed branch of Δp(u_s) (0.4–1.6 m/s, 0.6 s each) "
    "meets the buoyant weight per area, against Ergun's U_mf at the packing's mean voidage, 10 % "
    "(Wen & Yu's, which equals Ergun's at ε = 0.43 for this particle, for information)",
    tier="slow",
    reason="≈ 10 min on 2 cores (the 470-cylinder pour, then four 0.6 s runs of the deep bed)",
)
def _umf_deep():
    r = umf_sweep(t_end=0.6, packing="pour_h200", height=0.45, tap=0.3)
    return {
        "umf_over_ergun_at_packing": Metric(r["umf"], r["ergun_at_packing"], 0.10),
        "umf_over_wen_yu": Metric(r["umf"], r["wen_yu"], 0.10, info=True),
    }
