"""bed-resolution benchmark: error against run time of the bed's flow resistance over d_p/Δ.

    python benchmarks/bed_resolution.py [--json] [--quick] [--resolutions 4,5,6,8,10] [--u 1.0]

The frozen H0 = 50 mm packing (``ibmdem_jax.studies.packed_bed.frozen_bed``: the poured cylinders held
fixed, gas at ``--u`` m/s through the bed box, 0.05 s simulated) at each d_p/Δ: the mean pressure
drop, the wall time, and |Δp − Δp_ref| / Δp_ref with Δp_ref the finest point's value (and its
Richardson extrapolation from the two finest points, order 1, reported alongside), and the interior
pressure gradient against Ergun's at the interior voidage (``interior_over_ergun``, the
``packed_bed`` module doc: no entrance/exit or loose top layer). This is the bed
observable a CPU can converge: the fluidized bed's height and dominant frequency need ≥ 4 s per
point (≈ 40 min at d_p/Δ = 5, hours beyond), see the README. ``--quick``: d_p/Δ = 4, 5, 6, 8.
Writes benchmarks/out/bed_resolution.{json,png}; prints the JSON envelope.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ibmdem_jax.scene import runfile as io  # noqa: E402
from ibmdem_jax.studies.packed_bed import ensure_packing, ergun_pressure_drop, frozen_bed  # noqa: E402
from benchmarks import report  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="d_p/Δ = 4, 5, 6, 8")
    ap.add_argument("--resolutions", default="4,5,6,8,10")
    ap.add_argument("--u", type=float, default=1.0, help="superficial velocity, m/s")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "out"))
    a = ap.parse_args(argv)
    res = [4, 5, 6, 8] if a.quick else [int(x) for x in a.resolutions.split(",")]
    pk = io.read_final_frame(ensure_packing("pour_h50"))
    t_start = time.perf_counter()
    pts = []
    for n in res:
        r = frozen_bed(pk, n, a.u, 0.05)
        pts.append(
            {
                "dp_over_dx": n,
                "dp_pa": r["dp_mean_pa"],
                "wall_s": r["wall_s"],
                "steps": r["steps"],
                "cells": r["cells"],
                "interior_gradient_pa_m": r["interior_gradient_pa_m"],
                "interior_ergun_pa_m": r["interior_ergun_pa_m"],
                "interior_voidage": r["interior_voidage"],
                "interior_over_ergun": r["interior_gradient_pa_m"] / r["interior_ergun_pa_m"],
            }
        )
        if not a.json:
            print(f"d_p/dx = {n}: {pts[-1]}", file=sys.stderr)
    ref = pts[-1]["dp_pa"]
    (n1, p1), (n2, p2) = [(p["dp_over_dx"], p["dp_pa"]) for p in pts[-2:]]
    extrap = p2 + (p2 - p1) * n1 / (n2 - n1)  # first order in Δ: p(Δ) = p0 + c Δ
    ergun = ergun_pressure_drop(a.u, pk)
    metrics = {
        "ergun_pa": {"value": ergun, "unit": "Pa"},
        "extrapolated_dp_pa": {"value": extrap, "unit": "Pa"},
        "extrapolated_over_ergun": {"value": extrap / ergun, "unit": "1"},
    }
    for p in pts:
        n = p["dp_over_dx"]
        p["error_vs_finest"] = abs(p["dp_pa"] - ref) / ref
        p["error_vs_extrapolated"] = abs(p["dp_pa"] - extrap) / extrap
        metrics[f"dp_pa_dp{n}"] = {"value": p["dp_pa"], "unit": "Pa"}
        metrics[f"wall_s_dp{n}"] = {"value": p["wall_s"], "unit": "s"}
        metrics[f"error_vs_extrapolated_dp{n}"] = {"value": p["error_vs_extrapolated"], "unit": "1"}
        metrics[f"interior_over_ergun_dp{n}"] = {"value": p["interior_over_ergun"], "unit": "1"}
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "bed_resolution.json"), "w") as f:
        json.dump({"u_s": a.u, "ergun_pa": ergun, "extrapolated_dp_pa": extrap, "points": pts}, f, indent=1)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ax[0].plot([p["dp_over_dx"] for p in pts], [p["dp_pa"] for p in pts], "o-", label="frozen packing")
    ax[0].axhline(extrap, color="C0", ls=":", label=f"extrapolated {extrap:.0f} Pa")
    ax[0].axhline(ergun, color="k", ls="--", label=f"Ergun {ergun:.0f} Pa")
    ax[0].set_xlabel("d_p/Δ"), ax[0].set_ylabel("Δp (Pa)"), ax[0].legend(fontsize=8)
    ax[1].loglog([p["wall_s"] for p in pts[:-1]], [p["error_vs_extrapolated"] for p in pts[:-1]], "o-")
    for p in pts[:-1]:
        ax[1].annotate(f"{p['dp_over_dx']}", (p["wall_s"], p["error_vs_extrapolated"]), fontsize=8)
    ax[1].set_xlabel("wall s (0.05 s simulated)"), ax[1].set_ylabel("|Δp − Δp_extrap| / Δp_extrap")
    fig.suptitle(f"frozen H0 = 50 mm packing, u_s = {a.u} m/s: error against run time", fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "bed_resolution.png"), dpi=120)
    out = report.result("bed-resolution", metrics, t_start)
    print(json.dumps(out) if a.json else json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
