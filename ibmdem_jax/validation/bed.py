"""Fluidized-bed validation cases (``ibmdem validate bed-*``): the frozen packing against Ergun,
the fluidized bed's pressure balance, checkpoint/resume, and the long-run checks (spectrum, fluid
torque) that take tens of minutes on 2 CPU cores. References: shared/VALIDATION.md (fluidized bed).

Which cases the test suite runs is stated in tests/test_bed_validation.py; the cases that do not
pass at CPU resolutions are registered all the same, so ``ibmdem validate`` reports them.
"""

from __future__ import annotations

import dataclasses
import pathlib
import tempfile

import h5py
import numpy as np

from ibmdem_jax.report import analysis
from ibmdem_jax.scene import runfile as io
from ibmdem_jax.report.bed import weight_and_head
from ibmdem_jax.studies.packed_bed import (
    D_V,
    MU,
    RHO,
    RHO_P,
    ROOT,
    bed_weight,
    crossing,
    ensure_packing,
    ergun_pressure_drop,
    fit_quadratic,
    frozen_bed,
)
from .registry import Metric, bound, case, quick

BED_SCENE = ROOT / "experiments" / "bed_h50_cpu.toml"
SWEEP = (0.1, 0.3, 0.6, 1.0, 1.4)


def _packing():
    return io.read_final_frame(ensure_packing("pour_h50"))


# The body-fitted reference for the same frozen packing (docs/bed.md "A body-fitted reference";
# `python experiments/packed_bed_openfoam.py --cells 8 --level 1 --u 1.0,1.4`): OpenFOAM snappyHexMesh +
# simpleFoam, true cylinders, d/Δ = 8 refined to 16 at the surfaces; it shares no code with the IBM.
# Δp at u_s = 1.0 m/s and U_mf from Δp = a u + b u² through its 1.0 and 1.4 m/s points.
BODY_FITTED_DP_1MS_PA = 168.7
BODY_FITTED_UMF = 1.24
_BODY_FITTED_WHY = (
    "Ergun / Wen–Yu are contradicted for this packing (two cylinders deep, flat faces on the "
    "walls) by a body-fitted OpenFOAM solution of the same packing: 168.7 Pa at 1 m/s, 2.1× "
    "Ergun, U_mf 1.24 m/s (docs/bed.md); the finer body-fitted mesh (d/Δ = 10) diverged, so "
    "that reference rests on one refined mesh"
)


def frozen_vs_ergun(u_s: float, dp_over_dx: int, body_fitted: float | None = None, t_end: float | None = None) -> dict:
    """Δp of the frozen packing against Ergun; with ``body_fitted`` (Pa) against that reference at
    15 %, Ergun then printed as information. ``t_end``: simulated time (default ``settle_time``)."""
    pk = _packing()
    r = frozen_bed(pk, dp_over_dx, u_s, t_end=t_end)
    ref = ergun_pressure_drop(u_s, pk)
    tag = f"u{u_s:g}_dp{dp_over_dx}"
    if body_fitted is None:
        return {f"dp_over_ergun_{tag}": Metric(r["dp_mean_pa"], ref, 0.15)}
    return {
        f"dp_vs_body_fitted_{tag}": Metric(r["dp_mean_pa"], body_fitted, 0.15),
        f"dp_vs_ergun_{tag}": Metric(r["dp_mean_pa"], ref, 0.15, info=True),
    }


@case(
    "bed-ergun-viscous",
    "bed",
    "Frozen H0 = 50 mm packing, u_s = 0.01 m/s (Re_p ≈ 7), d/Δ = 8: Δp vs Ergun at the packing's voidage (15 %)",
)
def _ergun_viscous():
    return frozen_vs_ergun(0.01, 8)


@quick(
    "bed-ergun-viscous",
    "0.5 s of gas instead of 1 s: the same Δp vs Ergun (15 %; −9.7 % measured, −9.9 % at 1 s; ≈ 22 s)",
)
def _ergun_viscous_quick():
    return frozen_vs_ergun(0.01, 8, t_end=0.5)


