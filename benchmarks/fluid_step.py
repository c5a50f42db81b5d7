"""fluid-step benchmark: time per gas step on CPU (or GPU), its breakdown, and the peers beside it.

    python benchmarks/fluid_step.py [--json] [--grids n32,n64,n128,walls64,bed6] [--no-peers]

Grids: ``nN`` periodic N^3 cube; ``walls64`` 64^3 lid-driven cavity (no-slip on every face, the
icoFoam case); ``bed6`` / ``bed15`` the fluidized-bed box (150 x 20 x 300 mm) at d_p/h = 6
(90 x 12 x 180) / 15 (225 x 30 x 450): no-slip side walls, uniform inlet at the bottom, pressure
outlet at the top, air. float32. Each figure is the median of ``--reps`` timed calls of a jitted
``lax.scan`` over ``--inner`` steps, after a warm-up call whose time is reported as compile time.
Peers (each skipped with a message when absent): jax-cfd (PyPI) ``semi_implicit_navier_stokes``
with van Leer advection and ``solve_fast_diag(rfft)`` (periodic) or ``solve_cg`` (rtol = atol =
1e-5, from q = 0 every step; jax-cfd 0.2.1 cannot advect on walled grids, so its CG step is timed
on the periodic grid), and OpenFOAM icoFoam (PISO, PCG/DIC, one core) on the 64^3 cavity.
``speedup_vs_<peer>`` = peer time / our time. The roofline fraction is (compulsory traffic of a
step: read u, rhs_prev, p and write them, 14 floats per cell) / step time / triad bandwidth.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ibmdem_jax.fluid import (
    FluidStatic,
    divergence_face_to_centre,
    gradient_centre_to_face,  # noqa: E402
    init_state,
    make_fluid_step,
    make_params,
    make_poisson_solver,
)
from ibmdem_jax.fluid.solver import advection_tendency, diffusion_tendency  # noqa: E402
from ibmdem_jax.fluid.timestep import time_step  # noqa: E402
from ibmdem_jax.fluid.grid import Grid  # noqa: E402
from benchmarks import report  # noqa: E402

PER = ("periodic", "periodic")
WALLS = ("wall", "wall")


def grid_case(name: str):
    """(static, params, initial velocity) of a named benchmark grid."""
    if name.startswith("n"):
        n = int(name[1:])
        st = FluidStatic(Grid.from_extent((2 * np.pi,) * 3, (n,) * 3), (PER, PER, PER))
        p = make_params(st, nu=1e-3)
        x, y, z = st.grid.mesh()
        rng = np.random.default_rng(0)
        u = 0.5 * rng.standard_normal((3,) + st.grid.shape).astype(np.float32)
        u0 = (
            np.stack(
                [np.sin(x) * np.cos(y) * np.cos(z) + 0 * u[0], -np.cos(x) * np.sin(y) * np.cos(z) + 0 * u[1], 0 * u[2]]
            )
            + 0.05 * u
        )
        return st, p, u0
    if name == "walls64":
        st = FluidStatic(Grid.from_extent((0.1,) * 3, (64,) * 3), (WALLS, WALLS, WALLS))
        lid = np.zeros((3, 2, 3))
        lid[2, 1, 0] = 1.0
        return st, make_params(st, nu=0.01, wall_velocity=lid), None
    if name.startswith("bed"):
        r = int(name[3:])
        h = 0.010 / r
        shape = tuple(int(round(e / h)) for e in (0.150, 0.020, 0.300))
        st = FluidStatic(Grid(shape, (h,) * 3), (WALLS, WALLS, ("inlet", "outlet")))
        p = make_params(st, nu=1.81e-5 / 1.205, rho=1.205, gravity=(0, 0, -9.81), inlet_velocity=2.8)
        return st, p, None
    raise ValueError(f"unknown grid {name!r}")


def timed(fn, *args, reps=3):
    """(compile + first call seconds, median seconds of ``reps`` calls)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    return first, float(np.median(ts))


