"""Seed Fig. 16: mean particle |ω| per axis with and without the fluid torque, from two bed runs.

    ibmdem run experiments/bed_h50_cpu.toml --out bed.h5 --set time.end=1.0 --set output.interval=0.002
    ibmdem run experiments/bed_h50_cpu.toml --out bed_notorque.h5 --set time.end=1.0 \\
        --set output.interval=0.002 --set fluid.fluid_torque=false
    python experiments/fig16_rotation.py bed.h5 bed_notorque.h5 [--t0 0.3]

w_avg,k(t) = mean over particles of |ω_k| (the seed's definition); the time mean after ``--t0``
is compared between the two runs over the same window [--t0, --t1], with standard errors from
0.25 s block means. ``fluid_torque_power_w`` (run with the torque) is the mean over particles and time
of T_f · ω: > 0 means the gas torque spins the particles up on average (|ω| larger with it), < 0
that it damps them. Writes
experiments/out/fig16.{png,json}.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import h5py
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ibmdem_jax.report import analysis  # noqa: E402


def load(path):
    with h5py.File(path, "r") as f:
        w = f["particles/angular_velocity"][:]
        power = analysis.fluid_torque_power(f["particles/fluid_torque"][:], w)
        return f["time"][:], analysis.mean_abs_omega(w), dict(f.attrs), power


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("with_torque")
    ap.add_argument("without_torque")
    ap.add_argument("--t0", type=float, default=0.3)
    ap.add_argument("--t1", type=float, default=None, help="end of the window (default: the shorter run's end)")
    ap.add_argument("--out", default="experiments/out")
    a = ap.parse_args(argv)
    runs = {"with fluid torque": load(a.with_torque), "without fluid torque": load(a.without_torque)}
    t1 = a.t1 if a.t1 is not None else min(float(r[0][-1]) for r in runs.values())
    res = {"t0_s": a.t0, "t1_s": t1, "runs": {}}
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), sharey=True)
    for label, (t, om, attrs, power) in runs.items():
        sel = (t >= a.t0) & (t <= t1 + 1e-9)
        res["runs"][label] = {
            "mean_abs_omega_rad_s": [float(v) for v in om[sel].mean(0)],
            "fluid_torque_power_w": float(power[sel].mean()),
            "fluid_torque_power_stderr_w": float(analysis.block_standard_error(t[sel], power[sel], 0.25)),
            "stderr_rad_s": [float(v) for v in analysis.block_standard_error(t[sel], om[sel], 0.25)],
            "t_end_s": float(t[-1]),
            "wall_s": float(attrs.get("summary_wall_s", float("nan"))),
            "git_commit": str(attrs.get("git_commit", "")),
            "label": analysis.run_label(attrs),
        }
        for k, ax in enumerate(axes):
            ax.plot(t, om[:, k], lw=0.8, label=label)
    for k, ax in enumerate(axes):
        ax.set_title(f"mean |ω_{'xyz'[k]}|"), ax.set_xlabel("t (s)")
    axes[0].set_ylabel("rad/s"), axes[0].legend(fontsize=8)
    w, wo = (np.array(res["runs"][k]["mean_abs_omega_rad_s"]) for k in runs)
    res["ratio_with_over_without"] = [float(x) for x in w / wo]
    ew, ewo = (np.array(res["runs"][k]["stderr_rad_s"]) for k in runs)
    res["ratio_stderr"] = [float(x) for x in (w / wo) * np.sqrt((ew / w) ** 2 + (ewo / wo) ** 2)]
    fig.suptitle("seed Fig. 16: particle rotation with and without the gas torque")
    fig.tight_layout()
    os.makedirs(a.out, exist_ok=True)
    fig.savefig(os.path.join(a.out, "fig16.png"), dpi=120)
    with open(os.path.join(a.out, "fig16.json"), "w") as fh:
        json.dump(res, fh, indent=1)
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
