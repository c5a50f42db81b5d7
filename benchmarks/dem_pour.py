"""dem-pour: the H0 = 70 mm pour of 10 mm x 10 mm cylinders (21-sphere clumps) vs LIGGGHTS.

Metrics: step_us / ns_per_sphere_step at the seed's dt = 5e-6 s (median of timed chunks, compile
excluded), the ensemble throughput (``member_steps_per_s``: a vmapped batch of B = 16 pours, each from its
own lattice seed, 4,000 steps at 5e-6 s from the lattice, median of 3 timed batches; beside it 16
LIGGGHTS pours of the same 20 ms, two processes at a time on the two cores: ``liggghts_member_steps_per_s``
from their loop times, and ``ensemble_speedup_vs_liggghts``), time_to_rest_s (wall time of the automatic-dt pour until rms body speed < rest
velocity, compile excluded; compile_s reported apart), settled_height_mm, and, when LIGGGHTS is
installed, the same pour in LIGGGHTS (same clump, k_n, k_t, e, mu, dt) with the ratios. Also the
error of the rebound velocity against dt and wall time (normal sphere-wall impact).

  python benchmarks/dem_pour.py [--json] [--quick] [--scaling | --scaling-only] [--no-peer]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

from ibmdem_jax.scene import build as scenes
from ibmdem_jax.run import dem as simulation
from ibmdem_jax.dem.model import collision_time, init_state, make_params
from ibmdem_jax.dem.shapes import make_shape

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
from benchmarks.peers import liggghts  # noqa: E402
from benchmarks.report import result  # noqa: E402

SCENE = os.path.join(os.path.dirname(HERE), "experiments", "pour_h70.toml")


def step_time(sc, dt: float, n: int = 1000, repeats: int = 3) -> tuple[float, float]:
    """Median wall µs per step over ``repeats`` chunks of ``n`` steps (after one compile chunk)."""
    params = sc.params._replace(dt=jnp.float32(dt))
    t0 = time.perf_counter()
    state = simulation.advance(sc.static, params, sc.state, n)
    jax.block_until_ready(state.position)
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        state = simulation.advance(sc.static, params, state, n)
        jax.block_until_ready(state.position)
        times.append((time.perf_counter() - t) / n * 1e6)
    return float(np.median(times)), compile_s


ENSEMBLE_B = 16
ENSEMBLE_STEPS = 4000  # 20 ms at 5e-6 s: the falling start, as the scaling runs


def ensemble_rate(sc, over, B: int = ENSEMBLE_B, n: int = ENSEMBLE_STEPS, repeats: int = 3) -> tuple[float, float]:
    """(member-steps per wall second, compile s) of a vmapped batch of B pours, member b from its
    scene's lattice with particles.seed = b, at dt = 5e-6 s; median of ``repeats`` timed batches."""
    from ibmdem_jax.dem.model import init_batch

    scs = [scenes.load(SCENE, [f"particles.seed={b}"] + over) for b in range(B)]
    st = sc.static
    params = jax.tree_util.tree_map(
        lambda a: jnp.broadcast_to(a, (B,) + a.shape), sc.params._replace(dt=jnp.float32(5e-6))
    )
    stack = lambda f: jnp.stack([getattr(x.state, f) for x in scs])
    state0 = init_batch(
        st, params, stack("position"), stack("orientation"), stack("velocity"), stack("angular_velocity")
    )
    chunk = simulation._chunk(st, True)
    go = lambda s: chunk(s, params, (np.asarray(s.step) + n).astype(np.int32), np.ones(B, bool), jnp.int32(n))
    t0 = time.perf_counter()
    jax.block_until_ready(go(state0).position)
    compile_s = time.perf_counter() - t0
    walls = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = go(state0)
        jax.block_until_ready(out.position)
        walls.append(time.perf_counter() - t)
        if np.any(np.asarray(out.error) & 0b10011):
            raise RuntimeError("ensemble pour: a member flagged an error")
    return B * n / float(np.median(walls)), compile_s