def bench_ours(name: str, inner: int, reps: int, breakdown: bool = True) -> dict:
    st, p, u0 = grid_case(name)
    state = init_state(st, u0)
    step = make_fluid_step(st)
    run = jax.jit(lambda s, p: jax.lax.scan(lambda c, _: (step(c, p), None), s, None, length=inner)[0])
    t0 = time.perf_counter()
    state = jax.block_until_ready(run(state, p))  # compile, and develop a non-trivial field
    compile_s = time.perf_counter() - t0
    _, t = timed(run, state, p, reps=reps)
    out = {
        "step_ms": 1e3 * t / inner,
        "compile_s": compile_s,
        "cells": st.grid.n_cells,
        "mcups": st.grid.n_cells / (t / inner) / 1e6,
        "shape": st.grid.shape,
        "dt": float(time_step(state.u, st, p)),
    }
    if breakdown:
        u = jax.block_until_ready(run(state, p)).u
        solve = make_poisson_solver(st)
        dt = jnp.float32(1e-3)
        rhs = divergence_face_to_centre(u, st, p) / dt
        parts = {
            "advect": jax.jit(lambda u: advection_tendency(u, st, p)),
            "diffuse": jax.jit(lambda u: diffusion_tendency(u, st, p)),
            "pressure": jax.jit(solve),
            "correct": jax.jit(
                lambda u, phi: (divergence_face_to_centre(u, st, p), u - dt * gradient_centre_to_face(phi, st))
            ),
        }
        args = {"advect": (u,), "diffuse": (u,), "pressure": (rhs,), "correct": (u, rhs)}
        for k, f in parts.items():
            out[f"{k}_ms"] = 1e3 * timed(f, *args[k], reps=max(reps, 5))[1]
    return out


def fft_floor_ms(shape, reps=10) -> float:
    x = jnp.asarray(np.random.default_rng(1).random(shape), jnp.float32)
    f = jax.jit(lambda x: jnp.fft.irfftn(jnp.fft.rfftn(x), s=x.shape))
    return 1e3 * timed(f, x, reps=reps)[1]


def triad_gb_s() -> dict:
    """STREAM-like triad bandwidth (GB/s): ``triad.c`` (OpenMP, 3 x 200 MB float32) built with the
    system C compiler, for 1 thread and all threads; falls back to a jitted XLA triad without one."""
    import shutil
    import tempfile

    src = os.path.join(os.path.dirname(os.path.abspath(__file__)), "triad.c")
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc:
        with tempfile.TemporaryDirectory() as tmp:
            exe = os.path.join(tmp, "triad")
            try:
                subprocess.run([cc, "-O2", "-fopenmp", src, "-o", exe], check=True, capture_output=True)
                out = {}
                for label, threads in (("one", "1"), ("all", str(os.cpu_count() or 1))):
                    r = subprocess.run(
                        [exe], env=dict(os.environ, OMP_NUM_THREADS=threads), check=True, capture_output=True, text=True
                    )
                    out[label] = float(r.stdout.split()[0])
                out["source"] = "triad.c"
                return out
            except Exception:  # noqa: BLE001 - fall back to XLA below
                pass
    n = 32 * 2**20
    b, c = jnp.ones(n, jnp.float32), jnp.full(n, 2.0, jnp.float32)
    _, t = timed(jax.jit(lambda b, c: b + 3.0 * c), b, c, reps=10)
    bw = 3 * 4 * n / t / 1e9
    return {"one": bw, "all": bw, "source": "xla"}


