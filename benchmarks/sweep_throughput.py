"""sweep-throughput: simulations per hour of a batched sweep against a loop of single runs.

    python benchmarks/sweep_throughput.py [--json] [--quick] [--no-bed] [--no-sharded]

* DEM: the H0 = 50 mm pour (``experiments/pour_h50.toml``: 110 cylinders x 21 spheres from the
  lattice, 0.3 s simulated, frames every 10 ms), as a sweep of B seed replicas (velocity jitter
  0.05 m/s) for B = 1, 4, 16, 64 (``--quick``: 1, 4, 16), through ``sweep.run`` (the ``ibmdem run``
  path, run file written). Each configuration runs twice in the process; the second (compiled)
  run is timed, the difference is reported as compile time.
* bed: the coupled H0 = 50 mm bed at d_p/dx = 4 from its fluidized state (``bed_h50_fluidized.h5``,
  made by ``benchmarks/bed.py`` when missing, ~4 min), 0.05 s simulated (``--quick``: 0.01 s), B =
  1, 4, 16 (``--quick``: 1, 4) replicas whose body velocities differ by up to 0.05 m/s.
* The loop baseline: single runs (``simulation.run`` / ``coupled_run.run``) in the same process
  on the same machine; a loop of B single runs takes B times one (median of the timed runs).
* ``sharded4_over_unsharded``: the B = 16 DEM sweep over 4 virtual CPU devices
  (``XLA_FLAGS=--xla_force_host_platform_device_count=4``, a subprocess) over its one-device time;
  ``shardedN_over_unsharded`` and ``speedup_vs_loop_b16_dem_shardedN`` the same with one virtual
  device per core (N = ``os.cpu_count()``).

Metrics: ``sims_per_hour_dem_bB`` / ``_bed_bB``, ``speedup_vs_loop_bB_dem`` / ``_bed`` = the
loop's time for B runs over the batch's, ``compile_s_*``, ``sharded4_over_unsharded``.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time
import tomllib

import jax
import jax.numpy as jnp
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ibmdem_jax.run import coupled as coupled_run  # noqa: E402
from ibmdem_jax.scene import runfile as io  # noqa: E402
from ibmdem_jax.scene import build as scenes  # noqa: E402
from ibmdem_jax.run import dem as simulation  # noqa: E402
from ibmdem_jax.run import sweep  # noqa: E402
from ibmdem_jax.studies.packed_bed import ensure_packing  # noqa: E402
from benchmarks import report  # noqa: E402

POUR = ROOT / "experiments" / "pour_h50.toml"
BED = ROOT / "experiments" / "bed_h50_cpu.toml"
SIM_DEM = 0.3


def pour_raw(end: float = SIM_DEM) -> dict:
    raw = tomllib.loads(POUR.read_text())
    raw["time"].update(end=end, stop_at_rest=False)
    raw["output"].update(interval=0.01, checkpoint_interval=0.0)
    return raw


def dem_batch(B: int, workdir: pathlib.Path) -> tuple[float, float]:
    """(wall of the timed run, compile estimate) of a B-member pour sweep through ``sweep.run``."""
    raw = pour_raw()
    raw["sweep"] = {"seeds": B, "seed_mode": "velocity", "seed_velocity": 0.05}
    spec = sweep.parse(raw["sweep"], scenes.schema.validate(raw))
    walls = []
    for rep in range(2):
        t0 = time.perf_counter()
        sweep.run(copy.deepcopy(raw), spec, workdir / f"dem_b{B}_{rep}.h5", base_dir=POUR.parent, progress=False)
        walls.append(time.perf_counter() - t0)
    return walls[1], walls[0] - walls[1]


def dem_single(workdir: pathlib.Path, reps: int = 3) -> float:
    """Median wall of single pours (compiled), as ``ibmdem run`` runs them (run file written)."""
    sc = scenes.build(pour_raw(), base_dir=POUR.parent)
    walls = []
    for rep in range(reps + 1):
        w = io.RunWriter(workdir / f"single_{rep}.h5", sc.static.n_bodies)
        t0 = time.perf_counter()
        simulation.run(sc.static, sc.params, sc.state, SIM_DEM, writer=w, output_interval=0.01, progress=False)
        walls.append(time.perf_counter() - t0)
    return float(np.median(walls[1:]))


def _bed_setup(sim: float, n: int = 4):
    from benchmarks.bed import ensure_fluidized

    ensure_packing()
    ensure_fluidized()
    from benchmarks.bed import FLUIDIZED

    scene = scenes.load(
        BED, [f"fluid.cells_per_diameter={n}", "boundary.ramp_time=0", f"time.end={sim}", "output.fields_every=0"]
    )
    c = scene.coupled
    bodies, _ = io.read_checkpoint(FLUIDIZED, c.static.dem)
    return c, c.state._replace(bodies=bodies)


def _replicate(state, B: int, jitter: float = 0.05):
    tile = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(jnp.asarray(a), (B,) + jnp.shape(a)), state)
    v = np.asarray(tile.bodies.velocity).copy()
    rng = np.random.default_rng(0)
    v[1:] += rng.uniform(-jitter, jitter, v[1:].shape)
    return tile._replace(bodies=tile.bodies._replace(velocity=jnp.asarray(v, tile.bodies.velocity.dtype)))


def bed_runs(Bs, sim: float) -> dict:
    """Wall of the compiled runs: single (median of 2) and each batch size."""
    from ibmdem_jax.run import loop as runner

    c, state = _bed_setup(sim)
    out = {}
    walls = []
    for _ in range(3):
        t0 = time.perf_counter()
        coupled_run.run(c.static, c.params, state, sim, chunk_steps=500, progress=False)
        walls.append(time.perf_counter() - t0)
    out["single"], out["compile_single"] = float(np.median(walls[1:])), walls[0] - float(np.median(walls[1:]))
    for B in Bs:
        sb = _replicate(state, B)
        pb = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(jnp.asarray(a), (B,) + jnp.shape(a)), c.params)
        model = coupled_run.CoupledModel(c.static, 0.2, batched=True)
        model._step0, model._dem0 = np.asarray(sb.fluid.step), np.asarray(sb.bodies.step)
        walls = []
        for _ in range(2):
            t0 = time.perf_counter()
            runner.run(model, pb, sb, sim, output_interval=sim / 5, chunk_steps=500, progress=False)
            walls.append(time.perf_counter() - t0)
        out[B], out[f"compile_{B}"] = walls[1], walls[0] - walls[1]
    return out


SHARDED = """
import os, sys, json, time, pathlib
os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=" + sys.argv[4]
sys.path.insert(0, sys.argv[1])
from benchmarks.sweep_throughput import dem_batch
wall, comp = dem_batch(int(sys.argv[2]), pathlib.Path(sys.argv[3]))
print(json.dumps({"wall": wall, "compile": comp}))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="B up to 16 (DEM) / 4 (bed), 0.01 s of bed")
    ap.add_argument("--no-bed", action="store_true")
    ap.add_argument("--no-sharded", action="store_true")
    a = ap.parse_args(argv)
    t_start = time.perf_counter()
    m = {}
    log = (lambda *x: print(*x, file=sys.stderr)) if not a.json else (lambda *x: print(*x, file=sys.stderr))
    dem_Bs = (1, 4, 16) if a.quick else (1, 4, 16, 64)
    with tempfile.TemporaryDirectory() as td:
        wd = pathlib.Path(td)
        single = dem_single(wd)
        m["dem_single_wall_s"] = {"value": single, "unit": "s"}
        m["sims_per_hour_dem_loop"] = {"value": 3600.0 / single, "unit": "1/h"}
        log(f"DEM single pour (0.3 s): {single:.2f} s")
        for B in dem_Bs:
            wall, comp = dem_batch(B, wd)
            m[f"sims_per_hour_dem_b{B}"] = {"value": 3600.0 * B / wall, "unit": "1/h"}
            m[f"speedup_vs_loop_b{B}_dem"] = {"value": B * single / wall, "unit": "x"}
            m[f"compile_s_dem_b{B}"] = {"value": comp, "unit": "s"}
            log(f"DEM batch {B}: {wall:.2f} s ({B * single / wall:.2f}x the loop), compile ~{comp:.1f} s")
            if B == 16:
                wall16 = wall
        if not a.no_sharded:
            env = dict(os.environ, PYTHONPATH=str(ROOT))
            # 4 virtual devices (the sharding test's layout), and one per core: a single DEM run uses
            # one core (taskset -c 0 times the same step), so a device per core is the layout to use
            for ndev in sorted({4, os.cpu_count() or 1} - {1}):
                r = subprocess.run(
                    [sys.executable, "-c", SHARDED, str(ROOT), "16", td, str(ndev)],
                    capture_output=True,
                    text=True,
                    env=env,
                    timeout=3600,
                )
                if r.returncode == 0:
                    sh = json.loads(r.stdout.strip().splitlines()[-1])
                    m[f"sharded{ndev}_wall_s_dem_b16"] = {"value": sh["wall"], "unit": "s"}
                    m[f"sharded{ndev}_over_unsharded"] = {"value": sh["wall"] / wall16, "unit": "x"}
                    m[f"speedup_vs_loop_b16_dem_sharded{ndev}"] = {"value": 16 * single / sh["wall"], "unit": "x"}
                    log(
                        f"DEM batch 16 over {ndev} virtual devices: {sh['wall']:.2f} s ({sh['wall'] / wall16:.2f}x "
                        f"unsharded, {16 * single / sh['wall']:.2f}x the loop)"
                    )
                else:
                    log("sharded run failed:", r.stderr[-1500:])
    if not a.no_bed:
        sim = 0.01 if a.quick else 0.05
        Bs = (4,) if a.quick else (4, 16)
        r = bed_runs(Bs, sim)
        m["bed_single_wall_s"] = {"value": r["single"], "unit": "s"}
        m["bed_sim_s"] = {"value": sim, "unit": "s"}
        m["sims_per_hour_bed_loop"] = {"value": 3600.0 / r["single"], "unit": "1/h"}
        m["sims_per_hour_bed_b1"] = m["sims_per_hour_bed_loop"]
        for B in Bs:
            m[f"sims_per_hour_bed_b{B}"] = {"value": 3600.0 * B / r[B], "unit": "1/h"}
            m[f"speedup_vs_loop_b{B}_bed"] = {"value": B * r["single"] / r[B], "unit": "x"}
            m[f"compile_s_bed_b{B}"] = {"value": r[f"compile_{B}"], "unit": "s"}
            log(f"bed batch {B}: {r[B]:.1f} s for {sim} s simulated ({B * r['single'] / r[B]:.2f}x the loop)")
    out = report.result("sweep-throughput", m, t_start)
    print(json.dumps(out) if a.json else json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