@case(
    "bed-ergun-1ms",
    "bed",
    "Frozen H0 = 50 mm packing, u_s = 1.0 m/s (Re_p ≈ 670), d/Δ = 8: Δp vs the "
    "body-fitted OpenFOAM solution of the same packing, 168.7 Pa (15 %); Ergun (78.7 Pa) as information",
    tier="contradicted",
    reason=_BODY_FITTED_WHY,
)
def _ergun_1ms():
    # d/Δ = 8 (≈ 1.5 min): the IBM converges onto the body-fitted value from below (133 / 149 / 156 /
    # 160 Pa at d/Δ = 5 / 8 / 12 / 16, README); d/Δ = 5 is 21 % below it
    return frozen_vs_ergun(1.0, 8, BODY_FITTED_DP_1MS_PA)


def umf_from_sweep(dp_over_dx: int, velocities=SWEEP) -> tuple[float, dict]:
    """U_mf where the frozen bed's fitted Δp = a u + b u² reaches the bed weight per area."""
    pk = _packing()
    weight = bed_weight(len(pk["position"]))
    dps = [frozen_bed(pk, dp_over_dx, u)["dp_mean_pa"] for u in velocities]
    a, b = fit_quadratic(velocities, dps)
    return crossing(a, b, weight), {"a": a, "b": b, "weight_pa": weight, "dp_pa": dps}


@case(
    "bed-umf",
    "bed",
    "U_mf from the frozen-bed Δp(u_s) sweep (0.1–1.4 m/s, d/Δ = 5) meeting the bed "
    "weight vs the body-fitted OpenFOAM packed branch's 1.24 m/s (20 %); Wen–Yu 1.81 m/s as information",
    tier="contradicted",
    reason=_BODY_FITTED_WHY,
)
def _umf():
    umf, _ = umf_from_sweep(5)
    return {
        "umf_vs_body_fitted_dp5": Metric(umf, BODY_FITTED_UMF, 0.20),
        "umf_vs_wen_yu_dp5": Metric(umf, float(analysis.wen_yu_umf(D_V, RHO_P, RHO, MU)), 0.20, info=True),
    }


def bed_run(t_end: float, overrides=(), out=None):
    """Run the CPU bed scene (d/Δ = 5, u_s = 2.8 m/s) to ``t_end`` into a run file; returns its path."""
    from ibmdem_jax.run import coupled as coupled_run
    from ibmdem_jax.scene import build as scenes

    ensure_packing("pour_h50")
    scene = scenes.load(str(BED_SCENE), [f"time.end={t_end}", "output.fields_every=0", *overrides])
    out = pathlib.Path(out or tempfile.mkdtemp(prefix="ibmdem_bed_")) / "bed.h5"
    coupled_run.run_scene(scene, out, progress=False)
    return out


def weight_balance(path, t0: float, member: int | None = None) -> float:
    """(time-mean Δp after t0 − gas head) / bed weight per area of a bed run file, or of member
    ``member`` of a sweep file (leading member axis)."""
    with h5py.File(path, "r") as f:
        t, dp, n = f["time"][:], f["diagnostics/pressure_drop"][:], f["particles/position"].shape[-2]
        weight, head = weight_and_head(dict(f.attrs), n)
    if member is not None:
        t, dp = t[member], dp[member]
    return float((dp[t >= t0].mean() - head) / weight)


@case(
    "bed-weight-balance",
    "bed",
    "H0 = 50 mm bed at u_s = 2.8 m/s, d/Δ = 4, 2 s, over 0.5–2 s (≈ 4 slug "
    "cycles): the particles' vertical momentum balance (time-mean Δp + wall/floor contact push − "
    "momentum change) closes on the buoyant weight (5 %); Δp alone carries 85–105 % of it",
    tier="slow",
    reason="≈ 8–15 min on 2 cores (2 s of the coupled bed)",
)
def _weight_balance():
    # 0.5–2 s, not 0.3–1 s (until 2026-12-15): two slug cycles after the start-up plug are a sample,
    # not a time mean — two 1 s d/Δ = 6 runs that differ only in the DEM's step cadence gave 0.887
    # and 0.987 over 0.3–1 s; the 0.5–2 s windows of the four resolution-study runs (d/Δ = 4–8) 0.93–0.97.
    # Until 2026-12-17 the case bounded Δp/W alone by 10 %: but the walls and floor of this bed two
    # particles deep carry 5–15 % of the weight over a window (docs/bed.md), and one chaotic 2 s run
    # after the DEM's round-off changed gave 0.890. The balance with the contact push is the physics
    # (closure 0.99–1.03 in three runs); Δp/W keeps a band for the share the walls may take.
    # d/Δ = 4 since 2026-12-17 (d/Δ = 5 until then): 2.4× cheaper, so the suite stays near 40 min on
    # CI; the balance is a conservation statement that holds on any grid, and the resolution study
    # (docs/bed.md) has d/Δ = 4 within the run-to-run scatter of d/Δ = 5–8 (Δp/W 0.974 vs 0.93–0.95).
    from ibmdem_jax.report.bed import momentum_balance

    path = bed_run(2.0, ["fluid.cells_per_diameter=4"])
    mb = momentum_balance(path, 0.5)
    return {
        "momentum_balance_closure": Metric(mb["closure"], 1.0, 0.05),
        "dp_over_weight": Metric(mb["dp"], 0.95, 0.10, relative=False),
    }


