"""grad-cost: the cost of a gradient through a whole rollout — backward/forward wall-time ratio and
memory at 1x, 4x and 16x the horizon, checkpointed (``gradients.rollout``) against storing every step.

    python benchmarks/grad_cost.py [--json] [--quick] [--no-bed | --no-dem]

* DEM: the H0 = 50 mm pour (110 cylinders x 21 spheres, float32) from its collapse phase (the
  lattice run 0.15 s first), observable 2<z> after H steps, gradient with respect to (e, mu_pp,
  mu_pw, k_n, k_t); H = 100, 400, 1600 steps (``--quick``: 50, 200, 800).
* bed: the coupled bed at d_p/dx = 4 from its fluidized state (``bed_h50_fluidized.h5``, made by
  ``benchmarks/bed.py`` when missing), observable the mean pressure drop over H gas steps, gradient
  with respect to (u_s, gas viscosity, e, mu_pp); H = 25, 100, 400 (``--quick``: 10, 40, 160);
  8 checkpoints (below the shortest horizon; the DEM's 48 are below its 50 steps);
  ``--bed-checkpoints segment:8`` measures the two-level scheme of ``gradients.rollout`` instead.

Time: median of 2 compiled calls of the forward rollout and of ``value_and_grad`` (which includes
its forward). Memory: XLA's own buffer plan of the compiled gradient (``memory_analysis()``: temp +
output bytes), which is what a device must hold, independent of the process's other memory.
Metrics: ``backward_over_forward_<case>_h<k>``, ``grad_memory_mb_<case>_h<k>`` (checkpointed and
``_all`` = every step stored), ``peak_memory_ratio_16x_horizon_<case>``, and for the README the
headline ``backward_over_forward`` and ``peak_memory_ratio_16x_horizon`` (the DEM's).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import jax

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ibmdem_jax.inverse import gradients as G  # noqa: E402
from ibmdem_jax.scene import build as scenes  # noqa: E402
from ibmdem_jax.run import dem as simulation  # noqa: E402
from benchmarks import report  # noqa: E402
from benchmarks.bed import _median_time  # noqa: E402

CHECKPOINTS = 48  # the DEM's: below its shortest horizon (50 steps), as a flat-memory test needs
BED_CHECKPOINTS = 8  # the bed's shortest horizon is 10 gas steps (--quick): fewer checkpoints than steps


def _memory_mb(fn, *args) -> float:
    ma = jax.jit(fn).lower(*args).compile().memory_analysis()
    return (ma.temp_size_in_bytes + ma.output_size_in_bytes) / 1e6


def measure(objective, theta, horizons, log, label, checkpoints=CHECKPOINTS):
    """objective(theta, n, checkpoints) -> scalar; returns the metrics of one case. The checkpoint
    count must be below the shortest horizon: otherwise that horizon stores every step and the
    memory ratio compares n stored states with ``checkpoints``."""
    ck_size = int(checkpoints.split(":")[1]) if isinstance(checkpoints, str) else checkpoints
    assert ck_size < min(horizons), (checkpoints, horizons)
    m = {}
    mem = {}
    for k, n in zip((1, 4, 16), horizons):
        fwd = jax.jit(lambda th, n=n: objective(th, n, checkpoints))
        grad = jax.jit(jax.value_and_grad(lambda th, n=n: objective(th, n, checkpoints)))
        t_f = _median_time(fwd, theta, reps=2)
        t_g = _median_time(grad, theta, reps=2)
        mem[k] = _memory_mb(jax.value_and_grad(lambda th, n=n: objective(th, n, checkpoints)), theta)
        m[f"forward_s_{label}_h{k}"] = {"value": t_f, "unit": "s"}
        m[f"gradient_s_{label}_h{k}"] = {"value": t_g, "unit": "s"}
        m[f"backward_over_forward_{label}_h{k}"] = {"value": t_g / t_f, "unit": "x"}
        m[f"grad_memory_mb_{label}_h{k}"] = {"value": mem[k], "unit": "MB"}
        if k < 16:  # every step stored (no checkpointing): linear in the horizon
            m[f"grad_memory_mb_{label}_h{k}_all"] = {
                "value": _memory_mb(jax.value_and_grad(lambda th, n=n: objective(th, n, "all")), theta),
                "unit": "MB",
            }
        log(
            f"{label} H = {n}: forward {t_f:.2f} s, value_and_grad {t_g:.2f} s ({t_g / t_f:.2f}x), "
            f"memory {mem[k]:.1f} MB"
        )
    m[f"peak_memory_ratio_16x_horizon_{label}"] = {"value": mem[16] / mem[1], "unit": "x"}
    m[f"checkpoints_{label}"] = {"value": ck_size, "unit": "1"}
    m[f"segment_scheme_{label}"] = {
        "value": int(isinstance(checkpoints, str)),
        "unit": "1 = segments of checkpoints_<case> steps, 0 = treeverse",
    }
    return m


def dem_case(quick: bool, log):
    sc = scenes.load(ROOT / "experiments" / "pour_h50.toml", ["time.stop_at_rest=false"])
    state = simulation.advance(sc.static, sc.params, sc.state, int(0.15 / float(sc.params.dt)))
    from ibmdem_jax.dem.model import make_dem_step

    step = make_dem_step(sc.static)
    names = ("restitution", "friction_pp", "friction_pw", "k_n", "k_t")
    theta = {k: getattr(sc.params, k) for k in names}

    def objective(th, n, ck):
        s, _ = G.rollout(step, state, G.with_params(sc.params, th), n, checkpoints=ck)
        return G.dem_observable("bed_height")(s)

    return measure(objective, theta, (50, 200, 800) if quick else (100, 400, 1600), log, "dem")


def bed_case(quick: bool, log, checkpoints=BED_CHECKPOINTS):
    from benchmarks.bed import fluidized_coupled
    from ibmdem_jax.coupling import make_coupled_step
    from ibmdem_jax.dem.diagnostics import pressure_drop

    c, state = fluidized_coupled(0.005)
    step = make_coupled_step(c.static)
    grid = c.static.fluid.grid
    theta = {
        "u_s": c.params.fluid.inlet_velocity,
        "nu": c.params.fluid.nu,
        "e": c.params.dem.restitution,
        "mu": c.params.dem.friction_pp,
    }

    def objective(th, n, ck):
        p = c.params._replace(
            fluid=c.params.fluid._replace(inlet_velocity=th["u_s"], nu=th["nu"]),
            dem=c.params.dem._replace(restitution=th["e"], friction_pp=th["mu"]),
        )
        _, acc = G.rollout(step, state, p, n, checkpoints=ck, accumulate=lambda s: pressure_drop(s.fluid.p, grid, 0.2))
        return acc / n

    return measure(objective, theta, (10, 40, 160) if quick else (25, 100, 400), log, "bed", checkpoints)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-bed", action="store_true")
    ap.add_argument("--no-dem", action="store_true", help="the bed case only")
    ap.add_argument(
        "--bed-checkpoints",
        default=str(BED_CHECKPOINTS),
        help="the bed's scheme: a treeverse checkpoint count (default 8) or 'segment:S'",
    )
    a = ap.parse_args(argv)
    log = lambda *x: print(*x, file=sys.stderr)
    t_start = time.perf_counter()
    m = {}
    if not a.no_dem:
        m = dem_case(a.quick, log)
        m["backward_over_forward"] = dict(m["backward_over_forward_dem_h16"])
        m["peak_memory_ratio_16x_horizon"] = dict(m["peak_memory_ratio_16x_horizon_dem"])
        m["checkpoints"] = {"value": CHECKPOINTS, "unit": "1"}
    if not a.no_bed:
        ck = a.bed_checkpoints if a.bed_checkpoints.startswith("segment:") else int(a.bed_checkpoints)
        m.update(bed_case(a.quick, log, ck))
    out = report.result("grad-cost", m, t_start)
    print(json.dumps(out) if a.json else json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
