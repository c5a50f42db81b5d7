"""meso-scale: wall time per simulated second of the unresolved model against particle count, and
its speed against the resolved model on the same bed.

    python benchmarks/meso_scale.py [--json] [--quick]

Beds: the seed's H0 = 50 mm packing (``pour_h50.h5``, 110 cylinders; poured when missing) tiled
k × k in width (x) and height (z) in a box k times as wide and tall (k = 1, 2, 4: 110, 440, 1,760
cylinders) and a 2,000-cylinder bed (k = 4 plus a 240-cylinder fifth row of tiles), all 20 mm
deep, at u_s = 2.8 m/s, the scene of ``experiments/bed_h50_meso.toml`` (20 mm-class cells,
Gidaspow). Tiled beds start packed and fluidize like a poured one; the timing is what matters.
The 110-cylinder bed runs a warm-up of 0.3 s (compilation, and past the 0.1 s inlet ramp: the bed
is fluidizing), the larger ones 0.05 s (their cost per particle-step is what is compared; a 0.3 s
warm-up of the 2,000-cylinder bed alone takes 6 minutes here); then 0.1 s simulated (``--quick``:
0.05 s) is timed. The resolved model: the same
110-cylinder bed at d_p/Δ = 5 from the fluidized state of ``benchmarks/bed.py`` (its particles at
0.4 s put into a fresh gas at u_s, no ramp; ``fluidized_coupled``), 5 ms warm-up, 10 ms timed.

``--sizes`` takes any N ≥ 110 (k × k tiles and further rows of k tiles), e.g. ``--sizes 110,2000,10000``.
Metrics: ``wall_s_per_sim_s_N`` (N cylinders), ``cost_per_particle_step_us_N`` (wall / (N · DEM
steps)), ``speedup_vs_resolved_dp5`` (resolved wall per simulated second over the unresolved one,
110 cylinders), ``cost_per_particle_ratio_N`` (N over 110).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.report import result  # noqa: E402


def tiled(frame: dict, k: int, extra_row: int = 0):
    """The packing tiled k × k (x by z), plus ``extra_row`` bodies in further rows of k tiles."""
    x, q = frame["position"], frame["orientation"]
    top = float(x[:, 2].max()) + 0.006
    pos, ori = [], []
    for iz in range(k + int(np.ceil(extra_row / (len(x) * k)))):
        for ix in range(k):
            pos.append(x + np.array([0.15 * ix, 0.0, top * iz]))
            ori.append(q)
    pos, ori = np.concatenate(pos), np.concatenate(ori)
    n = len(x) * k * k + extra_row
    return pos[:n], ori[:n], top


def meso_raw(k: int, pos, ori, height: float, workdir: pathlib.Path) -> dict:
    """The meso bed scene with the tiled packing (written as a one-frame packing file, so the resting
    contacts' small overlaps are accepted as for any packing read from a run)."""
    import tomllib
    import h5py

    packing = workdir / f"tiled_{len(pos)}.h5"
    with h5py.File(packing, "w") as f:
        f["particles/position"] = pos[None]
        f["particles/orientation"] = ori[None]
        f["particles/velocity"] = np.zeros_like(pos)[None]
        f["particles/angular_velocity"] = np.zeros_like(pos)[None]
    raw = tomllib.loads((ROOT / "experiments" / "bed_h50_meso.toml").read_text())
    raw["domain"]["size"] = [0.15 * k, 0.02, max(0.3 * k, height)]
    raw["particles"]["packing"] = str(packing)
    raw["output"].update(fields_every=0, pressure_tap_height=0.2 * k)
    return raw


def time_run(c, warm: float, timed: float, state=None) -> dict:
    from ibmdem_jax.run import coupled as coupled_run

    state, _ = coupled_run.run(
        c.static,
        c.params,
        c.state if state is None else state,
        float(np.asarray(c.state.fluid.t if state is None else state.fluid.t)) + warm,
        output_interval=warm,
        progress=False,
    )
    t_start = float(np.asarray(state.fluid.t))
    d0 = int(np.asarray(state.bodies.step))
    t0 = time.perf_counter()
    state, _ = coupled_run.run(c.static, c.params, state, t_start + timed, output_interval=timed, progress=False)
    wall = time.perf_counter() - t0
    steps = int(np.asarray(state.bodies.step)) - d0
    return {"wall_s_per_sim_s": wall / timed, "dem_steps": steps, "wall_s": wall}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--sizes",
        default="110,440,1760,2000,10000",
        help="comma-separated bed sizes to time; the first must be 110. Any N >= 110: k x k tiles "
        "(k = floor(sqrt(N / 110))) plus the rest in further rows of k tiles",
    )
    args = ap.parse_args(argv)
    sizes = {int(v) for v in args.sizes.split(",")}
    t_start = time.perf_counter()
    from ibmdem_jax.scene import runfile as io
    from ibmdem_jax.scene import build as scenes
    from ibmdem_jax.studies.packed_bed import ensure_packing

    frame = io.read_final_frame(ensure_packing("pour_h50"))
    timed = 0.05 if args.quick else 0.1
    metrics, table = {}, []
    beds = []
    for n in sorted(sizes):
        k = max(1, int(np.floor(np.sqrt(n / 110.0))))
        if n < 110:
            ap.error(f"--sizes: {n} cannot be tiled (N >= 110)")
        beds.append((k, n - 110 * k * k))
    import tempfile

    workdir = pathlib.Path(tempfile.mkdtemp())
    for k, extra in beds:
        pos, ori, top = tiled(frame, k, extra)
        n = len(pos)
        rows = k + int(np.ceil(extra / (110 * k)))
        sc = scenes.build(meso_raw(k, pos, ori, top * (rows + 1) + 0.2, workdir), base_dir=ROOT / "experiments")
        r = time_run(sc.coupled, 0.3 if n == 110 else 0.05, timed)
        cost = r["wall_s"] / (n * r["dem_steps"]) * 1e6
        table.append({"cylinders": n, "grid": sc.coupled.info["grid_shape"], **r, "cost_per_particle_step_us": cost})
        metrics[f"wall_s_per_sim_s_{n}"] = {"value": r["wall_s_per_sim_s"], "unit": "s/s"}
        metrics[f"cost_per_particle_step_us_{n}"] = {"value": cost, "unit": "us"}
        print(json.dumps(table[-1]), file=sys.stderr, flush=True)
    from benchmarks.bed import fluidized_coupled

    c, state = fluidized_coupled(0.005, cells=5)
    rr = time_run(c, 0.002, 0.01, state)
    metrics["wall_s_per_sim_s_resolved_dp5"] = {"value": rr["wall_s_per_sim_s"], "unit": "s/s"}
    metrics["speedup_vs_resolved_dp5"] = {"value": rr["wall_s_per_sim_s"] / table[0]["wall_s_per_sim_s"], "unit": "x"}
    for row in table[1:]:
        n = row["cylinders"]
        metrics[f"cost_per_particle_ratio_{n}"] = {
            "value": row["cost_per_particle_step_us"] / table[0]["cost_per_particle_step_us"],
            "unit": "x",
        }
    out = result("meso-scale", metrics, t_start)
    out["table"] = table
    print(json.dumps(out) if args.json else json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
