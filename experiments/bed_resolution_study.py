"""Error against run time for the fluidized bed: bed height and dominant Δp frequency against d_p/Δ.

    python experiments/bed_resolution_study.py RUN.h5 [RUN.h5 ...] [--t0 0.5] [--t1 2.0]
    python experiments/bed_resolution_study.py --run 4,6,8 [--t-end 2.06] [--dir experiments/out/bed_resolution]

Each run is the H0 = 50 mm bed at u_s = 2.8 m/s (``experiments/bed_h50_cpu.toml``) at one d_p/Δ;
``--run`` makes the missing ones first (``ibmdem run ... --set fluid.cells_per_diameter=N --set
time.end=T``; hours per point at d_p/Δ >= 8 on 2 CPU cores). Over the common window [t0, t1] every
run gives (``bed_report.window_summary``): the mean bed height H̄ = ⟨2⟨z⟩⟩ with its temporal std
and block standard error (0.5 s blocks), the dominant Δp frequency as the least-squares sinusoid
(``analysis.sinusoid_frequency``; a Welch peak over 1.5 s has 1.3 Hz bins) with its values on the
window's two halves, Δp / bed weight, the gas torque's mean power on the spin ⟨T_f · ω⟩ (seed
Fig. 16: its sign says whether the fluid torque raises mean |ω|) with its block standard error, and the
wall time per simulated second (the run file's ``wall_s_total``; for a run cut short, the span of its
file times, marked ``wall_estimated``). The "error" of each quantity is its difference from the
finest run's. Writes ``<out>/bed_resolution.json`` and ``bed_resolution.png`` (values against d_p/Δ
with the statistical bars, and the differences against wall time per simulated second).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import subprocess
import sys

import h5py
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ibmdem_jax.report import bed as bed_report  # noqa: E402

SCENE = ROOT / "experiments" / "bed_h50_cpu.toml"


def _file_span_s(path) -> float | None:
    """Wall seconds from the file's creation stamp to its last write (a run that was cut short)."""
    with h5py.File(path, "r") as f:
        created = f.attrs.get("created")
    if created is None:
        return None
    t0 = datetime.datetime.fromisoformat(str(created)).timestamp()
    return os.path.getmtime(path) - t0


def point(path, t0: float, t1: float) -> dict:
    p = bed_report.window_summary(path, t0, t1)
    p["wall_estimated"] = p["wall_s"] is None
    if p["wall_estimated"]:
        span = _file_span_s(path)
        p["wall_s"] = span
        p["wall_s_per_sim_s"] = None if span is None else span / p["t_end_s"]
    return p


def make_runs(resolutions, t_end: float, out_dir: pathlib.Path) -> list[pathlib.Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for n in resolutions:
        path = out_dir / f"bed_h50_dp{n}_t{t_end:g}.h5"
        if not path.is_file():
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "ibmdem_jax.cli",
                    "run",
                    str(SCENE),
                    "--out",
                    str(path),
                    "--set",
                    f"fluid.cells_per_diameter={n}",
                    "--set",
                    f"time.end={t_end}",
                    "--set",
                    "output.fields_every=0",
                ],
                check=True,
                cwd=ROOT,
            )
        paths.append(path)
    return paths


