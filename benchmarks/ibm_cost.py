"""ibm-cost benchmark: cost of the immersed boundary per particle per step and as a share of the gas step.

    python benchmarks/ibm_cost.py [--json] [--quick] [--resolutions 5,6,8,10,15] [--inner 5] [--reps 5]

The seed's bed box (150 × 20 × 300 mm) at d_p/Δ = N (h = 10 mm / N): air (ν = 1.5e-5 m²/s,
ρ = 1.205 kg/m³, g = −9.81 m/s² along z), uniform inlet 2.8 m/s at the bottom, pressure outlet at
the top, no-slip side walls (``FluidStatic`` bc (wall, wall), (wall, wall), (inlet, outlet))),
float32. Particles: 10 mm × 10 mm cylinders (the true-shape IBM), held fixed (prescribed
kinematics, ``dem=None``); either 1 (bed centre, 50 mm up) or 155 in a loose random
packing in the lower 100 mm: 155 of the 252 slots of a 14 × 2 × 9
lattice (10.7 × 10 × 11.1 mm) chosen at random, each with a random axis-aligned orientation, a
random roll about its own axis and a random shift in x and z that keeps every cylinder inside its
slot, so no two cylinders overlap (solid fraction 0.41 in the lower 100 mm; touching neighbours'
ramps do overlap, which is what the α cap is for).

Timed, each as the median of ``--reps`` calls of a jitted ``lax.scan`` over ``--inner`` steps after
a warm-up call (reported as compile time); the kinds are called in turn within each rep, so load
from other processes on a shared machine hits them alike:

* ``gas``: the bare gas step (``fluid.make_fluid_step``);
* ``ibm``: the IBM stage alone on the scene's path (``coupling.ibm_stage``: û, α, forcing, loads;
  the native kernel on CPU unless ``--kernels reference``), with the positions drifting by 1e-9 m per
  step so nothing is hoisted out of the loop; ``ibm_reference`` the pure-JAX reference of the same;
* ``coupled``: the whole coupled step (``coupling.make_coupled_step``, dem=None), the particles
  drifting by 1e-9 m per step as in the ``ibm`` kind: a fluidized bed's particles move every step,
  so its solid fraction cannot be hoisted out of the time loop. ``coupled_fixed`` is the same step
  with the particles held still (a frozen packing), where XLA computes the reference's α boxes once
  outside the loop (measured before 2026-12-22 as the only coupled figure; it hid most of the
  reference IBM's cost, see benchmarks/README.md); ``coupled_reference`` the moving step on the
  pure-JAX path.

Metrics per resolution N and particle count P (1, 155): ``gas_ms_dpN``, ``ibm_ms_dpN_P``,
``coupled_ms_dpN_P`` (and ``_reference``, ``_fixed``), ``us_per_particle_step_dpN[_1]`` (IBM time / P),
``ibm_overhead_fraction_P_dpN`` = IBM time / gas-step time, ``coupled_overhead_fraction_P_dpN`` =
(coupled − gas) / gas with moving particles (``..._reference_``, ``..._fixed_`` likewise), compile
times. ``coupled_overhead_fraction_155`` is that at d_p/Δ = 6 (the CPU bed default): what the IBM
adds to the gas step; ``ibm_isolated_fraction_155`` the IBM stage timed alone / gas. The goal of
issue 31 is ≤ 0.30 (``goal_met_155``: 1 or 0). ``coupled_<forcing>_over_kajishima_155``: the moving
coupled step with another forcing (``--forcings``, default ``sharpened,adaptive``; the adaptive one runs on
the pure-JAX path) over Kajishima's on the scene's path, at d_p/Δ = 6 (issue 32's goal: ≤ 1.20).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


from ibmdem_jax.coupling import (
    Bodies,
    CoupledParams,
    CoupledStatic,
    ibm_stage,
    init_coupled_state,  # noqa: E402
    make_coupled_step,
)
from ibmdem_jax.fluid import FluidStatic, init_state, make_fluid_step, make_params  # noqa: E402
from ibmdem_jax.fluid.grid import Grid  # noqa: E402
from ibmdem_jax.ibm import Geometry, IbmStatic  # noqa: E402
from ibmdem_jax.ibm.volume_fraction import FORCINGS  # noqa: E402
from benchmarks import report  # noqa: E402

BOX = (0.150, 0.020, 0.300)
D = 0.010
GOAL = 0.30


def quat_axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def packing(n: int, seed: int = 0):
    """(positions (n, 3), quaternions (n, 4)) of n non-overlapping L = D cylinders in the lower 100 mm."""
    rng = np.random.default_rng(seed)
    nx, ny, nz = 14, 2, 9
    sx, sy, sz = BOX[0] / nx, BOX[1] / ny, 0.100 / nz
    slots = rng.choice(nx * ny * nz, size=n, replace=False)
    pos, quats = [], []
    to_axis = {
        0: quat_axis_angle((0, 1, 0), math.pi / 2),
        1: quat_axis_angle((1, 0, 0), -math.pi / 2),
        2: np.array([1.0, 0.0, 0.0, 0.0]),
    }  # body z -> lab x / y / z
    for s in slots:
        i, j, k = np.unravel_index(s, (nx, ny, nz))
        c = np.array([(i + 0.5) * sx, (j + 0.5) * sy, (k + 0.5) * sz])
        c[0] += rng.uniform(-1, 1) * 0.5 * (sx - D)
        c[2] += rng.uniform(-1, 1) * 0.5 * (sz - D)
        roll = quat_axis_angle((0, 0, 1), rng.uniform(0, 2 * math.pi))
        pos.append(c)
        quats.append(quat_mul(to_axis[int(rng.integers(3))], roll))
    return np.array(pos), np.array(quats)


def bed(n_res: int):
    h = D / n_res
    shape = tuple(int(round(e / h)) for e in BOX)
    fs = FluidStatic(Grid(shape, (h,) * 3), (("wall", "wall"), ("wall", "wall"), ("inlet", "outlet")))
    fp = make_params(fs, nu=1.5e-5, rho=1.205, gravity=(0.0, 0.0, -9.81), inlet_velocity=2.8)
    u0 = np.zeros((3,) + shape, np.float32)
    u0[2] = 2.8
    return fs, fp, init_state(fs, jnp.asarray(u0, jnp.float32))


def compile_once(fn, *args):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return time.perf_counter() - t0, out


def bench_resolution(n_res: int, counts, inner: int, reps: int, kernels: str = "auto", forcings=()) -> dict:
    """Compile everything first, then time every kind interleaved rep by rep (so a busy machine
    slows them alike), median per kind."""
    fs, fp, fluid0 = bed(n_res)
    gas_step = make_fluid_step(fs)
    gas = jax.jit(lambda s, p: jax.lax.scan(lambda c, _: (gas_step(c, p), None), s, None, length=inner)[0])
    c_gas, fluid1 = compile_once(gas, fluid0, fp)
    out = {"cells": fs.grid.n_cells, "shape": fs.grid.shape, "gas_compile_s": c_gas}
    dt = jnp.float32(1e-4)
    geom = Geometry("cylinder", D, D)
    calls = {"gas": (gas, (fluid1, fp))}
    drift = lambda c: c._replace(bodies=c.bodies._replace(position=c.bodies.position + 1e-9))
    for n_p in counts:
        if n_p == 1:
            pos, q = np.array([[0.5 * BOX[0], 0.5 * BOX[1], 0.050]]), np.array([[1.0, 0, 0, 0]])
        else:
            pos, q = packing(n_p)
        pos_j, q_j = jnp.asarray(pos, jnp.float32), jnp.asarray(q, jnp.float32)
        zero = jnp.zeros((n_p, 3), jnp.float32)
        out[n_p] = {}
        for path in (kernels, "reference"):
            ibm = IbmStatic(fs.grid, (False, False, False), geom, n_p, kernels=path)
            cs = CoupledStatic(fs, ibm, enclosed_fluid=False)  # as the bed builder (ρ_p/ρ_f = 747 > 100)
            cp = CoupledParams(fp, None)
            tag = "" if path == kernels else "_reference"

            def ibm_part(carry, _, cs=cs, q_j=q_j, zero=zero):
                u, x, acc = carry
                u, F, T = ibm_stage(cs, u, fluid1.p, Bodies(x, q_j, zero, zero), dt, fp)
                return (u, x + 1e-9, acc + jnp.sum(F) + jnp.sum(T)), None

            run_ibm = jax.jit(lambda u, x, f=ibm_part: jax.lax.scan(f, (u, x, jnp.float32(0)), None, length=inner)[0])
            c_ibm, _ = compile_once(run_ibm, fluid1.u, pos_j)
            calls[f"ibm{tag}_{n_p}"] = (run_ibm, (fluid1.u, pos_j))
            step = make_coupled_step(cs)
            state = init_coupled_state(cs, cp, fluid1, Bodies(pos_j, q_j, zero, zero))
            moving = [
                (
                    "",
                    lambda s, p, step=step: jax.lax.scan(lambda c, _: (step(drift(c), p), None), s, None, length=inner)[
                        0
                    ],
                )
            ]
            if path == kernels:
                moving.append(
                    (
                        "_fixed",
                        lambda s, p, step=step: jax.lax.scan(lambda c, _: (step(c, p), None), s, None, length=inner)[0],
                    )
                )
            for kind, fn in moving:
                run_c = jax.jit(fn)
                c_cpl, st_out = compile_once(run_c, state, cp)
                if not bool(jnp.all(jnp.isfinite(st_out.fluid_force))):
                    raise RuntimeError(f"non-finite fluid force at d_p/dx = {n_res}, {n_p} particles")
                calls[f"coupled{kind}{tag}_{n_p}"] = (run_c, (state, cp))
                out[n_p][f"coupled{kind}{tag}_compile_s"] = c_cpl
            out[n_p][f"ibm{tag}_compile_s"] = c_ibm
            out[n_p]["box"] = ibm.box
        for forcing in forcings:  # the same moving coupled step with another forcing, on the scene's path
            ibm = IbmStatic(fs.grid, (False, False, False), geom, n_p, kernels=kernels, **FORCINGS[forcing])
            cs = CoupledStatic(fs, ibm, enclosed_fluid=False)
            step = make_coupled_step(cs)
            state = init_coupled_state(cs, cp, fluid1, Bodies(pos_j, q_j, zero, zero))
            run_c = jax.jit(
                lambda s, p, step=step: jax.lax.scan(lambda c, _: (step(drift(c), p), None), s, None, length=inner)[0]
            )
            out[n_p][f"coupled_{forcing}_compile_s"], _ = compile_once(run_c, state, cp)
            calls[f"coupled_{forcing}_{n_p}"] = (run_c, (state, cp))
    times = {k: [] for k in calls}
    for _ in range(reps):
        for k, (fn, args) in calls.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            times[k].append(time.perf_counter() - t0)
    med = {k: float(np.median(v)) / inner for k, v in times.items()}
    out["gas_ms"] = 1e3 * med["gas"]
    out["gas_ms_spread"] = [1e3 * min(times["gas"]) / inner, 1e3 * max(times["gas"]) / inner]
    for n_p in counts:
        t_ibm = med[f"ibm_{n_p}"]
        out[n_p].update(
            {
                "ibm_ms": 1e3 * t_ibm,
                "ibm_reference_ms": 1e3 * med[f"ibm_reference_{n_p}"],
                "us_per_particle_step": 1e6 * t_ibm / n_p,
                "ibm_fraction": t_ibm / med["gas"],
            }
        )
        for kind in ("coupled", "coupled_fixed", "coupled_reference") + tuple(f"coupled_{f}" for f in forcings):
            t = med[f"{kind}_{n_p}"]
            out[n_p][f"{kind}_ms"] = 1e3 * t
            out[n_p][f"{kind}_fraction"] = (t - med["gas"]) / med["gas"]
        for f in forcings:  # the other forcing's coupled step over the default (Kajishima's) one
            out[n_p][f"coupled_{f}_over_kajishima"] = med[f"coupled_{f}_{n_p}"] / med[f"coupled_{n_p}"]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="d_p/Δ = 5, 6, 8 only")
    ap.add_argument("--resolutions", default=None, help="comma list of d_p/Δ (default 5,6,8,10,15)")
    ap.add_argument("--inner", type=int, default=5)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument(
        "--kernels",
        default="auto",
        choices=("auto", "native", "reference"),
        help="the IBM path timed as 'ibm' and 'coupled' (the reference is always timed beside it)",
    )
    ap.add_argument(
        "--forcings",
        default="sharpened,adaptive",
        help="other IBM forcings (ibm.volume_fraction.FORCINGS) whose moving coupled step is timed beside "
        "Kajishima's: coupled_<name>_over_kajishima ('' for none)",
    )
    a = ap.parse_args(argv)
    forcings = tuple(f for f in a.forcings.split(",") if f and f != "kajishima")
    res = [int(r) for r in (a.resolutions or ("5,6,8" if a.quick else "5,6,8,10,15")).split(",")]
    t_start = time.perf_counter()
    metrics = {}
    m = lambda k, v, unit: metrics.__setitem__(k, {"value": float(v), "unit": unit})
    rows = {}
    for n in res:
        inner = a.inner if n <= 10 else max(2, a.inner // 2)
        r = rows[n] = bench_resolution(n, (1, 155), inner, a.reps, a.kernels, forcings)
        m(f"gas_ms_dp{n}", r["gas_ms"], "ms")
        m(f"gas_compile_s_dp{n}", r["gas_compile_s"], "s")
        m(f"gas_ms_min_dp{n}", r["gas_ms_spread"][0], "ms")
        m(f"gas_ms_max_dp{n}", r["gas_ms_spread"][1], "ms")
        m(f"cells_dp{n}", r["cells"], "cells")
        for n_p in (1, 155):
            s = r[n_p]
            suf = f"_dp{n}" if n_p == 155 else f"_dp{n}_1"
            m(f"ibm_ms_dp{n}_{n_p}", s["ibm_ms"], "ms")
            m(f"ibm_reference_ms_dp{n}_{n_p}", s["ibm_reference_ms"], "ms")
            m(f"us_per_particle_step{suf}", s["us_per_particle_step"], "us")
            m(f"ibm_overhead_fraction_{n_p}_dp{n}", s["ibm_fraction"], "fraction")
            for f in forcings:
                m(f"coupled_{f}_over_kajishima_dp{n}_{n_p}", s[f"coupled_{f}_over_kajishima"], "x")
            for kind in ("coupled", "coupled_fixed", "coupled_reference") + tuple(f"coupled_{f}" for f in forcings):
                m(f"{kind}_ms_dp{n}_{n_p}", s[f"{kind}_ms"], "ms")
                m(f"{kind}_overhead_fraction_{n_p}_dp{n}", s[f"{kind}_fraction"], "fraction")
            for k, v in s.items():
                if k.endswith("_compile_s"):
                    m(f"{k[:-10]}_compile_s_dp{n}_{n_p}", v, "s")
        if not a.json:
            print(
                f"d_p/dx={n:>3} cells={r['cells']:>8} gas {r['gas_ms']:8.2f} ms | 1: ibm {r[1]['ibm_ms']:7.3f} ms "
                f"({r[1]['us_per_particle_step']:8.1f} us/part) coupled {r[1]['coupled_ms']:8.2f} | 155: ibm "
                f"{r[155]['ibm_ms']:8.2f} ms ({r[155]['us_per_particle_step']:7.1f} us/part, "
                f"{100 * r[155]['ibm_fraction']:5.1f} % of gas) coupled {r[155]['coupled_ms']:8.2f} ms "
                f"(+{100 * r[155]['coupled_fraction']:5.1f} %)",
                flush=True,
            )
    if 6 in rows:
        # what the IBM adds to the gas step inside the coupled step, particles moving as in a bed
        frac = rows[6][155]["coupled_fraction"]
        m("coupled_overhead_fraction_155", frac, "fraction")
        m("coupled_reference_overhead_fraction_155", rows[6][155]["coupled_reference_fraction"], "fraction")
        m("ibm_isolated_fraction_155", rows[6][155]["ibm_fraction"], "fraction")
        m("ibm_speedup_vs_reference_155", rows[6][155]["ibm_reference_ms"] / rows[6][155]["ibm_ms"], "x")
        m("goal_met_155", float(frac <= GOAL), "bool")
        for f in forcings:  # issue 32: a new forcing adds at most 20 % to the coupled step at d_p/Δ = 6
            m(f"coupled_{f}_over_kajishima_155", rows[6][155][f"coupled_{f}_over_kajishima"], "x")
    result = report.result("ibm-cost", metrics, t_start)
    if a.json:
        print(json.dumps(result))
    else:
        for k in ("coupled_overhead_fraction_155", "coupled_reference_overhead_fraction_155", "goal_met_155") + tuple(
            f"coupled_{f}_over_kajishima_155" for f in forcings
        ):
            if k in metrics:
                print(f"  {k:<34} {metrics[k]['value']:.4g}")


if __name__ == "__main__":
    main()
