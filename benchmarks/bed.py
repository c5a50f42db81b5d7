"""bed benchmark: wall time per simulated second of the coupled H0 = 50 mm bed on this machine.

    python benchmarks/bed.py [--json] [--quick] [--resolutions 5,6,8] [--sim 0.02]
    python benchmarks/bed.py --json --baseline e50f3cf [--resolutions 6] [--reps 3]

The timed state is a *fluidized* bed, not the start-up: the scene ``experiments/bed_h50_cpu.toml``
(110 poured cylinders, u_s = 2.8 m/s, air, 21-sphere DEM, IBM on the true cylinders) is run once at
d_p/Δ = 5 to t = 0.4 s (``bed_h50_fluidized.h5`` in the repository root, made when missing, ≈ 4 min;
by then the start-up plug has fallen back and the bed slugs). For each d_p/Δ the particles of that
state (positions, velocities, contact histories) are put in the scene with
``fluid.cells_per_diameter = N`` and the gas at u_s everywhere, run 0.01 s so the gas adapts (not
timed), then timed over the next ``--sim`` simulated seconds (0.01 with ``--quick``; adaptive CFL gas
step, DEM sub-steps from the collision time). ``wall_s_per_sim_s_dpN`` = wall seconds / simulated
seconds; the gas step and sub-step counts are reported. The share of gas / IBM / DEM is measured on
the final state by timing the bare gas step, the DEM step alone (times the DEM steps per gas step:
< 1 with the multirate DEM) and the full coupled step (jitted scans, median of 3); the IBM is the
rest. The same state with the seed's fixed
Δt = 5e-6 s at d_p/Δ = 6 gives ``speedup_vs_fixed_dt_dp6`` = its wall per simulated second / ours.
``roofline_fraction_dpN`` = the step's compulsory traffic (the gas state read and written once, 14
float32 per cell, as in fluid-step) / step time / the triad bandwidth; ``xla_traffic_fraction_dpN``
the same with XLA's own bytes-accessed estimate of the compiled step (``step_traffic``).
Needs ``pour_h50.h5`` (made when missing).

``--baseline COMMIT`` times this checkout against an older commit instead: the commit is checked out
in a temporary clone (``git clone --shared``; pure Python, nothing to compile), and the same probe —
that commit's own ``scenes.load`` / ``io.read_checkpoint`` / ``coupled_run.run`` on the same
fluidized particles (positions, orientations, velocities; the scene's own neighbour lists and
zero contact histories, since the two checkouts store those differently), 0.01 s untimed, then ``--sim`` s timed (0.01 with ``--quick``; compile excluded)
— runs in a fresh process per sample, alternating the two checkouts (B C C B B C ...). It prints
``wall_s_per_sim_s_dpN`` (median of this checkout's samples), ``baseline_wall_s_per_sim_s_dpN`` and
``speedup_vs_baseline_dpN`` = the ratio of the medians, with the paired ratios' range. The commit
must be in this clone's history (a shallow clone lacks it: the error says so).
"""

from __future__ import annotations

import argparse
import functools
import json
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ibmdem_jax.run import coupled as coupled_run  # noqa: E402
from ibmdem_jax.scene import runfile as io  # noqa: E402
from ibmdem_jax.scene import build as scenes  # noqa: E402
from ibmdem_jax.coupling import make_coupled_step  # noqa: E402
from ibmdem_jax.dem.model import make_dem_step  # noqa: E402
from ibmdem_jax.fluid import make_fluid_step  # noqa: E402
from ibmdem_jax.studies.packed_bed import ensure_packing  # noqa: E402
from benchmarks import report  # noqa: E402

SCENE = ROOT / "experiments" / "bed_h50_cpu.toml"
FLUIDIZED = ROOT / "bed_h50_fluidized.h5"
FLUIDIZED_T = 0.4


def ensure_fluidized():
    """The d_p/Δ = 5 bed run to t = 0.4 s (its final checkpoint is the timed state's particles)."""
    if not FLUIDIZED.is_file():
        scene = scenes.load(SCENE, [f"time.end={FLUIDIZED_T}", "output.fields_every=0", "output.interval=0.01"])
        coupled_run.run_scene(scene, FLUIDIZED, progress=False)
    return FLUIDIZED


