"""Chaos and gradients: why the exact gradient of one trajectory is useless for calibration, and how
the windowed estimator compares with finite differences of the ensemble mean (docs/calibration.md).

    python experiments/gradient_chaos.py pour        # |dH/dθ| against the horizon + trajectory divergence
    python experiments/gradient_chaos.py bed         # the same for the fluidized bed's mean Δp (d_p/dx = 4)
    python experiments/gradient_chaos.py estimator [--seeds 8]   # windowed estimator vs CRN finite differences
    python experiments/gradient_chaos.py estimator --params restitution --windows 50,200,800   # the same for e
    python experiments/gradient_chaos.py report      # figures + tables from the JSON files

Everything goes to experiments/out/gradient_chaos/ (JSON, PNG, a markdown table).

* ``pour``: the H0 = 50 mm pour (110 cylinders, float32) from its lattice: the exact gradient of 2<z>
  after T steps with respect to (mu_pp, mu_pw, e) for T = 25 ... 3200 steps (reverse mode through the
  checkpointed rollout), and the separation of two replicas whose velocities differ by 1e-5 m/s,
  whose exponential growth rate is the Lyapunov-like exponent.
* ``bed``: the coupled bed at d_p/dx = 4 from its fluidized state (benchmarks/bed.py makes it): the
  gradient of the mean pressure drop over T gas steps with respect to (e, mu_pp), T = 10 ... 640.
* ``estimator``: ``seeds`` replicas (velocity jitter 0.05 m/s) of the pour at the seed's values and
  at mu_pw +- 0.034, mu_pp +- 0.064 (10 %), all poured to rest (0.5 s) with common random numbers
  (the same replicas at every point): the finite-difference slope of the ensemble-mean settled 2<z>,
  from the paired differences (mean +- standard error); and the windowed estimator at W = 50, 200,
  800 steps on the centre replicas (mean +- standard error over the replicas): bias and spread.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import jax
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
OUT = ROOT / "experiments" / "out" / "gradient_chaos"

from ibmdem_jax.inverse import ensemble  # noqa: E402
from ibmdem_jax.scene import build as scenes  # noqa: E402
from ibmdem_jax.run import dem as simulation  # noqa: E402
from ibmdem_jax.inverse import gradients as G  # noqa: E402
from ibmdem_jax.dem.model import init_batch, make_dem_step  # noqa: E402
from ibmdem_jax.run.loop import replay_on_overflow  # noqa: E402

POUR = ROOT / "experiments" / "pour_h50.toml"
NAMES = ("friction_pp", "friction_pw", "restitution")


def _pour():
    return scenes.load(POUR, ["time.stop_at_rest=false"])


def replicas(sc, S: int, jitter: float, seed_base: int = 50):
    """S replicas of the scene's initial state: replica 0 as written, s >= 1 with velocity jitter
    (the sweep's 'velocity' recipe)."""
    v = np.asarray(sc.state.velocity, np.float64)
    vel = [v] + [v + np.random.default_rng([seed_base, s]).uniform(-1, 1, v.shape) * jitter for s in range(1, S)]
    pb = ensemble.tile(sc.params, S)
    st = sc.state
    return init_batch(
        sc.static,
        pb,
        np.stack([st.position] * S),
        np.stack([st.orientation] * S),
        np.stack(vel),
        np.stack([st.angular_velocity] * S),
    )


def chaos_pour():
    sc = _pour()
    step = make_dem_step(sc.static)
    obs = G.dem_observable("bed_height")
    rows = []
    for T in (25, 50, 100, 200, 400, 800, 1600, 3200):
        t0 = time.perf_counter()
        v, g = jax.jit(lambda p, T=T: G.final_observable_grad(step, obs, sc.state, p, NAMES, T, checkpoints=48))(
            sc.params
        )
        rows.append(
            {
                "steps": T,
                "time_s": T * float(sc.params.dt),
                "H_m": float(v),
                **{f"d_{k}": float(g[k]) for k in NAMES},
                "wall_s": time.perf_counter() - t0,
            }
        )
        print(rows[-1], file=sys.stderr)
    # divergence of two replicas 1e-5 m/s apart
    two = replicas(sc, 2, 1e-5)
    model = simulation.DemModel(sc.static, batched=True)
    pb = ensemble.tile(sc.params, 2)
    sep = []
    s = two
    for T in range(0, 4001, 100):
        if T:
            s = model.chunk(s, pb, np.full(2, T, np.int32), np.ones(2, bool), 10**9)
        x = np.asarray(s.position)
        sep.append(
            {"steps": T, "time_s": T * float(sc.params.dt), "separation_m": float(np.sqrt(np.mean((x[0] - x[1]) ** 2)))}
        )
    out = {"gradient": rows, "divergence": sep, "dt_s": float(sc.params.dt)}
    (OUT / "pour.json").write_text(json.dumps(out, indent=1))
    return out


def chaos_bed():
    from benchmarks.bed import fluidized_coupled
    from ibmdem_jax.coupling import make_coupled_step
    from ibmdem_jax.dem.diagnostics import pressure_drop

    c, state = fluidized_coupled(0.01)
    step = make_coupled_step(c.static)
    grid = c.static.fluid.grid
    rows = []
    for T in (10, 20, 40, 80, 160, 320, 640):

        def f(th, T=T):
            p = c.params._replace(dem=c.params.dem._replace(restitution=th["e"], friction_pp=th["mu"]))
            _, acc = G.rollout(
                step, state, p, T, checkpoints=48, accumulate=lambda s: pressure_drop(s.fluid.p, grid, 0.2)
            )
            return acc / T

        t0 = time.perf_counter()
        v, g = jax.jit(jax.value_and_grad(f))({"e": c.params.dem.restitution, "mu": c.params.dem.friction_pp})
        rows.append(
            {
                "gas_steps": T,
                "dp_mean_pa": float(v),
                "d_restitution": float(g["e"]),
                "d_friction_pp": float(g["mu"]),
                "wall_s": time.perf_counter() - t0,
            }
        )
        print(rows[-1], file=sys.stderr)
    out = {"gradient": rows}
    (OUT / "bed.json").write_text(json.dumps(out, indent=1))
    return out


STEPS_10PC = {"friction_pw": 0.034, "friction_pp": 0.064, "restitution": 0.059}  # 10 % of the seed's values


def estimator(S: int, n_steps: int = 5000, names=("friction_pw", "friction_pp"), windows=(50, 200, 800)):
    """CRN finite differences and the windowed estimator for ``names``; ``estimator.json`` for the
    default (μ_pw, μ_pp) study, ``estimator_<names>.json`` (no exact gradient) otherwise."""
    sc = _pour()
    base = sc.params
    h = {k: STEPS_10PC[k] for k in names}
    default = tuple(names) == ("friction_pw", "friction_pp")
    points = {"centre": {}}
    for k, d in h.items():
        points[f"{k}+"], points[f"{k}-"] = {k: float(getattr(base, k)) + d}, {k: float(getattr(base, k)) - d}
    model = simulation.DemModel(sc.static, batched=True)
    finals, t0 = {}, time.perf_counter()
    start = replicas(sc, S, 0.05)
    for name, vals in points.items():
        p = G.with_params(base, vals)
        pb = ensemble.tile(p, S)
        s = replay_on_overflow(
            sc.static,
            lambda x: model.chunk(x, pb, np.full(S, n_steps, np.int32), np.ones(S, bool), 10**9),
            start,
            {"reallocations": 0},
        )
        finals[name] = np.asarray(2 * np.mean(np.asarray(s.position)[:, :, 2], axis=1))
        print(name, finals[name].mean(), file=sys.stderr)
    fd = {}
    for k, d in h.items():
        diff = (finals[f"{k}+"] - finals[f"{k}-"]) / (2 * d)
        fd[k] = {"mean": float(diff.mean()), "stderr": float(diff.std(ddof=1) / np.sqrt(S)), "members": diff.tolist()}
    res = {
        "seeds": S,
        "n_steps": n_steps,
        "h": h,
        "finals_m": {k: v.tolist() for k, v in finals.items()},
        "fd_crn": fd,
        "fd_wall_s": time.perf_counter() - t0,
        "windowed": {},
    }
    for W in windows:
        t0 = time.perf_counter()
        _, starts = ensemble.forward_windows(sc.static, base, start, n_steps, W)
        g = ensemble.windowed_gradient(sc.static, base, starts, tuple(h), W, block=16)
        res["windowed"][str(W)] = {
            k: {
                "mean": float(np.mean(v)),
                "stderr": float(np.std(v, ddof=1) / np.sqrt(S)),
                "members": np.asarray(v).tolist(),
            }
            for k, v in g.items()
        }
        res["windowed"][str(W)]["wall_s"] = time.perf_counter() - t0
        print(W, res["windowed"][str(W)], file=sys.stderr)
    if not default:
        path = OUT / f"estimator_{'_'.join(names)}.json"
        path.write_text(json.dumps(res, indent=1))
        print(
            json.dumps(
                {
                    k: {
                        W: (round(1e3 * e[k]["mean"], 2), round(1e3 * e[k]["stderr"], 2))
                        for W, e in [("fd", fd)] + list(res["windowed"].items())
                    }
                    for k in h
                }
            ),
            file=sys.stderr,
        )
        return res
    # the exact (full-horizon) gradient of each replica, for comparison
    step = make_dem_step(sc.static)
    obs = G.dem_observable("bed_height")
    full = jax.jit(
        jax.vmap(lambda x: G.final_observable_grad(step, obs, x, base, tuple(h), n_steps, checkpoints=48)[1])
    )
    gf = full(start)
    res["exact_one_trajectory"] = {k: np.asarray(v).tolist() for k, v in gf.items()}
    (OUT / "estimator.json").write_text(json.dumps(res, indent=1))
    return res


def report():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = []
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    if (OUT / "pour.json").is_file():
        r = json.loads((OUT / "pour.json").read_text())
        T = np.array([x["time_s"] for x in r["gradient"]])
        for k in NAMES:
            axes[0].semilogy(T, np.abs([x[f"d_{k}"] for x in r["gradient"]]), "o-", label=f"|d(2<z>)/d {k}|")
        gn = np.sqrt(sum(np.asarray([x[f"d_{k}"] for x in r["gradient"]]) ** 2 for k in NAMES))
        sel = (T >= 0.04) & (gn > 0)
        if sel.sum() >= 2:
            rate = np.polyfit(T[sel], np.log(gn[sel]), 1)[0]
            axes[0].set_title(f"pour: exact gradient, |g| grows at {rate:.0f} 1/s")
            lines.append(
                f"- pour: the norm of the exact gradient grows at {rate:.0f} 1/s over horizons 0.04-0.32 s "
                f"(x{np.exp(rate * 0.1):.2g} per 0.1 s)"
            )
        axes[0].set_xlabel("horizon (s of the pour)")
        axes[0].set_ylabel("m per unit parameter")
        axes[0].legend(fontsize=7)
        axes[0].set_title("pour: exact gradient of one trajectory")
        d = r["divergence"]
        ts, sep = np.array([x["time_s"] for x in d]), np.array([x["separation_m"] for x in d])
        ok = sep > 0
        axes[1].semilogy(ts[ok], sep[ok], ".-")
        # growth rate over the range where the separation grows from 1e-8 m to 1e-4 m
        win = ok & (sep > 1e-8) & (sep < 1e-4)
        if win.sum() > 2:
            lam = np.polyfit(ts[win], np.log(sep[win]), 1)[0]
            axes[1].set_title(f"two replicas 1e-5 m/s apart: λ ≈ {lam:.0f} 1/s")
            lines.append(
                f"- pour: rms separation of two replicas grows at λ ≈ {lam:.0f} 1/s "
                f"(e-folding {1e3 / lam:.1f} ms) between 1e-8 and 1e-4 m"
            )
        axes[1].set_xlabel("t (s)")
        axes[1].set_ylabel("rms position separation (m)")
        g = r["gradient"]
        lines.append("| horizon (steps) | t (s) | dH/dμ_pp | dH/dμ_pw | dH/de |")
        lines.append("|---|---|---|---|---|")
        lines += [
            f"| {x['steps']} | {x['time_s']:.3f} | {x['d_friction_pp']:.3g} | {x['d_friction_pw']:.3g} | "
            f"{x['d_restitution']:.3g} |"
            for x in g
        ]
    if (OUT / "bed.json").is_file():
        r = json.loads((OUT / "bed.json").read_text())
        T = [x["gas_steps"] for x in r["gradient"]]
        for k in ("d_restitution", "d_friction_pp"):
            axes[2].semilogy(T, np.abs([x[k] for x in r["gradient"]]), "o-", label=f"|{k}| of mean Δp")
        axes[2].set_xlabel("horizon (gas steps)")
        axes[2].set_ylabel("Pa per unit parameter")
        axes[2].set_title("bed (d_p/dx = 4): exact gradient")
        axes[2].legend(fontsize=7)
        lines.append("\n| gas steps | mean Δp (Pa) | dΔp/de | dΔp/dμ_pp |")
        lines.append("|---|---|---|---|")
        lines += [
            f"| {x['gas_steps']} | {x['dp_mean_pa']:.1f} | {x['d_restitution']:.3g} | {x['d_friction_pp']:.3g} |"
            for x in r["gradient"]
        ]
    fig.tight_layout()
    fig.savefig(OUT / "chaos.png", dpi=120)
    plt.close(fig)
    if (OUT / "estimator.json").is_file():
        r = json.loads((OUT / "estimator.json").read_text())
        lines.append(
            f"\nEstimator against CRN finite differences ({r['seeds']} replicas, settled 2<z> after "
            f"{r['n_steps']} steps; values in mm per unit parameter, mean ± standard error):\n"
        )
        lines.append("| estimate | d(2<z>)/dμ_pw | d(2<z>)/dμ_pp |")
        lines.append("|---|---|---|")
        f = r["fd_crn"]
        fmt = lambda e: f"{1e3 * e['mean']:.1f} ± {1e3 * e['stderr']:.1f}"
        lines.append(f"| CRN finite difference (±10 %) | {fmt(f['friction_pw'])} | {fmt(f['friction_pp'])} |")
        for W, e in r["windowed"].items():
            lines.append(f"| windowed, W = {W} steps | {fmt(e['friction_pw'])} | {fmt(e['friction_pp'])} |")
        ex = r["exact_one_trajectory"]
        lines.append(
            f"| exact, one trajectory (median |·| of {r['seeds']}) | "
            f"{1e3 * np.median(np.abs(ex['friction_pw'])):.3g} | {1e3 * np.median(np.abs(ex['friction_pp'])):.3g} |"
        )
        fig, ax = plt.subplots(figsize=(6, 4))
        for j, k in enumerate(("friction_pw", "friction_pp")):
            xs = [0] + [int(W) for W in r["windowed"]]
            ys = [f[k]["mean"]] + [e[k]["mean"] for e in r["windowed"].values()]
            es = [f[k]["stderr"]] + [e[k]["stderr"] for e in r["windowed"].values()]
            ax.errorbar(
                np.arange(len(xs)) + 0.1 * j,
                np.asarray(ys) * 1e3,
                yerr=np.asarray(es) * 1e3,
                fmt="o",
                capsize=3,
                label=k,
            )
        ax.set_xticks(range(len(xs)), ["CRN FD"] + [f"W={x}" for x in xs[1:]])
        ax.set_ylabel("d(settled 2<z>)/dθ (mm per unit)")
        ax.legend()
        ax.set_title(f"windowed estimator vs CRN FD ({r['seeds']} replicas)")
        fig.tight_layout()
        fig.savefig(OUT / "estimator.png", dpi=120)
        plt.close(fig)
    (OUT / "report.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("part", choices=("pour", "bed", "estimator", "report"))
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument(
        "--params",
        default="friction_pw,friction_pp",
        help="estimator: parameters (of friction_pw, friction_pp, restitution), each at ±10 %%",
    )
    ap.add_argument("--windows", default="50,200,800", help="estimator: window lengths W, steps")
    a = ap.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    if a.part == "pour":
        chaos_pour()
    elif a.part == "bed":
        chaos_bed()
    elif a.part == "estimator":
        estimator(a.seeds, names=tuple(a.params.split(",")), windows=tuple(int(w) for w in a.windows.split(",")))
    report()


if __name__ == "__main__":
    main()
