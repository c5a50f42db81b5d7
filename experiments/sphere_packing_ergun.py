"""Random packing of fixed spheres (no walls): the IBM's dense-packing resistance against Ergun and
the lattice-Boltzmann correlation of Beetstra et al. (2007), against d_p/Δ and run time.

    python experiments/sphere_packing_ergun.py [--re 10,666] [--resolutions 8,12,16]
        [--relax-scales 1,4] [--phi 0.56] [--box 4] [--slab 5] [--depth D] [--t-end 15]
        [--out experiments/out]

Why: the bed's frozen cylinder packing (two particles deep between walls) gives ≈ 2.2× Ergun's Δp at
1 m/s (docs/bed.md). This case removes the walls (``--depth`` puts them back, 2 d apart like the
bed), the cylinder shape and the DEM clumps, so it separates what the IBM does in a dense packing
from what that packing does. Re = 666 is the bed's particle Reynolds number at 1 m/s.

Set-up and measurement: ``ibmdem_jax.studies.sphere_packing`` (86 spheres at φ = 0.56 in a 4 d × 4 d,
5 d slab; −dp/dz over the slab interior from the spheres' force, checked by the pressure slope).
``--energy`` adds the steady state's kinetic-energy budget (``sphere_packing.energy_budget``: forcing,
numerical advection, resolved viscous dissipation as fractions of the pressure work).
``--relax-scales`` multiplies the time-consistent forcing's Δt_ref (1 = the bed's default, 0 = the
seed's per-step form): at a finite d_p/Δ the partial cells' relaxation rate sets the answer, and
the spread between scales shows how far from converged a resolution is. Writes
sphere_packing_ergun[_wallsDd].{json,png}.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ibmdem_jax.studies import sphere_packing as sp  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--re", default="10,666")
    ap.add_argument("--resolutions", default="8,12,16")
    ap.add_argument("--relax-scales", default="1,4", help="multiples of the forcing's Δt_ref (0: per-step)")
    ap.add_argument("--phi", type=float, default=0.56, help="nominal solid fraction of the slab")
    ap.add_argument("--box", type=float, default=4.0, help="lateral period L (d)")
    ap.add_argument("--slab", type=float, default=5.0, help="slab thickness H (d)")
    ap.add_argument(
        "--depth",
        type=float,
        default=None,
        help="no-slip walls this many d apart in y instead of the y period (the bed: 2)",
    )
    ap.add_argument("--t-end", type=float, default=15.0, help="simulated d/U per point")
    ap.add_argument(
        "--energy",
        action="store_true",
        help="also the final state's kinetic-energy budget (fractions of the pressure work)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "out"))
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    n = sp.nominal_count(a.phi, a.box, a.slab, a.depth)
    centres = sp.random_packing(n, a.box, a.slab, seed=a.seed, depth=a.depth)
    points = []
    for re in [float(x) for x in a.re.split(",")]:
        for scale in [float(x) for x in a.relax_scales.split(",")]:
            for res in [int(x) for x in a.resolutions.split(",")]:
                points.append(sp.resistance(centres, a.box, a.slab, res, re, a.t_end, a.depth, scale, energy=a.energy))
                print(json.dumps(points[-1]), file=sys.stderr, flush=True)
    os.makedirs(a.out, exist_ok=True)
    tag = "" if a.depth is None else f"_walls{a.depth:g}d"
    result = {
        "case": "sphere-packing-ergun",
        "n_spheres": n,
        "box": a.box,
        "depth": a.depth,
        "slab": a.slab,
        "t_end": a.t_end,
        "points": points,
        "wall_s_total": time.perf_counter() - t0,
    }
    with open(os.path.join(a.out, f"sphere_packing_ergun{tag}.json"), "w") as f:
        json.dump(result, f, indent=1)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    keys = sorted({(p["re"], p["relax_scale"]) for p in points})
    for i, (re, scale) in enumerate(keys):
        pts = [p for p in points if (p["re"], p["relax_scale"]) == (re, scale)]
        label = f"Re {re:g}, Δt_ref × {scale:g}"
        ax[0].plot(
            [p["dp_over_dx"] for p in pts], [p["force_over_beetstra"] for p in pts], "o-", color=f"C{i}", label=label
        )
        ax[1].loglog([p["wall_s"] for p in pts], [abs(p["force_over_beetstra"] - 1) for p in pts], "o-", color=f"C{i}")
    ax[0].axhline(1.0, color="k", ls="--", lw=0.8)
    ax[0].set_xlabel("d_p/Δ"), ax[0].set_ylabel("−dp/dz ÷ Beetstra et al. (2007)"), ax[0].legend(fontsize=7)
    ax[1].set_xlabel(f"wall s ({a.t_end:g} d/U simulated)"), ax[1].set_ylabel("|ratio − 1|")
    fig.suptitle(
        f"{n} fixed spheres, φ = {a.phi:g}" + ("" if a.depth is None else f", walls {a.depth:g} d apart"), fontsize=9
    )
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, f"sphere_packing_ergun{tag}.png"), dpi=120)
    print(
        json.dumps(
            {
                "over_beetstra": {
                    f"re{p['re']:g}_x{p['relax_scale']:g}_dp{p['dp_over_dx']}": round(p["force_over_beetstra"], 3)
                    for p in points
                },
                "over_ergun": {
                    f"re{p['re']:g}_x{p['relax_scale']:g}_dp{p['dp_over_dx']}": round(p["force_over_ergun"], 3)
                    for p in points
                },
            }
        )
    )


if __name__ == "__main__":
    main()