def bench_jaxcfd(n: int, solver: str, inner: int, reps: int):
    """jax-cfd's periodic step (peer script's settings) in ms, or a string saying why it is absent."""
    try:
        import jax_cfd.base as cfd
        from jax_cfd.base import funcutils, pressure
    except Exception as exc:  # noqa: BLE001
        return f"jax-cfd not installed ({exc.__class__.__name__}: {exc}); pip install jax-cfd"
    grid = cfd.grids.Grid((n,) * 3, domain=[(0, 2 * np.pi)] * 3)
    dt = cfd.equations.stable_time_step(2.0, 0.5, 1e-3, grid)
    v0 = cfd.initial_conditions.filtered_velocity_field(jax.random.PRNGKey(0), grid, 2.0, 4)
    v0 = tuple(
        cfd.grids.GridVariable(cfd.grids.GridArray(u.data.astype(jnp.float32), u.offset, u.grid), u.bc) for u in v0
    )
    if solver == "cg":
        psolve = functools.partial(pressure.solve_cg, rtol=1e-5, atol=1e-5, maxiter=1000)
    else:
        psolve = functools.partial(pressure.solve_fast_diag, implementation="rfft")
    step = cfd.equations.semi_implicit_navier_stokes(
        density=1.0, viscosity=1e-3, dt=dt, grid=grid, pressure_solve=psolve
    )
    run = jax.jit(funcutils.repeated(step, inner))
    v = run(v0)
    _, t = timed(run, v, reps=reps)
    return 1e3 * t / inner


ICOFOAM_DT = 5e-4  # the peer's step (Courant 0.32 at 64^3, lid 1 m/s, 0.1 m box)


def bench_icofoam(n: int, steps: int):
    here = os.path.dirname(os.path.abspath(__file__))
    sys.path.insert(0, here)
    import icofoam_cavity

    if not icofoam_cavity.available():
        return "OpenFOAM icoFoam not found on PATH (Debian: apt-get install openfoam)"
    try:
        return 1e3 * icofoam_cavity.seconds_per_step(n, steps, dt=ICOFOAM_DT)["s_per_step"]
    except Exception as exc:  # noqa: BLE001
        return f"icoFoam run failed: {exc}"


