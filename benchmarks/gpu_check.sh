#!/usr/bin/env bash
# GPU check of every speed goal (prepared; run it where a GPU and jax[cuda] are available): the gas
# step, the IBM and the coupled bed, batched sweeps, the gradient cost, the DEM pour and the
# unresolved model's scale. Runs fluid-step on the fluidized-bed grid at d_p/h = 15 (225 x 30 x 450
# = 3.04 M cells) and at d_p/h = 6, plus the 128^3 periodic cube, without peers; not yet run on a
# GPU, so its length there is unmeasured (the parts are in order of importance: cut it at any line). Prints JSON lines
# and a readable table; record the figures in the README's benchmark table with the device name.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
"$PY" -c "import jax; print('devices:', jax.devices())"
"$PY" -c "import jax, sys; sys.exit(0 if jax.devices()[0].platform == 'gpu' else 1)" \
  || echo "warning: no GPU visible to JAX; the figures below are CPU figures" >&2
"$PY" benchmarks/fluid_step.py --grids bed15,bed6,n128 --no-peers --inner 10 --reps 5 --json
"$PY" benchmarks/fluid_step.py --grids bed15 --no-peers --inner 10 --reps 5
# IBM cost and the coupled bed at the seed's resolution (d_p/h = 15): wall time per simulated second
# over 10 ms after a 10 ms start-up, and the device memory in use at the end.
"$PY" benchmarks/ibm_cost.py --resolutions 6,15 --json
"$PY" benchmarks/bed.py --resolutions 15 --sim 0.01 --json
"$PY" -c "import jax; d = jax.devices()[0]; s = getattr(d, 'memory_stats', lambda: None)(); print('device memory:', (s or {}).get('peak_bytes_in_use'))"
# Batched sweeps: the H0 = 50 mm pour as one batch of 64 seed replicas (0.3 s each) against single
# pours, and the DEM gradient cost (issue 15 / 16 figures on the GPU).
"$PY" - <<'PY'
import copy, json, pathlib, sys, tempfile, time
sys.path.insert(0, ".")
from benchmarks.sweep_throughput import dem_batch, dem_single
with tempfile.TemporaryDirectory() as td:
    wd = pathlib.Path(td)
    single = dem_single(wd, reps=2)
    for B in (16, 64, 256):
        wall, comp = dem_batch(B, wd)
        print(json.dumps({"case": "sweep-dem-gpu", "batch": B, "wall_s": wall, "compile_s": comp,
                          "single_s": single, "speedup_vs_loop": B * single / wall,
                          "sims_per_hour": 3600 * B / wall}), flush=True)
PY
"$PY" benchmarks/grad_cost.py --no-bed --json
# The DEM pour against its step-size and width scaling (issue 17; LIGGGHTS is not on the GPU machine,
# so the peer columns come from the CPU table), and the unresolved model's scale (issue 19).
"$PY" benchmarks/dem_pour.py --json --scaling --no-peer
"$PY" benchmarks/meso_scale.py --json --sizes 110,440,1760,3120
