"""checkpoint-schemes: value_and_grad over forward for the reverse-mode schemes of
``gradients.rollout`` on the same DEM pour (the H0 = 50 mm pour from its collapse phase, 2<z> after
N steps, gradient in e, mu_pp, mu_pw, k_n, k_t; float32), in one process so the ratios compare:

    python benchmarks/checkpoint_schemes.py [--steps 200] [--reps 3]

Schemes: ``all`` (every step stored), ``treeverse`` (48 checkpoints), ``segment:8`` as
``gradients.rollout`` runs it (``jax.checkpoint(prevent_cse=False)``) and the same with JAX's default
``prevent_cse=True``. Prints JSON: median seconds per scheme, the ratio to the forward, and the
largest relative gradient difference between the two segment variants (equal up to rounding).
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
from ibmdem_jax.dem.model import make_dem_step  # noqa: E402
from benchmarks import report  # noqa: E402
from benchmarks.bed import _median_time  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--reps", type=int, default=3)
    a = ap.parse_args(argv)
    t_start = time.perf_counter()
    sc = scenes.load(ROOT / "experiments" / "pour_h50.toml", ["time.stop_at_rest=false"])
    state = simulation.advance(sc.static, sc.params, sc.state, int(0.15 / float(sc.params.dt)))
    step = make_dem_step(sc.static)
    names = ("restitution", "friction_pp", "friction_pw", "k_n", "k_t")
    theta = {k: getattr(sc.params, k) for k in names}
    n = a.steps

    def segment_cse(params, S=8):  # the segment scheme with JAX's default prevent_cse=True
        body = lambda s, _: (step(s, params), None)
        seg = jax.checkpoint(lambda s, _: (jax.lax.scan(body, s, None, length=S)[0], None))
        return jax.lax.scan(seg, state, None, length=n // S)[0]

    def objective(kind):
        def f(th):
            p = G.with_params(sc.params, th)
            if kind == "segment_8_prevent_cse":
                s = segment_cse(p)
            else:
                ck = {"all": "all", "treeverse_48": 48, "segment_8": "segment:8"}[kind]
                s, _ = G.rollout(step, state, p, n, checkpoints=ck)
            return G.dem_observable("bed_height")(s)

        return f

    fwd = jax.jit(objective("all"))
    m, grads = {}, {}
    for kind in ("all", "treeverse_48", "segment_8", "segment_8_prevent_cse"):
        g = jax.jit(jax.value_and_grad(objective(kind)))
        t_g, t_f = (
            _median_time(g, theta, reps=a.reps),
            _median_time(fwd, theta, reps=a.reps),
        )  # the forward again beside each, for the ratio
        grads[kind] = g(theta)[1]
        m[f"gradient_s_{kind}"] = {"value": t_g, "unit": "s"}
        m[f"backward_over_forward_{kind}"] = {"value": t_g / t_f, "unit": "x"}
        print(f"{kind}: value_and_grad {t_g:.3f} s, forward {t_f:.3f} s ({t_g / t_f:.2f}x)", file=sys.stderr)
    m["segment_cse_speedup"] = {
        "value": m["gradient_s_segment_8_prevent_cse"]["value"] / m["gradient_s_segment_8"]["value"],
        "unit": "x (prevent_cse=True time / rollout's)",
    }
    m["segment_variants_max_rel_diff"] = {
        "value": max(
            float(abs(grads["segment_8"][k] - grads["segment_8_prevent_cse"][k]) / (abs(grads["segment_8"][k]) + 1e-30))
            for k in names
        ),
        "unit": "1",
    }
    m["steps"] = {"value": n, "unit": "1"}
    print(json.dumps(report.result("checkpoint-schemes", m, t_start)))


if __name__ == "__main__":
    main()
