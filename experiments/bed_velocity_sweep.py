"""The bed's pressure-drop curve Δp(u_s): the frozen packing's rising branch (from
``experiments/packed_bed_ergun.py``'s JSON) and free (fluidized) beds at higher velocities, the
plateau; U_mf where the rising branch meets the bed weight.

    python experiments/packed_bed_ergun.py --dp 5,8          # the rising branch (≈ 20 min)
    python experiments/bed_velocity_sweep.py [--u 1.8,2.2,2.8] [--t-end 0.6] [--t0 0.3] [--dp 5]

Each free point is the CPU bed scene (``experiments/bed_h50_cpu.toml``, 110 poured cylinders, DEM
free) at ``--u`` for ``--t-end`` s, Δp averaged after ``--t0`` minus the gas head. By default one
run per velocity, each with its own expected gas step and IBM reference step. ``--batched`` runs
both branches as sweeps of ``boundary.inlet_velocity`` instead (``ibmdem run --sweep``: one compile,
one batch each): the frozen packing (``experiments/frozen_packing_h50.toml``, particles fixed, at
``--u-frozen`` for the slowest point's settling time, Δp over its last 30 %) and the free beds. Each
member has its own IBM reference step; the free beds share the 2.8 m/s scene's DEM sub-step
choices (docs/sweeps.md, "Statics shared by all members"). U_mf is then where the batched frozen
branch's a u + b u² fit meets the weight, and ``experiments/out/packed_bed_ergun.json`` is not
needed. Writes experiments/out/bed_velocity_sweep.{json,png}.

    python experiments/bed_velocity_sweep.py --batched [--u-frozen 0.3,0.6,1.0,1.4] [--dp 5]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ibmdem_jax.validation.bed import bed_run, weight_balance  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--u", default="1.8,2.2,2.8", help="superficial velocities of the free beds, m/s")
    ap.add_argument("--t-end", type=float, default=0.6)
    ap.add_argument("--t0", type=float, default=0.3)
    ap.add_argument("--dp", type=int, default=5, help="d_p/Δ of the free beds")
    ap.add_argument("--frozen", default="experiments/out/packed_bed_ergun.json")
    ap.add_argument("--out", default="experiments/out")
    ap.add_argument(
        "--batched",
        action="store_true",
        help="both branches as sweeps (one compile, one batch each); no packed_bed_ergun.json needed",
    )
    ap.add_argument("--u-frozen", default="0.3,0.6,1.0,1.4", help="--batched: velocities of the frozen packing, m/s")
    a = ap.parse_args(argv)
    if a.batched:
        frozen = _frozen_batched(a)
    else:
        with open(a.frozen) as f:
            frozen = json.load(f)
    weight = frozen["bed_weight_pa"]
    free = _batched(a, weight) if a.batched else []
    for u in [] if a.batched else (float(x) for x in a.u.split(",")):
        t0 = time.perf_counter()
        path = bed_run(
            a.t_end, [f"boundary.inlet_velocity={u}", f"fluid.cells_per_diameter={a.dp}", "output.interval=0.002"]
        )
        ratio = weight_balance(path, a.t0)
        free.append({"u_s": u, "dp_pa": ratio * weight, "dp_over_weight": ratio, "wall_s": time.perf_counter() - t0})
        print(free[-1], file=sys.stderr)
    out = {
        "bed_weight_pa": weight,
        "t_end_s": a.t_end,
        "t0_s": a.t0,
        "free_dp_over_dx": a.dp,
        "free": free,
        "batched": a.batched,
        "umf_wen_yu_m_s": frozen["umf_wen_yu_m_s"],
        "umf_ergun_m_s": frozen["umf_ergun_m_s"],
        "umf_frozen": {r["dp_over_dx"]: r["umf_m_s"] for r in frozen["resolutions"]},
        "frozen_batched": frozen["resolutions"] if a.batched else None,
    }
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "bed_velocity_sweep.json"), "w") as f:
        json.dump(out, f, indent=1)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    uu = np.linspace(0, 3.0, 200)
    ax.plot(
        uu,
        frozen["ergun_a_pa_s_per_m"] * uu + frozen["ergun_b_pa_s2_per_m2"] * uu**2,
        "k--",
        lw=0.8,
        label=f"Ergun (packed), U_mf {frozen['umf_ergun_m_s']:.2f} m/s",
    )
    for r in frozen["resolutions"]:
        pts = r["points"]
        (line,) = ax.plot(
            [p["u_s"] for p in pts],
            [p["dp_mean_pa"] for p in pts],
            "o",
            ms=4,
            label=f"frozen packing d_p/Δ = {r['dp_over_dx']}: U_mf {r['umf_m_s']:.2f} m/s",
        )
        ax.plot(uu, r["fit_a"] * uu + r["fit_b"] * uu**2, color=line.get_color(), lw=0.6)
    ax.plot(
        [p["u_s"] for p in free],
        [p["dp_pa"] for p in free],
        "s",
        color="C3",
        label=f"free bed d_p/Δ = {a.dp}, mean over {a.t0}–{a.t_end} s",
    )
    ax.axhline(weight, color="gray", ls=":", label=f"bed weight / area {weight:.0f} Pa")
    ax.axvline(
        frozen["umf_wen_yu_m_s"], color="gray", ls="-.", lw=0.8, label=f"Wen–Yu {frozen['umf_wen_yu_m_s']:.2f} m/s"
    )
    ax.set_xlim(0, 3.0), ax.set_ylim(0, 1.6 * weight)
    ax.set_xlabel("u_s (m/s)"), ax.set_ylabel("Δp (Pa)"), ax.legend(fontsize=7)
    ax.set_title("H0 = 50 mm bed: pressure drop against superficial velocity", fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "bed_velocity_sweep.png"), dpi=120)
    print(json.dumps(out, indent=1))


def _sweep(scene, path, u, t_end, dp) -> float:
    """``ibmdem run scene --sweep boundary.inlet_velocity=u`` to ``t_end``; returns the wall seconds."""
    from ibmdem_jax import cli

    t0 = time.perf_counter()
    rc = cli.main(
        [
            "run",
            str(scene),
            "--out",
            path,
            "--sweep",
            f"boundary.inlet_velocity={u}",
            "--set",
            f"time.end={t_end}",
            "--set",
            f"fluid.cells_per_diameter={dp}",
            "--set",
            "output.interval=0.002",
            "--set",
            "output.fields_every=0",
        ]
    )
    if rc != 0:
        raise SystemExit(f"the batched sweep failed (exit {rc}); see {path}")
    return time.perf_counter() - t0


def _frozen_batched(a) -> dict:
    """The frozen packing's rising branch as one sweep: Δp per member, the a u + b u² fit, U_mf."""
    import h5py
    from ibmdem_jax.report import analysis
    from ibmdem_jax.scene import runfile as io
    from ibmdem_jax.studies.packed_bed import (
        D_V,
        MU,
        RHO,
        RHO_P,
        bed_weight,
        crossing,
        ensure_packing,
        ergun_coefficients,
        fit_quadratic,
        settle_time,
    )

    packing = io.read_final_frame(ensure_packing("pour_h50"))
    weight = bed_weight(len(packing["position"]))
    a_erg, b_erg = ergun_coefficients(packing)
    t_end = max(settle_time(float(u)) for u in a.u_frozen.split(","))
    os.makedirs(a.out, exist_ok=True)
    path = os.path.join(a.out, "bed_velocity_sweep_frozen.h5")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    wall = _sweep(os.path.join(root, "experiments", "frozen_packing_h50.toml"), path, a.u_frozen, t_end, a.dp)
    with h5py.File(path, "r") as f:
        us = [float(u) for u in f["members/boundary.inlet_velocity"][:]]
    pts = [{"u_s": u, "dp_mean_pa": weight_balance(path, 0.7 * t_end, member=b) * weight} for b, u in enumerate(us)]
    ca, cb = fit_quadratic(us, [p["dp_mean_pa"] for p in pts])
    res = {
        "dp_over_dx": a.dp,
        "fit_a": ca,
        "fit_b": cb,
        "umf_m_s": crossing(ca, cb, weight),
        "points": pts,
        "t_end_s": t_end,
        "wall_s": wall,
        "batched": True,
    }
    print({k: v for k, v in res.items() if k != "points"}, pts, file=sys.stderr)
    return {
        "bed_weight_pa": weight,
        "ergun_a_pa_s_per_m": a_erg,
        "ergun_b_pa_s2_per_m2": b_erg,
        "umf_wen_yu_m_s": float(analysis.wen_yu_umf(D_V, RHO_P, RHO, MU)),
        "umf_ergun_m_s": crossing(a_erg, b_erg, weight),
        "resolutions": [res],
    }


def _batched(a, weight) -> list[dict]:
    """The free beds as one sweep through ``ibmdem run`` (the one host loop); Δp/W per member."""
    import h5py
    from ibmdem_jax.studies.packed_bed import ensure_packing
    from ibmdem_jax.validation.bed import BED_SCENE

    ensure_packing("pour_h50")
    os.makedirs(a.out, exist_ok=True)
    path = os.path.join(a.out, "bed_velocity_sweep_members.h5")
    wall = _sweep(BED_SCENE, path, a.u, a.t_end, a.dp)
    free = []
    with h5py.File(path, "r") as f:
        us = f["members/boundary.inlet_velocity"][:]
    for b, u in enumerate(us):
        ratio = weight_balance(path, a.t0, member=b)
        free.append({"u_s": float(u), "dp_pa": ratio * weight, "dp_over_weight": ratio, "wall_s": wall / len(us)})
        print(free[-1], file=sys.stderr)
    return free


if __name__ == "__main__":
    main()
