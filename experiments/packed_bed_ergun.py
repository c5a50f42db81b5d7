"""Pressure drop of the frozen H0 = 50 mm packing against Ergun: a velocity sweep at several grid
resolutions (the rising branch of the bed's Δp(u_s) curve, seed's U_mf measurement).

    python experiments/packed_bed_ergun.py [--u 0.01,0.1,0.3,0.6,1.0,1.4] [--dp 5,8] [--relax]
                                           [--packing pour_h50.h5]

The poured packing (``ibmdem run experiments/pour_h50.toml --out pour_h50.h5``) is held fixed
(prescribed kinematics: no DEM, so the bed cannot lift) in the bed box (150 × 20 × 300 mm, no-slip
side walls, 10 mm plenum below the distributor z = 0, uniform inlet ramped to ``--u`` over 10 ms,
pressure outlet), air at 20 °C. Δp = ⟨p⟩(bottom cell layer) − ⟨p⟩(z = 0.2 m), time-averaged over
the last 30 % of the run (t_end = 0.05 s / u_s in m/s, clipped to [0.05, 1] s: the slow flows need
longer to settle), minus the gas's hydrostatic head; compared with Ergun's
150 μ (1−ε)² u / (ε³ (φ d_v)²) + 1.75 ρ (1−ε) u² / (ε³ φ d_v) times the bed height H = 2⟨z⟩, with
ε = 1 − N V / (A H) the packing's own voidage, d_v = 11.447 mm, φ = 0.874, and with Ergun's
gradient integrated over the grid's own layer voidage ε(z) = 1 − ⟨α⟩_xy (the packing is far from
uniform: walls, floor and a ragged top). A fit Δp = a u + b u² over the sweep gives the viscous and
inertial coefficients (a/a_Ergun, b/b_Ergun) and the velocity at which the packed bed's Δp reaches
the bed weight per area — the U_mf of this resolution, compared with Wen–Yu. Writes
experiments/out/packed_bed_ergun.{json,png}. This is the measurement behind the bed issue's
"below U_mf the pressure drop is within 15 % of Ergun" check, and shows how it moves with d_p/Δ.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ibmdem_jax.report import analysis
from ibmdem_jax.scene import runfile as io  # noqa: E402
from ibmdem_jax.studies.packed_bed import (
    D_V,
    MU,
    PHI,
    RHO,
    RHO_P,
    bed_weight,
    crossing,
    ergun_coefficients,
    fit_quadratic,
    frozen_bed,
    packing_voidage,
    settle_time,
)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--u", default="0.01,0.1,0.3,0.6,1.0,1.4", help="superficial velocities, m/s (below U_mf = 1.8)")
    ap.add_argument("--dp", default="5,8", help="resolutions d_p/Δ")
    ap.add_argument("--t-end", type=float, default=0.0, help="simulated time per point, s (0: 0.05/u_s in [0.05, 1])")
    ap.add_argument("--packing", default="pour_h50.h5")
    ap.add_argument("--ramp", type=float, default=0.75, help="IBM ramp width, cells")
    ap.add_argument(
        "--relax",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="time-consistent forcing (IbmStatic.relax_dt, as the bed scenes; --no-relax: per-step)",
    )
    ap.add_argument("--out", default="experiments/out")
    a = ap.parse_args(argv)
    packing = io.read_final_frame(a.packing)
    N = len(packing["position"])
    eps, H = packing_voidage(packing)
    weight = bed_weight(N)
    us = [float(u) for u in a.u.split(",")]
    a_erg, b_erg = ergun_coefficients(packing)
    umf_wen_yu = float(analysis.wen_yu_umf(D_V, RHO_P, RHO, MU))
    out = {
        "case": "packed_bed_ergun",
        "ibm_ramp_cells": a.ramp,
        "relax": a.relax,
        "bed_height_m": H,
        "voidage": eps,
        "n_particles": N,
        "bed_weight_pa": weight,
        "ergun_a_pa_s_per_m": a_erg,
        "ergun_b_pa_s2_per_m2": b_erg,
        "umf_wen_yu_m_s": umf_wen_yu,
        "umf_ergun_m_s": crossing(a_erg, b_erg, weight),
        "resolutions": [],
    }
    for n in (int(v) for v in a.dp.split(",")):
        pts = [
            frozen_bed(packing, n, u, a.t_end or settle_time(u), alpha_ramp=a.ramp, relax_scale=1.0 if a.relax else 0.0)
            for u in us
        ]
        for p in pts:
            p["ergun_pa"] = float(analysis.ergun_gradient(p["u_s"], eps, D_V, PHI, RHO, MU) * H)
            p["over_ergun"] = p["dp_mean_pa"] / p["ergun_pa"]
            p["over_ergun_layers"] = p["dp_mean_pa"] / p["ergun_layers_pa"]
        ca, cb = fit_quadratic(us, [p["dp_mean_pa"] for p in pts])
        umf = crossing(ca, cb, weight)
        out["resolutions"].append(
            {
                "dp_over_dx": n,
                "fit_a": ca,
                "fit_b": cb,
                "a_over_ergun": ca / a_erg,
                "b_over_ergun": cb / b_erg,
                "umf_m_s": umf,
                "umf_over_wen_yu": umf / umf_wen_yu,
                "wall_s": float(sum(p["wall_s"] for p in pts)),
                "points": pts,
            }
        )
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "packed_bed_ergun.json"), "w") as f:
        json.dump(out, f, indent=1)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    uu = np.linspace(0, max(2.2, max(us)), 100)
    for r in out["resolutions"]:
        pts = r["points"]
        (line,) = ax[0].plot(
            [p["u_s"] for p in pts],
            [p["dp_mean_pa"] for p in pts],
            "o",
            label=f"d_p/Δ = {r['dp_over_dx']}: U_mf {r['umf_m_s']:.2f} m/s ({r['wall_s']:.0f} s wall)",
        )
        ax[0].plot(uu, r["fit_a"] * uu + r["fit_b"] * uu**2, lw=0.8, color=line.get_color())
        ax[1].plot(pts[-1]["t"], pts[-1]["dp"], label=f"d_p/Δ = {r['dp_over_dx']}, u_s = {pts[-1]['u_s']} m/s")
    ax[0].plot(
        uu, a_erg * uu + b_erg * uu**2, "k--", label=f"Ergun, ε = {eps:.3f}: U_mf {out['umf_ergun_m_s']:.2f} m/s"
    )
    ax[0].axhline(weight, color="gray", ls=":", label=f"bed weight / area {weight:.0f} Pa")
    ax[0].axvline(umf_wen_yu, color="gray", ls="-.", lw=0.8, label=f"Wen–Yu U_mf {umf_wen_yu:.2f} m/s")
    ax[0].set_xlabel("u_s (m/s)"), ax[0].set_ylabel("Δp (Pa)"), ax[0].set_ylim(0, 1.5 * weight)
    ax[0].set_title("frozen H0 = 50 mm packing"), ax[0].legend(fontsize=7)
    ax[1].set_xlabel("t (s)"), ax[1].set_ylabel("Δp (Pa)"), ax[1].set_title("history at the top velocity")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "packed_bed_ergun.png"), dpi=120)
    brief = {k: v for k, v in out.items() if k != "resolutions"}
    brief["resolutions"] = [
        {k: v for k, v in r.items() if k != "points"}
        | {"points": [{k: v for k, v in p.items() if k not in ("t", "dp")} for p in r["points"]]}
        for r in out["resolutions"]
    ]
    print(json.dumps(brief, indent=1))


if __name__ == "__main__":
    main()