def fluidized_coupled(settle_s: float, cells: int = 4):
    """(coupled scene, state ``settle_s`` after the fluidized particles are put into a fresh gas
    at ``cells`` per diameter, no inlet ramp): the short-horizon starting point that grad-cost and
    the gradient-chaos study share."""
    ensure_packing()
    ensure_fluidized()
    scene = scenes.load(SCENE, [f"fluid.cells_per_diameter={cells}", "boundary.ramp_time=0", "output.fields_every=0"])
    c = scene.coupled
    bodies, _ = io.read_checkpoint(FLUIDIZED, c.static.dem)
    state, _ = coupled_run.run(c.static, c.params, c.state._replace(bodies=bodies), settle_s, progress=False)
    return c, state


def _median_time(fn, *args, reps=3):
    jax.block_until_ready(fn(*args))
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def shares(c, state, inner=10):
    """(gas, ibm, dem, full) seconds per gas step on ``state``: the bare gas step, the DEM step alone
    (with the fluid loads of ``state``) times the DEM steps per gas step of the full scan, and the
    IBM as the rest of the full coupled step. (Until 2026-12-15 the IBM was timed as the coupled
    step with the bodies held fixed, which lets XLA hoist the pose-dependent work out of the scan:
    that under-counted the IBM and gave the DEM 35-40 % of the step instead of its 13 %.)"""
    gas_step = make_fluid_step(c.static.fluid)
    full_step = make_coupled_step(c.static)
    dem_step = make_dem_step(c.static.dem)
    scan = lambda f: jax.jit(lambda s, p: jax.lax.scan(lambda x, _: (f(x, p), None), s, None, length=inner)[0])
    full = scan(full_step)  # compiled once: its first call gives the DEM step count
    end = full(state, c.params)
    dem_per_gas = max(float(end.bodies.step - state.bodies.step) / inner, 1.0 / inner)
    # the DEM alone at the step length it takes in the coupled scan (multirate: several gas steps;
    # longer steps rebuild the neighbour list more often per step)
    dem_dt = float(end.fluid.t - state.fluid.t) / (inner * dem_per_gas)
    dem_p = c.params.dem._replace(dt=jnp.asarray(dem_dt, c.params.dem.dt.dtype))
    t_gas = _median_time(scan(gas_step), state.fluid, c.params.fluid) / inner
    t_dem = (
        _median_time(scan(lambda b, p: dem_step(b, p, state.fluid_force, state.fluid_torque)), state.bodies, dem_p)
        / inner
    )
    t_full = _median_time(full, state, c.params) / inner
    t_dem *= dem_per_gas
    return t_gas, max(t_full - t_gas - t_dem, 0.0), t_dem, t_full


def step_traffic(c, state) -> dict:
    """Memory traffic of one coupled step, bytes: ``compulsory`` = the gas state read and written
    once (u, the previous advection term and p: 14 float32 per cell, as the fluid-step roofline) plus
    the bodies' 3.5k sphere records; ``xla`` = XLA's own estimate for the compiled step
    (``cost_analysis()['bytes accessed']``: every kernel's operands and results, so it counts the
    re-reads that fusion did not remove)."""
    full_step = make_coupled_step(c.static)
    compiled = jax.jit(full_step).lower(state, c.params).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    cells = c.static.fluid.grid.n_cells
    bodies = sum(
        int(np.size(x))
        for x in jax.tree_util.tree_leaves(
            (state.bodies.position, state.bodies.orientation, state.bodies.velocity, state.bodies.angular_velocity)
        )
    )
    return {"compulsory": 4.0 * (14 * cells + 2 * bodies), "xla": float(cost.get("bytes accessed", float("nan")))}


def measure(n: int, sim: float, fixed_dt: float | None = None, warm: float = 0.01):
    sets = [f"fluid.cells_per_diameter={n}", "boundary.ramp_time=0", f"time.end={warm + sim}"]
    if fixed_dt:
        sets.append(f"fluid.fixed_dt={fixed_dt}")
    scene = scenes.load(SCENE, sets)
    c = scene.coupled
    bodies, _ = io.read_checkpoint(FLUIDIZED, c.static.dem, c.state.bodies)
    state = c.state._replace(bodies=bodies)
    t0 = time.perf_counter()
    state, s0 = coupled_run.run(c.static, c.params, state, warm, chunk_steps=500, progress=False)
    warm_wall = time.perf_counter() - t0
    state, s1 = coupled_run.run(c.static, c.params, state, warm + sim, chunk_steps=500, progress=False)
    out = {
        "wall_s": s1["wall_s"],
        "sim_s": s1["sim_time_s"] - s0["sim_time_s"],
        "gas_steps": s1["gas_steps"],
        "substeps": c.static.substeps,
        "warmup_wall_s": warm_wall,
        "cells": c.static.fluid.grid.n_cells,
        "pressure_drop_pa": s1["pressure_drop"],
        "bed_height_mm": 1e3 * s1["bed_height"],
    }
    out["wall_s_per_sim_s"] = out["wall_s"] / out["sim_s"]
    if not fixed_dt:
        g, i, d, full = shares(c, state)
        out.update(gas_ms=1e3 * g, ibm_ms=1e3 * i, dem_ms=1e3 * d, step_ms=1e3 * full)
        traffic = step_traffic(c, state)
        out.update(compulsory_bytes=traffic["compulsory"], xla_bytes=traffic["xla"])
    return out