def liggghts_ensemble_rate(n_bodies: int, B: int = ENSEMBLE_B, n: int = ENSEMBLE_STEPS, workers: int = 2) -> dict:
    """B LIGGGHTS pours of n steps at 5e-6 s, ``workers`` processes at a time: member-steps per second
    from the runs' loop times (setup excluded, as ours excludes compile) and end to end."""
    from concurrent.futures import ThreadPoolExecutor

    def primes(start, count):  # LIGGGHTS wants insertion seeds that are primes above 10,000
        out, k = [], start
        while len(out) < count:
            if all(k % d for d in range(2, int(k**0.5) + 1)):
                out.append(k)
            k += 1
        return out

    seeds = primes(32452843, B)

    def one(b):
        with tempfile.TemporaryDirectory() as wd:
            return liggghts.run_pour(
                wd, n_bodies=n_bodies, dt=5e-6, t_max=n * 5e-6, rest_vrms=0.0, seed=seeds[b], timeout_s=1800
            )

    t0 = time.perf_counter()
    with ThreadPoolExecutor(workers) as ex:
        runs = list(ex.map(one, range(B)))
    wall = time.perf_counter() - t0
    loop_s = sum(r["liggghts_step_us_mean"] * 1e-6 * r["n_steps"] for r in runs)
    steps = sum(r["n_steps"] for r in runs)
    return {
        "rate": steps / (loop_s / workers),
        "wall_rate": steps / wall,
        "steps": steps,
        "step_us_concurrent": float(np.median([r["liggghts_step_us"] for r in runs])),
    }


def pour_to_rest(sc, rest_velocity: float):
    tim = sc.config["time"]
    # compile outside the timed run: one chunk from the same state
    t0 = time.perf_counter()
    simulation.advance(sc.static, sc.params, sc.state, min(tim["chunk_steps"], 250))
    compile_s = time.perf_counter() - t0
    state, summ = simulation.run(
        sc.static,
        sc.params,
        sc.state,
        tim["end"],
        output_interval=0.01,
        chunk_steps=250,
        stop_at_rest=True,
        rest_velocity=rest_velocity,
        rest_min_time=tim["rest_min_time"],
        progress=False,
    )
    return summ, compile_s


def error_vs_dt():
    """Rebound-velocity error of a sphere–wall impact (e = 0.59) against dt and wall time."""
    from ibmdem_jax.validation.dem import SPHERE, _runner, _static
    from ibmdem_jax.dem.walls import box_walls

    static = _static(SPHERE, 1, box_walls((0.2, 0.2, 0.2), faces=("z-",)))
    base = make_params(dt=1e-5, restitution=0.59, gravity=(0, 0, 0))
    tc = collision_time(base, static, 1, wall=True)
    rows = []
    for spc in (8, 16, 32, 64, 128):
        p = base._replace(dt=jnp.float32(tc / spc))
        run = _runner(static, 3 * spc, "none")
        s0 = init_state(static, p, [[0.1, 0.1, 0.005 + 0.25 * tc]], velocity=[[0, 0, -1.0]])
        jax.block_until_ready(run(s0, p)[0].position)
        t = time.perf_counter()
        s1, _ = run(s0, p)
        e = float(s1.velocity[0, 2])
        wall = time.perf_counter() - t
        rows.append(
            {"steps_per_collision": spc, "dt_s": tc / spc, "rebound_error_rel": abs(e / 0.59 - 1), "wall_s": wall}
        )
    return rows


SCALING_SPHERES = (1_000, 10_000, 100_000)


def scaling_scene(n_spheres: int, body: str, kernels):
    """A pour from a loose lattice of ``n_spheres`` spheres in a box 0.3 m tall and a x a wide, a
    chosen so the lattice (pitch 2.4 R_b; the clumps at the pour's 14.5 mm) fills about 3/4 of the height: 4 mm spheres
    (``body = "sphere"``) or the seed's 10 mm cylinders as 21-sphere clumps (n_spheres / 21 of them)."""
    if body == "sphere":
        d, n = 0.004, n_spheres
        over = [
            "particles.shape=sphere",
            "particles.template=1-sphere",
            f"particles.diameter={d}",
            f"particles.length={d}",
        ]
        r_b = d / 2
    else:
        n, over = round(n_spheres / 21), []
        r_b = make_shape("cylinder", 0.010, 0.010, "21-sphere").bounding_radius
    s = 0.0145 if body != "sphere" else 2.4 * r_b  # the pour's pitch for the clumps
    layers = int(0.75 * 0.3 / s)
    side = s * (np.ceil(np.sqrt(1.15 * n / layers)) + 1) + 2.002 * r_b
    over += [
        f"domain.size=[{side:.4f}, {side:.4f}, 0.3]",
        f"particles.count={n}",
        f"particles.spacing={s}",
        'domain.walls=["x-","x+","y-","y+","z-"]',
    ]
    return scenes.load(SCENE, over + list(kernels))


