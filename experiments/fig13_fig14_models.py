"""The seed's Fig. 13 against Fig. 14: the same poured H0 = 50 mm bed at u_s = 2.8 m/s with the
resolved IBM-DEM (d_p/Δ = 5, ``bed_h50_cpu.toml``) and the unresolved point-source CFD-DEM (20 mm
class cells, Gidaspow, ``bed_h50_meso.toml``), the same simulated time.

    python experiments/fig13_fig14_models.py [--end 1.0] [--t0 0.3] [--resume] [--out experiments/out/models]

Runs both scenes with ``ibmdem run`` (``--resume`` continues a run file cut short; a finished run
file is reused), then writes ``models.png`` (the gas vertical velocity across x at two heights, a
quarter and three quarters of the mean bed height, time-averaged after t0 and averaged over y
weighted by the gas fraction: interstitial velocity for both models) and ``models.json`` (per
model: resolution, wall time, mean bed height, Δp over the bed's buoyant weight per area, the
dominant frequency of Δp, mean |ω| per axis, and the profiles). Needs ``pour_h50.h5`` (made when
missing).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys

import h5py
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MODELS = {"resolved": "bed_h50_cpu.toml", "unresolved": "bed_h50_meso.toml"}


def run(name: str, scene: str, out: pathlib.Path, end: float, resume: bool) -> pathlib.Path:
    path = out / f"{name}.h5"
    done = False
    if path.is_file():
        with h5py.File(path) as f:
            done = "time" in f and f["time"].shape[-1] and float(f["time"][-1]) >= end - 1e-6
    if not done:
        cmd = [
            sys.executable,
            "-m",
            "ibmdem_jax.cli",
            "run",
            str(ROOT / "experiments" / scene),
            "--out",
            str(path),
            "--set",
            f"time.end={end}",
            "--set",
            "output.fields_every=25",
        ]
        if resume and path.is_file():
            cmd.append("--resume")
        subprocess.run(cmd, check=True, cwd=ROOT)
    return path


def gas_profiles(path: pathlib.Path, t0: float, heights) -> tuple[np.ndarray, dict]:
    """x centres and, per height, the time- and y-mean interstitial u_z: Σ_y ε u_z / Σ_y ε (the
    resolved run's u is interstitial, ε = 1 − α; the unresolved run stores U = ε u)."""
    with h5py.File(path) as f:
        g = f["fields"]
        origin, spacing, shape = g.attrs["origin"], g.attrs["spacing"], g.attrs["shape"]
        t = g["time"][:]
        sel = np.nonzero(t >= t0)[0]
        w = g["velocity"][sel, 2]  # (snaps, nx, ny, nz) on z faces
        alpha = g["solid_fraction"][sel]
        meso = f.attrs.get("coupled_model", "resolved") == "unresolved"
    # z faces -> cell centres
    lower = np.concatenate([w[..., :1], w[..., :-1]], axis=-1)  # the face below (bottom: the first face)
    wc = 0.5 * (w + lower)
    eps = 1.0 - alpha
    flux = wc if meso else eps * wc
    x = origin[0] + (np.arange(shape[0]) + 0.5) * spacing[0]
    zc = origin[2] + (np.arange(shape[2]) + 0.5) * spacing[2]
    out = {}
    for h in heights:
        k = int(np.argmin(np.abs(zc - h)))
        out[f"{h * 1e3:.0f}mm"] = (flux[..., k].sum(axis=2) / np.maximum(eps[..., k].sum(axis=2), 1e-9)).mean(axis=0)
    return x, out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--end", type=float, default=1.0)
    ap.add_argument("--t0", type=float, default=0.3)
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "experiments" / "out" / "models"))
    args = ap.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from ibmdem_jax.report import bed as bed_report
    from ibmdem_jax.studies.packed_bed import ensure_packing

    ensure_packing("pour_h50")
    paths = {m: run(m, s, out, args.end, args.resume) for m, s in MODELS.items()}
    result = {}
    H = {}
    for m, p in paths.items():
        rep = bed_report.analyse(p, out / m, t0=args.t0, name=m)
        with h5py.File(p) as f:
            a = dict(f.attrs)
        H[m] = rep.get("bed_height_mean_m") or rep.get("bed_height_mean")
        spacing = a.get("coupled_cell_spacing", [a.get("coupled_cell_size", np.nan)] * 3)
        result[m] = {
            "grid_shape": [int(v) for v in a.get("coupled_grid_shape", [])],
            "cell_size_m": float(a.get("coupled_cell_size", np.nan)),
            "cell_spacing_mm": [round(float(h) * 1e3, 2) for h in spacing],
            "wall_s": float(a.get("wall_s_total", a.get("summary_wall_s", np.nan))),
            "report": {k: v for k, v in rep.items() if isinstance(v, (int, float, str, list))},
        }
    h_mean = float(np.nanmean([v for v in H.values() if v])) if any(H.values()) else 0.07
    heights = (0.25 * h_mean, 0.75 * h_mean)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, h in zip(axes, heights):
        for m, p in paths.items():
            x, prof = gas_profiles(p, args.t0, heights)
            key = f"{h * 1e3:.0f}mm"
            ax.plot(
                x * 1e3,
                prof[key],
                "-o" if m == "unresolved" else "-",
                label=f"{m} ({' x '.join(f'{h:.3g}' for h in result[m]['cell_spacing_mm'])} mm cells)",
            )
            result[m].setdefault("gas_uz_profile", {})[key] = {
                "x_mm": (x * 1e3).tolist(),
                "uz": np.asarray(prof[key]).tolist(),
            }
        ax.set_title(f"z = {h * 1e3:.0f} mm (t ≥ {args.t0} s, {args.end} s simulated)")
        ax.set_xlabel("x (mm)")
        ax.axhline(2.8, color="0.7", lw=0.8)
    axes[0].set_ylabel("gas u_z, interstitial (m/s)")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(out / "models.png", dpi=120)
    (out / "models.json").write_text(json.dumps(result, indent=1, default=float))
    print(
        json.dumps(
            {
                m: {k: v for k, v in r.items() if k != "report"} | {"report_keys": list(r["report"])[:12]}
                for m, r in result.items()
            },
            default=float,
        )
    )
    return result


if __name__ == "__main__":
    main()
