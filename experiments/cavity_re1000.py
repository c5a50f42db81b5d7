"""Lid-driven cavity at Re = 1000 on 128^2 against Ghia, Ghia & Shin (1982) Table I.

    python experiments/cavity_re1000.py [--n 128] [--t-end 60] [--out experiments/out]

Writes cavity_re1000.png (centreline u vs Ghia, and the stream-function-like speed map) and
cavity_re1000.json (resolution, simulated time, wall time, steps, max/mean error in U_lid, and
the per-point comparison). Acceptance (issue 3): max |u - u_Ghia| <= 0.03 U_lid at 128^2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ibmdem_jax.validation.gas import GHIA_U, GHIA_Y, cavity, centreline_u  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=128)
    ap.add_argument("--re", type=float, default=1000.0)
    ap.add_argument("--t-end", type=float, default=60.0)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "out"))
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    state, static, u = cavity(a.n, a.re, a.t_end, chunk=1000)
    wall = time.perf_counter() - t0
    ref = GHIA_U[int(a.re)]
    err = np.abs(u - ref)
    # steadiness: change of the centreline over one more lid time unit
    from ibmdem_jax.fluid import make_fluid_step, make_params, simulate_until

    lid = np.zeros((2, 2, 2))
    lid[1, 1, 0] = 1.0
    params = make_params(static, nu=1.0 / a.re, wall_velocity=lid)
    later = simulate_until(make_fluid_step(static), state, params, float(state.t) + 1.0, chunk=200)
    drift = float(np.abs(centreline_u(later, static) - u).max())
    res = {
        "n": a.n,
        "re": a.re,
        "t_end": float(state.t),
        "steps": int(state.step),
        "wall_s": round(wall, 2),
        "max_abs_error_u_lid": float(err.max()),
        "mean_abs_error_u_lid": float(err.mean()),
        "tolerance": 0.03,
        "passed": bool(err.max() <= 0.03),
        "drift_per_time_unit": drift,
        "y": GHIA_Y.tolist(),
        "u": u.tolist(),
        "u_ghia": ref.tolist(),
    }
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "cavity_re1000.json"), "w") as f:
        json.dump(res, f, indent=1)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 4))
    yy = np.linspace(0, 1, 201)
    ax1.plot(centreline_u(state, static, yy), yy, "-", label=f"ibmdem-jax {a.n}$^2$")
    ax1.plot(ref, GHIA_Y, "o", mfc="none", label="Ghia et al. 1982")
    ax1.set_xlabel("u / U_lid at x = 0.5")
    ax1.set_ylabel("y")
    ax1.set_title(f"Re = {a.re:g}: max error {err.max():.3f} U_lid")
    ax1.legend()
    uc = np.asarray(state.u, float)
    ux = 0.5 * (uc[0] + np.concatenate([np.zeros_like(uc[0][:1]), uc[0][:-1]], axis=0))
    uy = 0.5 * (uc[1] + np.concatenate([np.zeros_like(uc[1][:, :1]), uc[1][:, :-1]], axis=1))
    im = ax2.imshow(np.hypot(ux, uy).T, origin="lower", extent=(0, 1, 0, 1), cmap="viridis")
    x = static.grid.centres(0)
    ax2.streamplot(x, x, ux.T, uy.T, color="w", density=1.2, linewidth=0.5)
    fig.colorbar(im, ax=ax2, label="|u| / U_lid")
    ax2.set_title(f"t = {float(state.t):.0f}, {int(state.step)} steps, {wall:.0f} s wall")
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "cavity_re1000.png"), dpi=120)
    print(json.dumps({k: v for k, v in res.items() if k not in ("y", "u", "u_ghia")}))


if __name__ == "__main__":
    main()
