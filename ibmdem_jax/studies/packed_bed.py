"""The frozen packed bed: gas through a poured packing held fixed (prescribed, zero velocity: no DEM
is compiled, so the bed cannot lift), the rising branch of a bed's Δp(u_s) curve and the check of
the IBM's flow resistance against Ergun (seed: U_mf from the pressure drop).

Setup (the bed scenes' gas, DESIGN §2): box 150 × 20 × 300 mm over a 10 mm plenum, no-slip side
walls, a uniform inlet ramped to u_s over 10 ms, pressure outlet; air at 20 °C; the IBM of the bed
scenes (true cylinders, ramp 0.75 cells, time-consistent forcing with Δt_ref = the expected CFL step
at u_s, ``bed.expected_gas_step``). Δp = ⟨p⟩(first cell layer) − ⟨p⟩(z = 0.2 m), time-averaged
over the last 30 % of the run, minus the gas's hydrostatic head ρ_f g (0.2 m − z_first).

Interior gradient (``frozen_bed``'s ``interior_*`` keys): the layer-mean pressure, time-averaged over
the same window, fitted by a straight line over the bed's interior z ∈ [0.2 H, 0.8 H] (H = 2⟨z⟩), minus
ρ_f g, against Ergun's gradient at that slab's own voidage (the grid's layer solid fraction). It
leaves out what Ergun's correlation does not describe — the entrance and exit of a five-particle-deep
bed, the loose top layer — and so is the cleaner of the two comparisons.
"""

from __future__ import annotations

import fcntl
import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

from ibmdem_jax.report import analysis
from ibmdem_jax.scene.coupled import expected_gas_step
from ibmdem_jax.coupling import CoupledParams, CoupledStatic
from ibmdem_jax.dem.diagnostics import layer_pressure_drop
from ibmdem_jax.fluid import FluidStatic, init_state, make_params
from ibmdem_jax.fluid.grid import Grid
from ibmdem_jax.ibm import Geometry, IbmStatic
from ibmdem_jax.studies.fixed_particle import fixed_bodies_batch, run_batch
from ibmdem_jax.ibm.volume_fraction import FORCINGS, solid_fraction

ROOT = pathlib.Path(__file__).resolve().parents[2]
BOX = (0.150, 0.020, 0.300)
D, RHO, MU, PLENUM = 0.010, 1.205, 1.81e-5, 0.010
RHO_P = 900.0
V_P = np.pi * (D / 2) ** 2 * D  # one L = D cylinder
D_V, PHI = 11.447e-3, 0.874  # volume-equivalent diameter and sphericity of the L = D cylinder
Z_TAP = 0.2


def packing_voidage(packing) -> tuple[float, float]:
    """(ε, H) of a packing: H = 2⟨z⟩ (the bed-height definition), ε = 1 − N V / (A H)."""
    n = len(packing["position"])
    H = 2.0 * float(np.mean(packing["position"][:, 2]))
    return 1.0 - n * V_P / (BOX[0] * BOX[1] * H), H


def bed_weight(n_particles: int) -> float:
    """Buoyant weight per cross-section (Pa) of ``n_particles`` cylinders in the bed box."""
    return float(analysis.bed_weight_per_area(n_particles, V_P, RHO_P, RHO, BOX[0] * BOX[1]))


def fit_quadratic(u, dp) -> tuple[float, float]:
    """Least-squares Δp = a u + b u² (no constant: Δp(0) = 0); returns (a, b)."""
    u = np.asarray(u, float)
    (a, b), *_ = np.linalg.lstsq(np.stack([u, u * u], 1), np.asarray(dp, float), rcond=None)
    return float(a), float(b)


def crossing(a: float, b: float, level: float) -> float:
    """The u > 0 with a u + b u² = level (U_mf when level is the bed weight)."""
    return float((-a + np.sqrt(a * a + 4 * b * level)) / (2 * b)) if b > 0 else level / a


def settle_time(u_s: float) -> float:
    """Simulated time per point: 0.05 s / u_s (m/s) in [0.05, 1] s (slow flows settle slowly)."""
    return float(np.clip(0.05 / u_s, 0.05, 1.0))


def _record_layers(s):
    """Per step: time and the layer-mean pressure (nz,); Δp and the interior gradient come from it."""
    return s.fluid.t, jnp.mean(s.fluid.p, axis=(0, 1))


def interior_gradient(z, p_layer, eps_layer, height: float, u_s: float, lo: float = 0.2, hi: float = 0.8):
    """(−dp/dz − ρ_f g, Ergun's −dp/dz at the slab's mean voidage, that voidage) over the slab
    z ∈ [lo H, hi H] of a time-averaged layer-mean pressure ``p_layer`` at layer centres ``z``."""
    z, p_layer, eps_layer = (np.asarray(a, float) for a in (z, p_layer, eps_layer))
    m = (z >= lo * height) & (z <= hi * height)
    grad = -float(np.polyfit(z[m], p_layer[m], 1)[0]) - RHO * 9.81
    eps = float(eps_layer[m].mean())
    return grad, float(analysis.ergun_gradient(u_s, eps, D_V, PHI, RHO, MU)), eps


