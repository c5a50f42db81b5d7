"""Fixed sphere at the bed's particle Reynolds numbers: C_D against d_p/Δ and run time.

    python experiments/sphere_drag_high_re.py [--re 100,300,500] [--resolutions 5,8,12,16]
        [--t-end 20] [--out experiments/out]

Why: the frozen packing's pressure drop at 1 m/s is ≈ 2× Ergun's (README, docs/bed.md) and its pore
Reynolds number is ≈ 1,500, while the IBM validation cases stop at Re = 100. This sweep asks whether
the diffuse-interface IBM gets the drag of an isolated particle right at Re = 300–500 (the wake is
unsteady above Re ≈ 280) and how fast it converges: the boundary layer δ/D ~ Re^-1/2 is 0.06 D at
Re = 300 and 0.045 D at 500, under one cell below d_p/Δ ≈ 20.

Set-up: the validation's Re = 100 channel (``ibm-sphere-drag-re100``: nondimensional D = U = ρ = 1,
periodic 6D × 6D cross-section, 12D long, sphere 4D downstream of the uniform inlet, per-step
Kajishima forcing, adaptive CFL 0.4 step), run ``--t-end`` D/U from uniform flow; C_D (seed eq. 16
on π/4) is averaged over the second half, its standard deviation there is the shedding amplitude.
Reference: Schiller–Naumann (VALIDATION.md, Re < 1000); the 6D periodic box adds ≈ +2–4 %
(blockage 2.2 %). Writes sphere_drag_high_re.{json,png}: C_D / C_D,SN against d_p/Δ per Re and the
relative error against wall seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ibmdem_jax.studies.fixed_particle import Channel, mean_drag  # noqa: E402
from ibmdem_jax.validation.ibm import schiller_naumann  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--re", default="100,300,500")
    ap.add_argument("--resolutions", default="5,8,12,16")
    ap.add_argument("--t-end", type=float, default=20.0, help="simulated D/U per point")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "out"))
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    points = []
    for re in [float(x) for x in a.re.split(",")]:
        for n in [int(x) for x in a.resolutions.split(",")]:
            ch = Channel(n, re, "sphere", width=6.0, length=12.0, upstream=4.0, lateral="periodic")
            cd, info = mean_drag(ch, t_end=a.t_end, window=0.5)
            hist = info["cd_history"][0]
            late = info["t"] >= 0.5 * info["t"][-1]
            ref = schiller_naumann(re)
            points.append(
                {
                    "re": re,
                    "dp_over_dx": n,
                    "cd": float(cd[0]),
                    "cd_sn": ref,
                    "cd_over_sn": float(cd[0] / ref),
                    "cd_std": float(hist[late].std()),
                    "wall_s": info["wall_s"],
                    "steps": info["steps"],
                    "cells": info["cells"],
                }
            )
            print(json.dumps(points[-1]), file=sys.stderr, flush=True)
    os.makedirs(a.out, exist_ok=True)
    result = {
        "case": "sphere-drag-high-re",
        "t_end": a.t_end,
        "averaging": "second half",
        "box": "periodic 6D x 6D, 12D long, sphere at 4D",
        "points": points,
        "wall_s_total": time.perf_counter() - t0,
    }
    with open(os.path.join(a.out, "sphere_drag_high_re.json"), "w") as f:
        json.dump(result, f, indent=1)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    for i, re in enumerate(sorted({p["re"] for p in points})):
        pts = [p for p in points if p["re"] == re]
        ax[0].errorbar(
            [p["dp_over_dx"] for p in pts],
            [p["cd_over_sn"] for p in pts],
            [p["cd_std"] / p["cd_sn"] for p in pts],
            fmt="o-",
            color=f"C{i}",
            label=f"Re = {re:g}",
        )
        ax[1].loglog([p["wall_s"] for p in pts], [abs(p["cd_over_sn"] - 1) for p in pts], "o-", color=f"C{i}")
        for p in pts:
            ax[1].annotate(str(p["dp_over_dx"]), (p["wall_s"], abs(p["cd_over_sn"] - 1)), fontsize=7)
    ax[0].axhline(1.0, color="k", ls="--", lw=0.8)
    ax[0].axhspan(1.02, 1.04, color="0.85", label="6D box blockage")
    ax[0].set_xlabel("d_p/Δ"), ax[0].set_ylabel("C_D / Schiller–Naumann"), ax[0].legend(fontsize=8)
    ax[1].set_xlabel(f"wall s ({a.t_end:g} D/U simulated)"), ax[1].set_ylabel("|C_D / C_D,SN − 1|")
    fig.suptitle("fixed sphere, periodic 6D box: IBM drag at the bed's particle Reynolds numbers", fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "sphere_drag_high_re.png"), dpi=120)
    print(
        json.dumps(
            {k: v for k, v in result.items() if k != "points"}
            | {"cd_over_sn": {f"re{p['re']:g}_dp{p['dp_over_dx']}": round(p["cd_over_sn"], 4) for p in points}},
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