def one_thread_step_ms(name: str, inner: int, reps: int):
    """Our step with XLA limited to one thread (subprocess), for the per-core comparison."""
    env = dict(
        os.environ, XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1", OMP_NUM_THREADS="1"
    )
    cmd = [sys.executable, os.path.abspath(__file__), "--_one", name, "--inner", str(inner), "--reps", str(reps)]
    try:
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, timeout=900).stdout
        return float(out.strip().splitlines()[-1])
    except Exception as exc:  # noqa: BLE001
        return f"one-thread run failed: {exc}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--grids", default="n32,n64,n128,walls64,bed6")
    ap.add_argument("--inner", type=int, default=10)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--icofoam-steps", type=int, default=5)
    ap.add_argument("--_one", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a._one:
        print(bench_ours(a._one, a.inner, a.reps, breakdown=False)["step_ms"])
        return
    t_start = time.perf_counter()
    metrics, notes = {}, []
    m = lambda k, v, unit: metrics.__setitem__(k, {"value": float(v), "unit": unit})
    grids = [g for g in a.grids.split(",") if g]
    ours = {}
    for g in grids:
        inner = a.inner if g not in ("n128", "bed15") else max(2, a.inner // 2)
        r = ours[g] = bench_ours(g, inner, a.reps)
        tag = g
        m(f"step_ms_{tag}", r["step_ms"], "ms")
        m(f"mcups_{tag}", r["mcups"], "Mcell/s")
        m(f"compile_s_{tag}", r["compile_s"], "s")
        for k in ("advect", "diffuse", "pressure", "correct"):
            m(f"{k}_ms_{tag}", r[f"{k}_ms"], "ms")
    if "n64" in ours or "walls64" in ours or "bed6" in ours:
        fft = fft_floor_ms((64, 64, 64))
        m("fft_roundtrip_ms_n64", fft, "ms")
        for g, key in (("n64", "pressure_over_fft_n64"), ("walls64", "pressure_over_fft_walls64")):
            if g in ours:
                m(key, ours[g]["pressure_ms"] / fft, "x")
        if "bed6" in ours:
            fft_bed = fft_floor_ms(ours["bed6"]["shape"])
            m("fft_roundtrip_ms_bed6", fft_bed, "ms")
            m("pressure_over_fft_bed6", ours["bed6"]["pressure_ms"] / fft_bed, "x")
    tri = triad_gb_s()
    m("triad_gb_s", tri["all"], "GB/s")
    m("triad_gb_s_1thread", tri["one"], "GB/s")
    if "n64" in ours:
        bytes_step = 14 * 4 * ours["n64"]["cells"]
        m("roofline_fraction_n64", bytes_step / (ours["n64"]["step_ms"] * 1e-3) / (tri["all"] * 1e9), "fraction")
    if not a.no_peers:
        for n, solver, key in ((64, "rfft", "jaxcfd_n64"), (128, "rfft", "jaxcfd_n128"), (64, "cg", "jaxcfd_cg_n64")):
            ref = "walls64" if solver == "cg" else f"n{n}"
            if ref not in ours and f"n{n}" not in ours:
                continue
            inner = a.inner if n == 64 else max(2, a.inner // 2)
            r = bench_jaxcfd(n, solver, inner, a.reps)
            if isinstance(r, str):
                notes.append(f"skipped jax-cfd ({key}): {r}")
                continue
            m(f"{key}_step_ms", r, "ms")
            ref = ref if ref in ours else f"n{n}"
            m(f"speedup_vs_{key}", r / ours[ref]["step_ms"], "x")
        if "walls64" in ours:
            r = bench_icofoam(64, a.icofoam_steps)
            if isinstance(r, str):
                notes.append(f"skipped icoFoam: {r}")
            else:
                m("icofoam_step_ms_n64", r, "ms")
                m("speedup_vs_icofoam_n64", r / ours["walls64"]["step_ms"], "x")
                # icoFoam is implicit in diffusion (dt = 5e-4 s here); our explicit step is limited by
                # the viscous number at this low cell Reynolds number, so also compare per simulated second
                m("dt_walls64", ours["walls64"]["dt"], "s")
                m(
                    "speedup_vs_icofoam_n64_per_simulated_time",
                    (r / ICOFOAM_DT) / (ours["walls64"]["step_ms"] / ours["walls64"]["dt"]),
                    "x",
                )
                one = one_thread_step_ms("walls64", a.inner, a.reps)
                if isinstance(one, str):
                    notes.append(one)
                else:
                    m("step_ms_walls64_1thread", one, "ms")
                    m("speedup_vs_icofoam_n64_1thread", r / one, "x")
    result = report.result("fluid-step", metrics, t_start)
    for note in notes:
        print(note, file=sys.stderr if a.json else sys.stdout)
    if a.json:
        print(json.dumps(result))
        return
    print(f"fluid-step on {result['device']} ({result['runtime_s']} s)")
    print(
        f"{'grid':>8} {'cells':>9} {'ms/step':>9} {'Mcell/s':>8} {'advect':>7} {'diffuse':>7} "
        f"{'pressure':>8} {'correct':>7} {'compile s':>9}"
    )
    for g, r in ours.items():
        print(
            f"{g:>8} {r['cells']:>9} {r['step_ms']:>9.2f} {r['mcups']:>8.1f} {r['advect_ms']:>7.2f} "
            f"{r['diffuse_ms']:>7.2f} {r['pressure_ms']:>8.2f} {r['correct_ms']:>7.2f} {r['compile_s']:>9.2f}"
        )
    for k, v in metrics.items():
        if k.split("_ms_")[0] not in ("advect", "diffuse", "pressure", "correct", "step") and not k.startswith(
            ("mcups", "compile")
        ):
            print(f"  {k:<34} {v['value']:>10.4g} {v['unit']}")


if __name__ == "__main__":
    main()
