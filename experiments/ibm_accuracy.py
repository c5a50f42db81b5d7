"""The IBM's error against run time at d_p/Δ = 4–12, for each forcing (issue 32).

    python experiments/ibm_accuracy.py [--cases arrays,sphere,rotating] [--forcings kajishima,sharpened]
        [--resolutions 4,6,8,12] [--resume] [--out experiments/out]

Cases and references:
- ``arrays``: Stokes flow through simple cubic arrays of spheres across Zick & Homsy's (1982) Table 2,
  c = 0.027–0.45 (``ibmdem_jax.studies.stokes_array``; K averaged over three sub-cell offsets, its
  range over them reported as ``spread``);
- ``sphere``: the validation's fixed sphere (periodic 6D box, 9D at Re = 20) at Re = 20, 100, 300
  against body-fitted DNS: Dennis & Walker (1971) C_D = 2.73 at Re = 20, Johnson & Patel (1999)
  1.087 at 100 and 0.656 at 300 (the periodic box's blockage adds ≈ +2–4 %, so a converged IBM sits
  that much above them);
- ``rotating``: the sphere spinning in a closed 3D cube at Re = ωa²/ν = 0.025 against the Stokes torque
  with the container correction (``validation.ibm.rotating_reference``).
Every point is written to ``<out>/ibm_accuracy.json`` as it finishes; ``--resume`` skips the points
already there. A progress bar counts the points. The figure ``ibm_accuracy.png`` plots |error|
against wall seconds per case, one line per forcing and flow.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

SPHERE_REF = {
    20: (2.73, "Dennis & Walker 1971"),
    100: (1.087, "Johnson & Patel 1999"),
    300: (0.656, "Johnson & Patel 1999"),
}
ARRAY_C = (0.027, 0.064, 0.125, 0.216, 0.343, 0.45)


def run_point(case: str, forcing: str, param: float, n: int) -> dict:
    """One (case, forcing, flow parameter, d_p/Δ) point: value, reference, relative error, wall s."""
    if case == "arrays":
        from ibmdem_jax.studies.stokes_array import array_drag

        r = array_drag(param, n, forcing)
        return {
            "value": r["K"],
            "reference": r["K_ref"],
            "error": r["error"],
            "spread": r["K_spread"] / r["K_ref"],
            "dp_over_dx_actual": r["dp_over_dx"],
            "wall_s": r["wall_s"],
            "steps": r["steps"],
        }
    if case == "sphere":
        from ibmdem_jax.validation.ibm import sphere_drag

        cd, info = sphere_drag(int(param), dp_over_dx=n, forcing=forcing)
        ref = SPHERE_REF[int(param)][0]
        return {
            "value": cd,
            "reference": ref,
            "error": cd / ref - 1.0,
            "wall_s": info["wall_s"],
            "steps": info["steps"],
        }
    if case == "rotating":
        from ibmdem_jax.validation.ibm import rotating_reference, rotating_sphere_torque

        t, tz, wall, steps = rotating_sphere_torque(dp_over_dx=n, forcing=forcing)
        value = float(tz[t >= 0.8 * t[-1]].mean())
        ref = rotating_reference()
        return {"value": value, "reference": ref, "error": value / ref - 1.0, "wall_s": wall, "steps": steps}
    raise ValueError(f"case {case!r}; allowed: arrays, sphere, rotating")


def params_of(case: str) -> tuple:
    return {"arrays": ARRAY_C, "sphere": tuple(SPHERE_REF), "rotating": (0.025,)}[case]


def key(case, forcing, param, n) -> str:
    return f"{case}/{forcing}/{param:g}/{n}"


def plot(points: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = sorted({p["case"] for p in points.values()})
    fig, axes = plt.subplots(1, len(cases), figsize=(4.6 * len(cases), 3.8), squeeze=False)
    style = {"kajishima": "--", "sharpened": "-"}
    for ax, case in zip(axes[0], cases):
        params = sorted({p["param"] for p in points.values() if p["case"] == case})
        for i, param in enumerate(params):
            for forcing in sorted({p["forcing"] for p in points.values()}):
                pts = sorted(
                    (p for p in points.values() if (p["case"], p["param"], p["forcing"]) == (case, param, forcing)),
                    key=lambda p: p["dp_over_dx"],
                )
                if not pts:
                    continue
                ax.loglog(
                    [p["wall_s"] for p in pts],
                    [max(abs(p["error"]), 1e-3) for p in pts],
                    "o" + style.get(forcing, ":"),
                    color=f"C{i}",
                    label=f"{param:g} {forcing}",
                )
                for p in pts:
                    ax.annotate(str(p["dp_over_dx"]), (p["wall_s"], max(abs(p["error"]), 1e-3)), fontsize=6)
        ax.axhline(0.05, color="k", lw=0.6, ls=":")
        ax.set_title(
            {"arrays": "Stokes SC arrays (c)", "sphere": "fixed sphere (Re)", "rotating": "rotating sphere"}[case]
        )
        ax.set_xlabel("wall s (2 CPU cores)")
        ax.set_ylabel("|relative error| (labels: d_p/Δ)")
        ax.legend(fontsize=6, ncol=2)
    fig.suptitle("IBM error against run time: Kajishima (dashed) and sharpened (solid) forcing", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n")[0], epilog=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--cases", default="arrays,sphere,rotating", help="comma list of arrays, sphere, rotating")
    ap.add_argument("--forcings", default="kajishima,sharpened", help="names of ibm.volume_fraction.FORCINGS")
    ap.add_argument("--resolutions", default="4,6,8,12", help="requested d_p/Δ")
    ap.add_argument("--params", default="", help="restrict the flows: array solid fractions or Reynolds numbers")
    ap.add_argument("--resume", action="store_true", help="keep the points already in the JSON file")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "out"))
    a = ap.parse_args(argv)
    from tqdm.auto import tqdm

    os.makedirs(a.out, exist_ok=True)
    path = os.path.join(a.out, "ibm_accuracy.json")
    points = json.load(open(path))["points"] if a.resume and os.path.exists(path) else {}
    only = {float(x) for x in a.params.split(",") if x}
    todo = [
        (case, forcing, param, int(n))
        for case in a.cases.split(",")
        for param in params_of(case)
        if not only or param in only
        for n in a.resolutions.split(",")
        for forcing in a.forcings.split(",")
    ]
    todo = [t for t in todo if key(*t) not in points]
    for case, forcing, param, n in tqdm(todo, desc="ibm accuracy", file=sys.stderr):
        r = run_point(case, forcing, param, n)
        points[key(case, forcing, param, n)] = {"case": case, "forcing": forcing, "param": param, "dp_over_dx": n, **r}
        with open(path, "w") as f:
            json.dump({"case": "ibm-accuracy", "points": points}, f, indent=1)
    plot(points, os.path.join(a.out, "ibm_accuracy.png"))
    table = {k: f"{100 * p['error']:+.1f}% ({p['wall_s']:.0f} s)" for k, p in sorted(points.items())}
    print(json.dumps(table, indent=1))


if __name__ == "__main__":
    main()