def chunk_memory_bytes(sc, n: int) -> int:
    """XLA's own account of one compiled chunk of ``n`` steps: arguments + outputs + temporaries."""
    chunk = simulation._chunk(sc.static, False)
    st = sc.state
    ma = chunk.lower(st, sc.params, st.step + n, True, jnp.int32(n)).compile().memory_analysis()
    return int(ma.argument_size_in_bytes + ma.output_size_in_bytes + ma.temp_size_in_bytes - ma.alias_size_in_bytes)


def scaling(kernels, peer: bool, sizes=SCALING_SPHERES, steps: int = 200) -> dict:
    """ns per sphere-step (median of 3 chunks of ``steps`` at 5e-6 s from the lattice: the falling
    start, lists rebuilt as bodies move) and memory per sphere at each size, for 1-sphere and 21-sphere
    bodies; their ratios 10^5 over 10^3 (flat = O(N)). LIGGGHTS beside it where installed: the same
    bodies (plain spheres: particletemplate/sphere), box, springs and Δt, inserted at random in the box
    (insert/pack) rather than on a lattice, timed over the same number of steps of its falling start."""
    m = {}
    for body in ("sphere", "clump"):
        for ns in sizes:
            sc = scaling_scene(ns, body, kernels)
            us, comp = step_time(sc, 5e-6, n=steps, repeats=3)
            tag = f"{body}_{ns:.0e}".replace("+0", "")
            per = us * 1e3 / sc.static.n_spheres
            m[f"scaling_{tag}_n_spheres"] = {"value": sc.static.n_spheres, "unit": "1"}
            m[f"scaling_{tag}_step_us"] = {"value": us, "unit": "us"}
            m[f"scaling_{tag}_ns_per_sphere_step"] = {"value": per, "unit": "ns"}
            m[f"scaling_{tag}_compile_s"] = {"value": comp, "unit": "s"}
            mem = chunk_memory_bytes(sc, steps)
            m[f"scaling_{tag}_bytes_per_sphere"] = {"value": mem / sc.static.n_spheres, "unit": "B"}
            if peer:
                side = sc.config["domain"]["size"][0]
                kw = dict(shape="sphere", diameter=0.004, skin=0.001) if body == "sphere" else {}
                with tempfile.TemporaryDirectory() as wd:
                    lg = liggghts.run_pour(
                        wd,
                        n_bodies=sc.static.n_bodies,
                        width=side,
                        depth=side,
                        dt=5e-6,
                        t_max=steps * 3 * 5e-6,
                        rest_vrms=0.0,
                        timeout_s=1800,
                        insert_z=(0.005, 0.29),
                        **kw,
                    )
                m[f"liggghts_scaling_{tag}_step_us"] = {"value": lg["liggghts_step_us"], "unit": "us"}
                m[f"liggghts_scaling_{tag}_ns_per_sphere_step"] = {
                    "value": lg["liggghts_ns_per_sphere_step"],
                    "unit": "ns",
                }
                m[f"scaling_{tag}_speedup_vs_liggghts"] = {"value": lg["liggghts_step_us"] / us, "unit": "x"}
            print(f"scaling {tag}: {per:.1f} ns/sphere-step, {mem / sc.static.n_spheres:.0f} B/sphere", file=sys.stderr)
        if len(sizes) < 2:
            continue
        lo, hi = (f"{body}_{v:.0e}".replace("+0", "") for v in (sizes[0], sizes[-1]))
        for q, unit in (("ns_per_sphere_step", "x"), ("bytes_per_sphere", "x")):
            m[f"scaling_{body}_{q}_1e5_over_1e3"] = {
                "value": m[f"scaling_{hi}_{q}"]["value"] / m[f"scaling_{lo}_{q}"]["value"],
                "unit": unit,
            }
    return m


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="40 bodies instead of the H0 = 70 mm bed")
    ap.add_argument(
        "--scaling",
        action="store_true",
        help="also 10^3, 10^4, 10^5 spheres (1-sphere and 21-sphere bodies): ns per sphere-step, memory per sphere",
    )
    ap.add_argument("--scaling-only", action="store_true", help="only the --scaling sizes (about 10 min)")
    ap.add_argument("--no-peer", action="store_true", help="skip LIGGGHTS")
    ap.add_argument("--no-ensemble", action="store_true", help="skip the B = 16 ensemble throughput")
    ap.add_argument(
        "--kernels",
        default="auto",
        choices=("auto", "native", "reference"),
        help="the DEM kernels (contact.kernels): the native CPU custom calls or the pure-JAX reference",
    )
    args = ap.parse_args()
    if args.scaling_only:
        t_start = time.perf_counter()
        kern = [f"contact.kernels={args.kernels}"]
        peer = not args.no_peer and liggghts.find_liggghts() is not None
        if not peer and not args.no_peer:
            print(liggghts.skip_message(), file=sys.stderr)
        _emit(result("dem-pour-scaling", scaling(kern, peer=peer), t_start), args.json)
        return
    over = (["particles.count=40"] if args.quick else []) + [f"contact.kernels={args.kernels}"]
    sc = scenes.load(SCENE, over)
    n, ns = sc.static.n_bodies, sc.static.n_spheres
    rest_v = sc.config["time"]["rest_velocity"]
    t_start = time.perf_counter()
    m = {}
    us, comp = step_time(sc, 5e-6)
    m["step_us"] = {"value": us, "unit": "us"}
    m["ns_per_sphere_step"] = {"value": us * 1e3 / ns, "unit": "ns"}
    m["compile_s"] = {"value": comp, "unit": "s"}
    if not args.no_ensemble:
        rate, comp_e = ensemble_rate(sc, over)
        m["member_steps_per_s"] = {"value": rate, "unit": "1/s"}
        m["ensemble_member_step_us"] = {"value": 1e6 / rate, "unit": "us"}
        m["ensemble_compile_s"] = {"value": comp_e, "unit": "s"}
    summ, comp2 = pour_to_rest(sc, rest_v)
    m["time_to_rest_s"] = {"value": summ["wall_s"], "unit": "s"}
    m["sim_time_to_rest_s"] = {"value": summ["sim_time_s"], "unit": "s"}
    m["auto_dt_s"] = {"value": sc.dt_info["dt"], "unit": "s"}
    m["auto_dt_step_us"] = {"value": summ["wall_s"] / max(summ["steps"], 1) * 1e6, "unit": "us"}
    m["settled_height_mm"] = {"value": summ["bed_height"] * 1e3, "unit": "mm"}
    m["n_bodies"] = {"value": n, "unit": "1"}
    m["n_spheres"] = {"value": ns, "unit": "1"}
    for row in error_vs_dt():
        m[f"rebound_error_rel_spc{row['steps_per_collision']}"] = {"value": row["rebound_error_rel"], "unit": "1"}
        m[f"rebound_wall_s_spc{row['steps_per_collision']}"] = {"value": row["wall_s"], "unit": "s"}
    if args.no_peer:
        print("LIGGGHTS: skipped (--no-peer)", file=sys.stderr)
    elif liggghts.find_liggghts() is None:
        print(liggghts.skip_message(), file=sys.stderr)
    else:
        with tempfile.TemporaryDirectory() as wd:
            lg = liggghts.run_pour(
                wd,
                n_bodies=n,
                dt=5e-6,
                rest_vrms=rest_v,
                rest_min_time=sc.config["time"]["rest_min_time"],
                timeout_s=1800,
            )
        m["liggghts_step_us"] = {"value": lg["liggghts_step_us"], "unit": "us"}
        m["liggghts_time_to_rest_s"] = {"value": lg["liggghts_time_to_rest_s"], "unit": "s"}
        m["liggghts_sim_time_to_rest_s"] = {"value": lg["liggghts_sim_time_to_rest_s"], "unit": "s"}
        m["liggghts_settled_height_mm"] = {"value": lg["liggghts_settled_height_mm"], "unit": "mm"}
        m["speedup_vs_liggghts"] = {"value": lg["liggghts_step_us"] / us, "unit": "x"}
        if not args.no_ensemble:
            le = liggghts_ensemble_rate(n)
            m["liggghts_member_steps_per_s"] = {"value": le["rate"], "unit": "1/s"}
            m["liggghts_member_steps_per_s_wall"] = {"value": le["wall_rate"], "unit": "1/s"}
            m["liggghts_step_us_two_processes"] = {"value": le["step_us_concurrent"], "unit": "us"}
            m["ensemble_speedup_vs_liggghts"] = {"value": m["member_steps_per_s"]["value"] / le["rate"], "unit": "x"}
        m["time_to_rest_speedup_vs_liggghts"] = {"value": lg["liggghts_time_to_rest_s"] / summ["wall_s"], "unit": "x"}
    if args.scaling:
        m.update(scaling(over[-1:], peer=not args.no_peer and liggghts.find_liggghts() is not None))
    _emit(result("dem-pour", m, t_start), args.json)


def _emit(out: dict, as_json: bool):
    if as_json:
        print(json.dumps(out))
    else:
        for k, v in out["metrics"].items():
            print(f"{k:44s} {v['value']:.6g} {v['unit']}")


if __name__ == "__main__":
    main()
