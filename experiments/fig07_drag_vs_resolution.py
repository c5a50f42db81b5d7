"""Seed Fig. 7: drag coefficient of the fixed 10 mm x 10 mm cylinder (L = D) against d_p/Δ.

    python experiments/fig07_drag_vs_resolution.py [--quick] [--out experiments/out]
        [--re 50] [--resolutions 5,6,8,10,12,15,16,20] [--axes along,across] [--batch 8]
        [--t-cold 10] [--t-warm 3] [--cold] [--check-cold 8]

Set-up (nondimensional: D = 1, U = 1, ρ = 1, ν = 1/Re, Re = 50 on D by default): a vertical
channel of square cross-section, uniform inlet U at z = 0, pressure outlet at z = length, free-slip
lateral walls (``Channel(lateral="slip")``); the cylinder sits on the axis ``upstream`` diameters
above the inlet, its axis along the flow (z) or across it (x).

* full: width 5D, length 10D, upstream 3D (blockage A/W^2 = 3.1 % along, 4 % across),
  d_p/Δ = 5, 6, 8, 10, 12, 15, 16, 20, both orientations;
* ``--quick``: width 4D, length 8D, upstream 2.5D (blockage 4.9 % / 6.25 %), d_p/Δ = 5, 8, 12, 16
  with the axis along the flow and 5, 8, 12 across (≈ 10 min on 2 busy shared cores; adding the
  across point at 16 took the run to 15.8 min, over the 15 min budget).

Free-slip walls (not periodic images, not no-slip boundary layers) keep the channel a channel, as
in the seed's Fig. 6, with the smallest wall effect per cell. Re = 50 is affordable on a CPU, the
wake is steady (a short cylinder sheds only well above Re ≈ 100–200) and the boundary layer
(δ/D ~ Re^-1/2 ≈ 0.14) is resolved by ≥ 2 cells from d_p/Δ ≈ 15.

At each resolution one compiled step advances a vmapped batch of ``--batch`` (≥ 8) random sub-cell
offsets of the particle centre (uniform in [-0.5, 0.5)^3 cells); C_D (seed eq. 16, projected area:
π/4 along, 1 across) is averaged over the last 30 % of the run per offset, and the mean and std
over the batch are reported. Time stepping to steady state uses grid sequencing: the coarsest
resolution of an orientation starts from uniform flow and runs ``--t-cold`` D/U; each finer one
starts from the previous (coarser) batch-mean velocity field, trilinearly interpolated to its faces
(the pressure and the AB2 history start from zero), and runs ``--t-warm`` D/U. ``--cold`` starts
every resolution from uniform flow (``--t-cold`` each). Convergence in time is reported per point
as the relative drift of C_D between the first and second half of the averaging window
(``drift_rel``) and, where a cold run of the same resolution exists, checked against it.

Reference: Hölzer & Sommerfeld (2008) at the same Re (Re_dv = 1.14471 Re_D), converted to the
projected area (C_D,A = C_D,HS (π d_v²/4) / A). Writes fig07.png (C_D vs d_p/Δ with ± std error bars,
the HS level, the shaded plateau d_p/Δ ≥ 15–20) and fig07_error_vs_time.png (|C_D − C_D(finest)|
vs wall time) and fig07.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from ibmdem_jax.studies.fixed_particle import (
    Channel,
    axis_orientation,
    drag_coefficient,
    initial_states,
    projected_area,
    run_history,
)

# Hölzer & Sommerfeld (2008) for the L = D cylinder (VALIDATION.md)
DV = 1.14471  # volume-equivalent diameter / D: (3/2)^(1/3)
PHI = 0.87358  # sphericity
PHI_PERP = {"along": 1.31037, "across": 1.02916}  # crosswise sphericity


def holzer_sommerfeld(re_dv: float, phi: float, phi_perp: float) -> float:
    """C_D on d_v and area π d_v²/4, Re on d_v."""
    return (
        8.0 / (re_dv * math.sqrt(phi_perp))
        + 16.0 / (re_dv * math.sqrt(phi))
        + 3.0 / (math.sqrt(re_dv) * phi**0.75)
        + 0.42 * 10.0 ** (0.4 * (-math.log10(phi)) ** 0.2) / phi_perp
    )


def hs_projected(re_d: float, axis: str) -> dict:
    re_dv = DV * re_d
    cd_hs = holzer_sommerfeld(re_dv, PHI, PHI_PERP[axis])
    conv = (math.pi * DV**2 / 4.0) / projected_area("cylinder", axis)
    # sanity check of the correlation itself: at φ = φ⊥ = 1 it should be a sphere's C_D
    hs_sphere = holzer_sommerfeld(re_dv, 1.0, 1.0)
    schiller = 24.0 / re_dv * (1.0 + 0.15 * re_dv**0.687)
    return {
        "re_dv": re_dv,
        "cd_dv": cd_hs,
        "area_factor": conv,
        "cd_projected": cd_hs * conv,
        "sphere_limit_cd": hs_sphere,
        "schiller_naumann_sphere_cd": schiller,
        "sphere_limit_over_schiller_naumann": hs_sphere / schiller,
    }


def interpolate_faces(u_src: np.ndarray, src: Channel, dst: Channel) -> np.ndarray:
    """Face velocity (3, nx, ny, nz) of ``src`` trilinearly interpolated to the faces of ``dst``
    (same physical box; linear extrapolation over the outermost half cell)."""
    from scipy.interpolate import RegularGridInterpolator

    ext = (src.width, src.width, src.length)
    out = []
    for d in range(3):

        def axes(ch):
            n = ch.cells()
            return [(np.arange(n[a]) + (1.0 if a == d else 0.5)) * ch.h for a in range(3)]

        f = RegularGridInterpolator(axes(src), u_src[d], bounds_error=False, fill_value=None)
        xd = np.meshgrid(*[np.clip(x, 0, e) for x, e in zip(axes(dst), ext)], indexing="ij")
        out.append(f(np.stack([x.ravel() for x in xd], -1)).reshape(dst.cells()))
    return np.stack(out)


def run_point(channel, axis, offsets, t_end, u0=None, window=0.3):
    t0 = time.perf_counter()
    static, params = channel.build()
    states = initial_states(channel, static, params, offsets, axis_orientation(axis), u0=u0)
    # compile + the first (short) chunk, timed apart from the production run
    states, t_a, f_a, _, _, n_a = run_history(static, params, states, 1e-9, chunk=50)
    compile_s = time.perf_counter() - t0
    states, t_b, f_b, _, wall, n_b = run_history(static, params, states, t_end, chunk=50)
    t = np.concatenate([t_a, t_b], 1)[0]
    fz = np.concatenate([f_a, f_b], 1)[:, :, 2]
    area = projected_area("cylinder", axis)
    cd_hist = drag_coefficient(fz, area)
    m = t >= (1.0 - window) * t[-1]
    cd = cd_hist[:, m].mean(1)
    idx = np.nonzero(m)[0]
    half = len(idx) // 2
    first, second = cd_hist[:, idx[:half]].mean(), cd_hist[:, idx[half:]].mean()
    u_mean = np.asarray(jnp.mean(states.fluid.u, axis=0))
    step_wall = wall / max(n_b, 1)
    return {
        "cd": cd,
        "cd_mean": float(cd.mean()),
        "cd_std": float(cd.std(ddof=1)) if len(cd) > 1 else 0.0,
        "wall_s": compile_s + wall,
        "compile_s": compile_s,
        "run_wall_s": wall,
        "wall_s_per_step": step_wall,
        "steps": int(n_a + n_b),
        "cells": int(np.prod(channel.cells())),
        "t_end": float(t[-1]),
        "drift_rel": float((second - first) / second),
        "t": t,
        "cd_history_mean": cd_hist.mean(0),
        "u_mean": u_mean,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "out"))
    ap.add_argument("--re", type=float, default=50.0)
    ap.add_argument("--resolutions", default=None, help="comma list of d_p/Δ (default per mode)")
    ap.add_argument("--axes", default="along,across")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--t-cold", type=float, default=None, help="D/U from uniform flow (10 quick, 12 full)")
    ap.add_argument("--t-warm", type=float, default=None, help="D/U from the coarser field (3 quick, 4 full)")
    ap.add_argument(
        "--check-cold",
        type=float,
        default=8,
        help="also run this d_p/Δ (first axis) from uniform flow for --t-cold, to check the "
        "warm-started value (0: skip)",
    )
    ap.add_argument("--cold", action="store_true", help="no grid sequencing")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if a.quick:
        geo = dict(width=4.0, length=8.0, upstream=2.5)
        res = {"along": [5, 8, 12, 16], "across": [5, 8, 12]}
        t_cold = 10.0 if a.t_cold is None else a.t_cold
        t_warm = 3.0 if a.t_warm is None else a.t_warm
    else:
        geo = dict(width=5.0, length=10.0, upstream=3.0)
        res = {ax: [5, 6, 8, 10, 12, 15, 16, 20] for ax in ("along", "across")}
        t_cold = 12.0 if a.t_cold is None else a.t_cold
        t_warm = 4.0 if a.t_warm is None else a.t_warm
    axes = [x for x in a.axes.split(",") if x]
    if a.resolutions:
        res = {ax: [float(r) if "." in r else int(r) for r in a.resolutions.split(",")] for ax in axes}
    if a.batch < 8:
        print(f"note: --batch {a.batch} < 8 (the study asks for >= 8)", file=sys.stderr)
    os.makedirs(a.out, exist_ok=True)
    rng = np.random.default_rng(a.seed)
    t_start = time.perf_counter()
    points, histories = [], {}
    for axis in axes:
        prev = None
        for n in res.get(axis, []):
            ch = Channel(n, a.re, shape="cylinder", lateral="slip", **geo)
            offsets = rng.uniform(-0.5, 0.5, (a.batch, 3))
            if prev is None or a.cold:
                u0, t_end, start = None, t_cold, "uniform"
            else:
                u0 = interpolate_faces(prev[1], prev[0], ch)
                t_end, start = t_warm, f"interpolated from d_p/dx = {prev[0].dp_over_dx:g}"
            r = run_point(ch, axis, offsets, t_end, u0)
            prev = (ch, r["u_mean"])
            pt = {
                "axis": axis,
                "dp_over_dx": float(n),
                "cd_mean": r["cd_mean"],
                "cd_std": r["cd_std"],
                "cd_per_offset": [float(c) for c in r["cd"]],
                "wall_s": r["wall_s"],
                "compile_s": r["compile_s"],
                "run_wall_s": r["run_wall_s"],
                "wall_s_per_step": r["wall_s_per_step"],
                "steps": r["steps"],
                "cells": r["cells"],
                "batch": a.batch,
                "t_end": r["t_end"],
                "start": start,
                "drift_rel": r["drift_rel"],
                "offsets_cells": offsets.tolist(),
            }
            points.append(pt)
            k = np.linspace(0, len(r["t"]) - 1, min(400, len(r["t"]))).astype(int)
            histories[f"{axis}_{n}"] = {"t": r["t"][k].tolist(), "cd": r["cd_history_mean"][k].tolist()}
            print(
                f"{axis:6s} d_p/dx={n:>4} C_D={pt['cd_mean']:.4f} ± {pt['cd_std']:.4f} "
                f"cells={pt['cells']} steps={pt['steps']} wall={pt['wall_s']:.1f} s "
                f"(compile {pt['compile_s']:.1f}) drift={pt['drift_rel']:+.2e} [{start}]",
                flush=True,
            )
    check = None
    if a.check_cold and not a.cold and axes:
        ax0 = axes[0]
        warm = [p for p in points if p["axis"] == ax0 and p["dp_over_dx"] == a.check_cold and p["start"] != "uniform"]
        if warm:
            ch = Channel(a.check_cold, a.re, shape="cylinder", lateral="slip", **geo)
            r = run_point(ch, ax0, np.asarray(warm[0]["offsets_cells"]), t_cold)  # the same offsets
            check = {
                "axis": ax0,
                "dp_over_dx": float(a.check_cold),
                "cold_t_end": r["t_end"],
                "cold_cd_mean": r["cd_mean"],
                "cold_cd_std": r["cd_std"],
                "cold_wall_s": r["wall_s"],
                "cold_drift_rel": r["drift_rel"],
                "warm_cd_mean": warm[0]["cd_mean"],
                "warm_t_end": warm[0]["t_end"],
                "rel_diff_warm_vs_cold": (warm[0]["cd_mean"] - r["cd_mean"]) / r["cd_mean"],
                "max_rel_diff_per_offset": float(np.max(np.abs(np.asarray(warm[0]["cd_per_offset"]) / r["cd"] - 1))),
                "offsets": "the same as the warm-started point",
            }
            k = np.linspace(0, len(r["t"]) - 1, min(400, len(r["t"]))).astype(int)
            histories[f"{ax0}_{a.check_cold:g}_cold"] = {
                "t": r["t"][k].tolist(),
                "cd": r["cd_history_mean"][k].tolist(),
            }
            fin = r["cd_history_mean"][-1]
            settle = {}
            for tol in (0.01, 0.003, 0.001):
                bad = np.nonzero(np.abs(r["cd_history_mean"] / fin - 1) > tol)[0]
                settle[f"t_within_{tol:g}"] = float(r["t"][bad[-1] + 1]) if len(bad) else 0.0
            check["cold_settling_time_D_over_U"] = settle
            print(
                f"time check at d_p/dx = {a.check_cold:g}: cold {r['cd_mean']:.4f} (t = {r['t_end']:.1f}) vs "
                f"warm {warm[0]['cd_mean']:.4f}: {100 * check['rel_diff_warm_vs_cold']:+.3f} %; "
                f"settling {settle}",
                flush=True,
            )
    wall_total = time.perf_counter() - t_start
    hs = {ax: hs_projected(a.re, ax) for ax in axes}
    err_block = []
    for axis in axes:
        pa = [p for p in points if p["axis"] == axis]
        if not pa:
            continue
        fin = max(pa, key=lambda p: p["dp_over_dx"])
        for p in pa:
            err_block.append(
                {
                    "axis": axis,
                    "dp_over_dx": p["dp_over_dx"],
                    "wall_s": p["wall_s"],
                    "abs_error_vs_finest": abs(p["cd_mean"] - fin["cd_mean"]),
                    "rel_error_vs_finest": abs(p["cd_mean"] - fin["cd_mean"]) / fin["cd_mean"],
                    "finest_dp_over_dx": fin["dp_over_dx"],
                }
            )
    out = {
        "case": "fig07_drag_vs_resolution",
        "quick": a.quick,
        "reynolds": a.re,
        "reynolds_basis": "U D / nu, D = cylinder diameter",
        "channel": {
            "shape": "cylinder L = D",
            "lateral": "slip (free-slip walls)",
            "inlet": "uniform U, z = 0",
            "outlet": "pressure, z = length",
            **{k + "_D": v for k, v in geo.items()},
            "blockage_along": (math.pi / 4) / geo["width"] ** 2,
            "blockage_across": 1.0 / geo["width"] ** 2,
        },
        "t_end": {"cold_start": t_cold, "warm_start": None if a.cold else t_warm, "unit": "D/U"},
        "time_stepping": "cold start for every point"
        if a.cold
        else "grid sequencing: coarsest from uniform flow, finer from the interpolated coarser field",
        "averaging": "last 30 % of each run, per offset; mean and sample std over the batch",
        "holzer_sommerfeld": hs,
        "wall_s_total": wall_total,
        "device": str(jax.devices()[0]),
        "points": points,
        "time_convergence_check": check,
        "error_vs_run_time": err_block,
        "histories": histories,
    }
    with open(os.path.join(a.out, "fig07.json"), "w") as fh:
        json.dump(out, fh, indent=1)
    plot(out, a.out)
    print(f"wrote {a.out}/fig07.json, fig07.png, fig07_error_vs_time.png; total {wall_total:.1f} s")


def plot(out, folder):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = {"along": "C0", "across": "C3"}
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.axvspan(15, 25, color="0.9", label="plateau region (seed: d_p/Δ ≈ 15–20)")
    for axis, hs in out["holzer_sommerfeld"].items():
        pa = sorted([p for p in out["points"] if p["axis"] == axis], key=lambda p: p["dp_over_dx"])
        if not pa:
            continue
        x = [p["dp_over_dx"] for p in pa]
        ax.errorbar(
            x,
            [p["cd_mean"] for p in pa],
            yerr=[p["cd_std"] for p in pa],
            marker="o",
            capsize=3,
            color=colors[axis],
            label=f"IBM, axis {axis} (mean ± std of {pa[0]['batch']} offsets)",
        )
        ax.axhline(
            hs["cd_projected"],
            color=colors[axis],
            ls="--",
            lw=1,
            label=f"Hölzer–Sommerfeld, {axis}: {hs['cd_projected']:.3f}",
        )
    ax.set_xlabel("d_p / Δ")
    ax.set_ylabel("C_D (projected area, seed eq. 16)")
    ax.set_xlim(4, 25)
    ax.set_title(
        f"Fixed L = D cylinder, Re = {out['reynolds']:g}, "
        f"{out['channel']['width_D']:g}D × {out['channel']['width_D']:g}D × "
        f"{out['channel']['length_D']:g}D slip channel",
        fontsize=9,
    )
    lo = min(
        min(h["cd_projected"] for h in out["holzer_sommerfeld"].values()),
        min(p["cd_mean"] - p["cd_std"] for p in out["points"]),
    )
    hi = max(p["cd_mean"] + p["cd_std"] for p in out["points"])
    ax.set_ylim(lo - 0.05, hi + 0.25 * (hi - lo))
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    fig.tight_layout()
    fig.savefig(os.path.join(folder, "fig07.png"), dpi=130)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5.6, 4.2))
    for axis in out["holzer_sommerfeld"]:
        e = [p for p in out["error_vs_run_time"] if p["axis"] == axis and p["abs_error_vs_finest"] > 0]
        if not e:
            continue
        ax.loglog(
            [p["wall_s"] for p in e],
            [p["abs_error_vs_finest"] for p in e],
            "o-",
            color=colors[axis],
            label=f"axis {axis} (vs d_p/Δ = {e[0]['finest_dp_over_dx']:g})",
        )
        for p in e:
            ax.annotate(
                f"{p['dp_over_dx']:g}",
                (p["wall_s"], p["abs_error_vs_finest"]),
                fontsize=7,
                xytext=(3, 3),
                textcoords="offset points",
            )
    ax.set_xlabel("wall time per point (s, batch of offsets, compile included)")
    ax.set_ylabel("|C_D − C_D(finest)|")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(folder, "fig07_error_vs_time.png"), dpi=130)
    plt.close(fig)


if __name__ == "__main__":
    main()