def plot(points: list[dict], fn: pathlib.Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.array([p["cells_per_diameter"] for p in points])
    H = np.array([1e3 * p["bed_height_mean_m"] for p in points])
    Hs = np.array([1e3 * p["bed_height_stderr_m"] for p in points])
    f = np.array([p.get("sinusoid_frequency_hz", np.nan) for p in points])
    df = np.array(
        [
            abs(np.diff(p["sinusoid_frequency_halves_hz"])[0]) if "sinusoid_frequency_halves_hz" in p else np.nan
            for p in points
        ]
    )  # spread between the window's halves
    fw = np.array([p.get("dominant_frequency_hz", np.nan) for p in points])
    dpw = np.array([p["dp_over_weight"] for p in points])
    dpws = np.array([p["dp_over_weight_stderr"] for p in points])
    wall = np.array([np.nan if p["wall_s_per_sim_s"] is None else p["wall_s_per_sim_s"] for p in points])
    pw = np.array([1e6 * p.get("fluid_torque_power_w", np.nan) for p in points])
    pws = np.array([1e6 * p.get("fluid_torque_power_stderr_w", np.nan) for p in points])
    fig, ax = plt.subplots(1, 5, figsize=(20, 3.6))
    ax[0].errorbar(n, H, yerr=Hs, marker="o", capsize=3)
    ax[0].set_xlabel("d_p/Δ"), ax[0].set_ylabel("mean bed height H̄ (mm)")
    ax[1].errorbar(n, f, yerr=0.5 * df, marker="o", capsize=3, label="least-squares sinusoid")
    ax[1].plot(n, fw, "s", mfc="none", label="Welch peak (bin-limited)")
    ax[1].set_xlabel("d_p/Δ"), ax[1].set_ylabel("dominant Δp frequency (Hz)"), ax[1].legend(fontsize=7)
    ax[2].errorbar(n, dpw, yerr=dpws, marker="o", capsize=3)
    ax[2].axhline(1.0, color="k", ls="--", lw=0.8)
    ax[2].set_xlabel("d_p/Δ"), ax[2].set_ylabel("mean Δp / bed weight")
    ax[4].errorbar(n, pw, yerr=pws, marker="o", capsize=3)
    ax[4].axhline(0.0, color="k", ls="--", lw=0.8)
    ax[4].set_xlabel("d_p/Δ"), ax[4].set_ylabel("⟨T_f · ω⟩ per particle (µW)")
    ref = int(np.argmax(n))
    for y, _err, lab in ((H, Hs, "|H̄ − H̄_finest| (mm)"), (f, 0.5 * df, "|f − f_finest| (Hz)")):
        others = np.arange(len(n)) != ref
        ax[3].plot(wall[others], np.abs(y - y[ref])[others], "o-", label=lab)
    for k in range(len(n)):
        if np.isfinite(wall[k]):
            ax[3].annotate(f"{n[k]}", (wall[k], 0), textcoords="offset points", xytext=(0, 4), fontsize=7)
    ax[3].set_xscale("log"), ax[3].set_xlabel("wall s per simulated s (2 CPU cores)")
    ax[3].set_ylabel(f"difference from d_p/Δ = {n[ref]}"), ax[3].legend(fontsize=7)
    t0, t1 = points[0]["t0_s"], points[0]["t1_s"]
    fig.suptitle(
        f"H0 = 50 mm bed, u_s = 2.8 m/s: window {t0:.2f}–{t1:.2f} s (bars: block standard error; "
        f"frequency: half the spread between the window's halves)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(fn, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="*", help="coupled run files (one per d_p/Δ)")
    ap.add_argument("--run", default="", help="d_p/Δ values to run first when missing, e.g. 4,6,8")
    ap.add_argument("--t-end", type=float, default=2.06, help="simulated time of the runs made with --run, s")
    ap.add_argument("--dir", default="experiments/out/bed_resolution", help="where --run writes its runs")
    ap.add_argument("--t0", type=float, default=0.5, help="window start, s (after the start-up plug)")
    ap.add_argument("--t1", type=float, default=2.0, help="window end, s (common to all runs)")
    ap.add_argument("--out", default="experiments/out")
    a = ap.parse_args(argv)
    paths = [pathlib.Path(p) for p in a.runs]
    if a.run:
        paths += make_runs([int(x) for x in a.run.split(",")], a.t_end, ROOT / a.dir)
    if not paths:
        ap.error("give run files or --run")
    points = sorted((point(p, a.t0, a.t1) for p in paths), key=lambda p: p["cells_per_diameter"])
    short = [p["run"] for p in points if p["t1_s"] < a.t1 - 0.01]
    if short:
        print(f"warning: runs end before t1 = {a.t1} s: {short}", file=sys.stderr)
    ref = points[-1]
    for p in points:
        p["bed_height_diff_m"] = p["bed_height_mean_m"] - ref["bed_height_mean_m"]
        if "sinusoid_frequency_hz" in p and "sinusoid_frequency_hz" in ref:
            p["frequency_diff_hz"] = p["sinusoid_frequency_hz"] - ref["sinusoid_frequency_hz"]
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {
        "case": "bed-resolution-study",
        "window_s": [a.t0, a.t1],
        "reference_cells_per_diameter": ref["cells_per_diameter"],
        "points": points,
    }
    (out / "bed_resolution.json").write_text(json.dumps(result, indent=1))
    plot(points, out / "bed_resolution.png")
    print(json.dumps(result, indent=1))
    print(f"wrote {out / 'bed_resolution.json'} and {out / 'bed_resolution.png'}", file=sys.stderr)


if __name__ == "__main__":
    main()