def frozen_bed(
    packing,
    dp_over_dx: int,
    u_s: float,
    t_end: float | None = None,
    inlet_ramp: float = 0.01,
    alpha_ramp: float = 0.75,
    relax_scale: float = 1.0,
    forcing: str = "kajishima",
) -> dict:
    """Run the gas through the frozen ``packing`` (``io.read_final_frame``) at d_p/Δ and u_s; returns
    the mean Δp (Pa), its history, Ergun's Δp over the grid's own layer voidage, the interior gradient
    and Ergun's at the interior voidage (module doc), step counts, wall s. ``relax_scale`` multiplies
    the time-consistent forcing's Δt_ref (1: the bed scenes; 0: the per-step form; other values are
    a sensitivity knob: how much the partial cells' relaxation rate still matters at this d_p/Δ);
    ``forcing``: the IBM forcing (``ibm.volume_fraction.FORCINGS``)."""
    t_end = settle_time(u_s) if t_end is None else t_end
    h = D / dp_over_dx
    grid = Grid((round(BOX[0] / h), round(BOX[1] / h), round((BOX[2] + PLENUM) / h)), (h,) * 3, (0.0, 0.0, -PLENUM))
    fs = FluidStatic(grid, (("wall", "wall"), ("wall", "wall"), ("inlet", "outlet")))
    pos, q = packing["position"], packing["orientation"]
    relax_dt = relax_scale * expected_gas_step(h, u_s, MU / RHO, 0.4)
    ibm = IbmStatic.for_fluid(
        fs, Geometry("cylinder", D, D), len(pos), ramp=alpha_ramp, relax_dt=relax_dt, **FORCINGS[forcing]
    )
    cs = CoupledStatic(fs, ibm, None, enclosed_fluid=False, inlet_ramp=inlet_ramp)
    # max_dt: a gas at rest has only the viscous limit (18 ms at d/Δ = 5), which would step over the ramp
    fp = make_params(
        fs,
        nu=MU / RHO,
        rho=RHO,
        gravity=(0, 0, -9.81),
        inlet_velocity=u_s,
        max_dt=inlet_ramp / 10 if inlet_ramp > 0 else float("inf"),
    )
    cp = CoupledParams(fp, None)
    batch = fixed_bodies_batch(cs, cp, init_state(fs), pos, q)
    b = jax.tree_util.tree_map(lambda a: a[0], batch.bodies)
    state, (t, p_layer), wall = run_batch(cs, cp, batch, t_end, record=_record_layers)
    state = jax.tree_util.tree_map(lambda a: a[0], state)
    t, p_layer = t[0], p_layer[0]
    dp = layer_pressure_drop(p_layer, grid, Z_TAP)
    zc = np.asarray(grid.centres(2))
    head = RHO * 9.81 * (Z_TAP - zc[0])
    late = t >= 0.7 * t[-1]
    eps_z = 1.0 - np.asarray(solid_fraction(ibm, b.position, b.orientation)).mean(axis=(0, 1))
    ergun_layers = float(np.sum(analysis.ergun_gradient(u_s, eps_z[zc > 0], D_V, PHI, RHO, MU)) * h)
    grad, grad_ergun, eps_in = interior_gradient(zc, p_layer[late].mean(0), eps_z, packing_voidage(packing)[1], u_s)
    return {
        "dp_over_dx": dp_over_dx,
        "u_s": u_s,
        "t_end_s": t_end,
        "cells": grid.n_cells,
        "steps": int(len(t)),
        "wall_s": wall,
        "ergun_layers_pa": ergun_layers,
        "dp_mean_pa": float(dp[late].mean() - head),
        "interior_gradient_pa_m": grad,
        "interior_ergun_pa_m": grad_ergun,
        "interior_voidage": eps_in,
        "dp_drift_pa": float(dp[late][-1] - dp[late][0]),
        "gas_dt_last": float(t[-1] - t[-2]),
        "u_max": float(jnp.max(jnp.abs(state.fluid.u))),
        "t": t[::10].tolist(),
        "dp": (dp[::10] - head).tolist(),
    }


def ergun_coefficients(packing) -> tuple[float, float]:
    """Ergun's Δp = a u + b u² over the packing's height H at its voidage ε: (a, b) in Pa s/m, Pa s²/m²."""
    eps, H = packing_voidage(packing)
    d_e = PHI * D_V
    return (150.0 * MU * (1 - eps) ** 2 / (eps**3 * d_e**2) * H, 1.75 * RHO * (1 - eps) / (eps**3 * d_e) * H)


def ergun_pressure_drop(u_s: float, packing) -> float:
    """Ergun's Δp (Pa) over the packing's height H at its voidage ε (``packing_voidage``)."""
    eps, H = packing_voidage(packing)
    return float(analysis.ergun_gradient(u_s, eps, D_V, PHI, RHO, MU) * H)


def ensure_packing(name: str = "pour_h50"):
    """The poured packing ``<repo>/<name>.h5``, made by ``ibmdem run experiments/<name>.toml`` when
    missing (≈ 30 s for H0 = 50 mm); returns its path."""
    path = ROOT / f"{name}.h5"
    if path.is_file():
        return path
    scene = ROOT / "experiments" / f"{name}.toml"
    if not scene.is_file():
        raise FileNotFoundError(f"{scene} not found: the packing {path} cannot be made")
    # several processes (pytest-xdist workers, parallel scripts) may ask at once: one pours under an
    # exclusive lock into a temporary file and renames it; the others wait and then find the file
    with open(ROOT / f".{name}.h5.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not path.is_file():
            tmp = ROOT / f".{name}.{os.getpid()}.h5"
            subprocess.run(
                [sys.executable, "-m", "ibmdem_jax.cli", "run", str(scene), "--out", str(tmp), "--quiet"],
                check=True,
                cwd=ROOT,
            )
            os.replace(tmp, path)
    return path