# The timing probe run in a fresh process for each checkout: only the calls that the baseline commit
# and this one share (checked against e50f3cf), and each checkout's own scene file.
PROBE = r"""
import json, pathlib, sys, time
tree, fluidized, n, warm, sim = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
sys.path.insert(0, tree)
try:                                    # this tree's layout, or a baseline's from before 2026-12-22
    from ibmdem_jax.run import coupled as coupled_run
    from ibmdem_jax.scene import build as scenes, runfile as io
except ImportError:
    from ibmdem_jax import coupled_run, io, scenes
scene = scenes.load(pathlib.Path(tree) / "experiments" / "bed_h50_cpu.toml",
                    [f"fluid.cells_per_diameter={n}", "boundary.ramp_time=0", f"time.end={warm + sim}",
                     "output.fields_every=0"])
c = scene.coupled
read, _ = io.read_checkpoint(fluidized, c.static.dem, c.state.bodies)
# only the kinematics: the neighbour lists and contact histories are stored differently by the two
# checkouts, so both start from the scene's own (stale lists rebuild on the first step, histories
# build up again in the untimed warm-up)
kin = ("position", "orientation", "velocity", "angular_velocity")
state = c.state._replace(bodies=c.state.bodies._replace(**{k: getattr(read, k) for k in kin}))
state, s0 = coupled_run.run(c.static, c.params, state, warm, chunk_steps=500, progress=False)
state, s1 = coupled_run.run(c.static, c.params, state, warm + sim, chunk_steps=500, progress=False)
sim_s = s1["sim_time_s"] - s0["sim_time_s"]
print("PROBE " + json.dumps({"wall_s": s1["wall_s"], "sim_s": sim_s, "gas_steps": s1["gas_steps"],
                             "wall_s_per_sim_s": s1["wall_s"] / sim_s, "file": __import__("ibmdem_jax").__file__}))
"""


def _baseline_tree(commit: str) -> pathlib.Path:
    """``commit`` checked out in a temporary clone of this repository, with the packing linked in."""
    import subprocess
    import tempfile

    tree = pathlib.Path(tempfile.mkdtemp(prefix="ibmdem-baseline-"))
    subprocess.run(["git", "clone", "--quiet", "--no-checkout", "--shared", str(ROOT), str(tree)], check=True)
    r = subprocess.run(
        ["git", "-C", str(tree), "checkout", "--quiet", "--detach", commit], capture_output=True, text=True
    )
    if r.returncode:
        raise SystemExit(
            f"--baseline: commit {commit!r} is not in this clone's history "
            f"(a shallow clone? `git fetch --unshallow`): {r.stderr.strip()}"
        )
    (tree / "pour_h50.h5").symlink_to(ROOT / "pour_h50.h5")
    return tree


def _probe(tree: pathlib.Path, n: int, sim: float, warm: float = 0.01) -> dict:
    import subprocess

    r = subprocess.run(
        [sys.executable, "-c", PROBE, str(tree), str(FLUIDIZED), str(n), str(warm), str(sim)],
        cwd=tree,
        capture_output=True,
        text=True,
    )
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("PROBE ")]
    if r.returncode or not lines:
        raise RuntimeError(f"bed probe in {tree} failed:\n{r.stderr[-2000:]}")
    return json.loads(lines[-1][6:])