@case(
    "bed-resume",
    "bed",
    "H0 = 50 mm bed, d/Δ = 5: 0.01 s resumed from a checkpoint at 0.005 s equals the straight run bit for bit",
)
def _resume():
    from ibmdem_jax.run import coupled as coupled_run
    from ibmdem_jax.scene import build as scenes

    ensure_packing("pour_h50")
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="ibmdem_resume_"))
    sets = ["output.interval=0.0025", "output.fields_every=2"]
    full = scenes.load(str(BED_SCENE), ["time.end=0.01", *sets])
    coupled_run.run_scene(full, tmp / "a.h5", progress=False)
    half = dataclasses.replace(full, config={**full.config, "time": {**full.config["time"], "end": 0.005}})
    coupled_run.run_scene(half, tmp / "b.h5", progress=False)
    coupled_run.run_scene(full, tmp / "b.h5", resume=True, progress=False)
    diff = 0.0
    with h5py.File(tmp / "a.h5") as a, h5py.File(tmp / "b.h5") as b:
        for k in (
            "particles/position",
            "particles/angular_velocity",
            "particles/fluid_force",
            "diagnostics/pressure_drop",
            "fields/velocity",
            "checkpoint/coupled/fluid_u",
        ):
            x, y = a[k][()], b[k][()]
            diff = max(diff, float("inf") if x.shape != y.shape else float(np.max(np.abs(x - y))))
    return {"max_abs_difference": bound(diff, 0.0)}


@case(
    "bed-spectrum",
    "bed",
    "H0 = 50 mm bed at u_s = 2.8 m/s, d/Δ = 5, 4 s (≈ 40 min on 2 cores): dominant "
    "Δp frequency in 1–4 Hz; the dominant frequency of the tracked particles' vertical velocity within "
    "one bin of it",
    tier="slow",
    reason="≈ 40 min on 2 cores (4 s of the coupled bed)",
)
def _spectrum():
    from ibmdem_jax.report.bed import analyse

    path = bed_run(4.0, ["output.interval=0.002"])
    rep = analyse(path, path.parent, t0=0.5)
    f, df = rep["dominant_frequency_hz"], rep["frequency_resolution_hz"]
    out = {"dominant_frequency_hz": Metric(f, 2.5, 1.5, relative=False)}
    for k, e in enumerate(rep["tracked"]):
        # one bin: the peaks are bin frequencies, so the offset is a whole number of bins (slack for rounding)
        out[f"tracked{k}_frequency_offset_hz"] = bound(abs(e["vertical_velocity_frequency_hz"] - f), 1.001 * df)
    return out


@case(
    "bed-fluid-torque",
    "bed",
    "H0 = 50 mm bed, d/Δ = 5, 2 s with and without the fluid torque "
    "(≈ 40 min on 2 cores): mean |ω| per axis larger with it (seed Fig. 16)",
    tier="not-met",
    reason="the seed's claim (Fig. 16) is not reproduced: with and without the gas torque the mean |ω| "
    "differ by less than the run-to-run scatter (docs/bed.md \"Fluid torque\"); ≈ 40 min",
)
def _fluid_torque():
    runs = [bed_run(2.0, [f"fluid.fluid_torque={flag}", "output.interval=0.002"]) for flag in ("true", "false")]
    om = []
    for p in runs:
        with h5py.File(p) as f:
            t, w = f["time"][:], f["particles/angular_velocity"][:]
        om.append(analysis.mean_abs_omega(w)[t >= 0.5].mean(0))  # after the start-up plug (README)
    return {f"omega_{a}_without_over_with": bound(om[1][k] / om[0][k], 1.0) for k, a in enumerate("xyz")}
