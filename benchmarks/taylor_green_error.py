"""Error against run time: 2-D Taylor-Green vortex (Re = U/(k nu) = 100, t = 1) across resolutions
and CFL numbers. Writes benchmarks/out/taylor_green_error.{json,png}; prints one JSON line.

    python benchmarks/taylor_green_error.py [--json] [--ns 16,32,64,128] [--cfls 0.1,0.2,0.4]

Run time is the median of 3 runs after a warm-up (compile excluded; compile reported apart).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ibmdem_jax.fluid import FluidStatic, init_state, make_fluid_step, make_params, sample_velocity, simulate  # noqa: E402
from ibmdem_jax.fluid.grid import Grid  # noqa: E402
from ibmdem_jax.validation.gas import PER, fixed_dt_for  # noqa: E402
from benchmarks import report  # noqa: E402


def run_point(n, cfl, nu=0.01, t_end=1.0, reps=3):
    L = 2 * np.pi
    st = FluidStatic(Grid.from_extent((L, L), (n, n)), (PER, PER), fixed_dt=True)
    tg = lambda x, y, f=1.0: (-np.cos(x) * np.sin(y) * f, np.sin(x) * np.cos(y) * f)
    u0 = sample_velocity(st, tg)
    p = make_params(st, nu=nu, cfl=cfl)
    dt, steps = fixed_dt_for(st, p, jnp.asarray(u0, jnp.float32), t_end)
    p = p._replace(dt=jnp.float32(dt))
    step = make_fluid_step(st)
    s0 = init_state(st, u0)
    t0 = time.perf_counter()
    s = jax.block_until_ready(simulate(step, s0, p, steps, static=st, chunk=steps).u)
    first = time.perf_counter() - t0
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        s = jax.block_until_ready(simulate(step, s0, p, steps, static=st, chunk=steps).u)
        ts.append(time.perf_counter() - t0)
    f = np.exp(-2 * nu * t_end)
    err = float(np.abs(np.asarray(s, float) - sample_velocity(st, lambda x, y: tg(x, y, f))).max() / f)
    run = float(np.median(ts))
    return {"n": n, "cfl": cfl, "steps": steps, "dt": dt, "error": err, "runtime_s": run, "compile_s": first - run}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--ns", default="16,32,64,128")
    ap.add_argument("--cfls", default="0.1,0.2,0.4")
    ap.add_argument(
        "--quick", action="store_true", help="n = 16, 32 at CFL 0.4 only (what `ibmdem bench --quick` passes)"
    )
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "out"))
    a = ap.parse_args(argv)
    t_start = time.perf_counter()
    if a.quick:
        a.ns, a.cfls = "16,32", "0.4"
    pts = [run_point(n, c) for c in map(float, a.cfls.split(",")) for n in map(int, a.ns.split(","))]
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "taylor_green_error.json"), "w") as f:
        json.dump(pts, f, indent=1)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 4))
        for c in sorted({p["cfl"] for p in pts}):
            q = [p for p in pts if p["cfl"] == c]
            ax.loglog([p["runtime_s"] for p in q], [p["error"] for p in q], "o-", label=f"CFL {c}")
            for p in q:
                ax.annotate(str(p["n"]), (p["runtime_s"], p["error"]), fontsize=7)
        ax.set_xlabel("wall time to t = 1 (s)")
        ax.set_ylabel("max velocity error / amplitude")
        ax.set_title("Taylor-Green Re = 100, AB2 + QUICK, float32")
        ax.legend()
        fig.tight_layout()
        fig.savefig(os.path.join(a.out, "taylor_green_error.png"), dpi=120)
    except Exception as exc:  # noqa: BLE001
        print(f"plot skipped: {exc}", file=sys.stderr)
    metrics = {}
    for p in pts:
        tag = f"n{p['n']}_cfl{p['cfl']:g}"
        metrics[f"error_{tag}"] = {"value": p["error"], "unit": "1"}
        metrics[f"runtime_s_{tag}"] = {"value": p["runtime_s"], "unit": "s"}
    res = report.result("taylor-green-error", metrics, t_start)
    if a.json:
        print(json.dumps(res))
    else:
        print(f"{'n':>5} {'CFL':>5} {'steps':>6} {'error':>10} {'run s':>8} {'compile s':>9}")
        for p in pts:
            print(
                f"{p['n']:>5} {p['cfl']:>5} {p['steps']:>6} {p['error']:>10.3e} {p['runtime_s']:>8.3f} {p['compile_s']:>9.2f}"
            )


if __name__ == "__main__":
    main()