def compare_baseline(commit: str, resolutions, sim: float, reps: int, log=None) -> dict:
    """Metrics of this checkout against ``commit`` (alternated fresh-process probes, medians)."""
    import shutil

    tree = _baseline_tree(commit)
    metrics = {}
    try:
        for n in resolutions:
            runs = {"base": [], "cur": []}
            for k in range(reps):
                for which in ("base", "cur") if k % 2 == 0 else ("cur", "base"):
                    p = _probe(tree if which == "base" else ROOT, n, sim)
                    runs[which].append(p)
                    if log:
                        print(f"d_p/dx = {n} {which}: {p}", file=log)
            cur = [p["wall_s_per_sim_s"] for p in runs["cur"]]
            base = [p["wall_s_per_sim_s"] for p in runs["base"]]
            paired = [b / c for b, c in zip(base, cur)]
            metrics[f"wall_s_per_sim_s_dp{n}"] = {"value": float(np.median(cur)), "unit": "s/s", "samples": cur}
            metrics[f"baseline_wall_s_per_sim_s_dp{n}"] = {
                "value": float(np.median(base)),
                "unit": "s/s",
                "samples": base,
                "commit": commit,
            }
            metrics[f"speedup_vs_baseline_dp{n}"] = {
                "value": float(np.median(base) / np.median(cur)),
                "unit": "x",
                "paired_min": min(paired),
                "paired_max": max(paired),
            }
            metrics[f"gas_steps_per_sim_s_dp{n}"] = {
                "value": float(np.median([p["gas_steps"] / p["sim_s"] for p in runs["cur"]])),
                "unit": "1/s",
            }
            metrics[f"baseline_gas_steps_per_sim_s_dp{n}"] = {
                "value": float(np.median([p["gas_steps"] / p["sim_s"] for p in runs["base"]])),
                "unit": "1/s",
            }
    finally:
        shutil.rmtree(tree, ignore_errors=True)
    return metrics


@functools.lru_cache(maxsize=1)
def triad() -> dict:
    """The machine's triad bandwidth (``fluid_step.triad_gb_s``: triad.c, OpenMP), measured once."""
    from benchmarks.fluid_step import triad_gb_s

    return triad_gb_s()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="10 ms simulated per point")
    ap.add_argument("--resolutions", default=None, help="d_p/Δ values (default 5,6,8; 6 with --baseline)")
    ap.add_argument("--sim", type=float, default=0.02, help="timed simulated seconds per point")
    ap.add_argument(
        "--baseline",
        metavar="COMMIT",
        default=None,
        help="time this checkout against COMMIT instead (alternated fresh processes; "
        "default resolution 6): speedup_vs_baseline_dpN",
    )
    ap.add_argument("--reps", type=int, default=3, help="--baseline: samples per checkout and resolution")
    a = ap.parse_args(argv)
    sim = 0.01 if a.quick else a.sim
    ensure_packing()
    ensure_fluidized()
    t_start = time.perf_counter()
    if a.baseline:
        res = [int(x) for x in (a.resolutions or "6").split(",")]
        metrics = compare_baseline(a.baseline, res, sim, a.reps, log=None if a.json else sys.stderr)
        out = report.result("bed", metrics, t_start)
        print(json.dumps(out) if a.json else json.dumps(out, indent=1))
        return
    metrics, points = {}, {}
    for n in (int(x) for x in (a.resolutions or "5,6,8").split(",")):
        p = measure(n, sim)
        points[n] = p
        metrics[f"wall_s_per_sim_s_dp{n}"] = {"value": p["wall_s_per_sim_s"], "unit": "s/s"}
        metrics[f"gas_steps_per_sim_s_dp{n}"] = {"value": p["gas_steps"] / p["sim_s"], "unit": "1/s"}
        metrics[f"dem_substeps_dp{n}"] = {"value": p["substeps"], "unit": "1"}
        for k in ("gas", "ibm", "dem"):
            metrics[f"{k}_share_dp{n}"] = {"value": p[f"{k}_ms"] / p["step_ms"], "unit": "1"}
        metrics[f"step_ms_dp{n}"] = {"value": p["step_ms"], "unit": "ms"}
        bw = triad()["all"] * 1e9
        metrics[f"roofline_fraction_dp{n}"] = {
            "value": p["compulsory_bytes"] / (p["step_ms"] * 1e-3) / bw,
            "unit": "fraction",
            "triad_gb_s": bw / 1e9,
        }
        metrics[f"xla_bytes_per_step_dp{n}"] = {"value": p["xla_bytes"], "unit": "B"}
        metrics[f"xla_traffic_fraction_dp{n}"] = {
            "value": p["xla_bytes"] / (p["step_ms"] * 1e-3) / bw,
            "unit": "fraction",
        }
        if not a.json:
            print(f"d_p/dx = {n}: {p}", file=sys.stderr)
    if 6 in points:
        f = measure(6, min(sim, 0.002), fixed_dt=5e-6)
        metrics["fixed_dt_wall_s_per_sim_s_dp6"] = {"value": f["wall_s_per_sim_s"], "unit": "s/s"}
        metrics["speedup_vs_fixed_dt_dp6"] = {
            "value": f["wall_s_per_sim_s"] / points[6]["wall_s_per_sim_s"],
            "unit": "x",
        }
    out = report.result("bed", metrics, t_start)
    print(json.dumps(out) if a.json else json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
