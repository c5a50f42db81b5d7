"""The optimisers (damped Gauss–Newton through optax, or any optax optimiser), twin targets, the resumable run and the CMA-ES / Nelder–Mead baselines."""

from __future__ import annotations

import json
import pathlib
import sys
import time
from typing import Any, cast

import h5py
import jax.numpy as jnp
import numpy as np

from ibmdem_jax.errors import SceneError
from ibmdem_jax.inverse.calibration.config import Config, UNIT, from_u, to_u
from ibmdem_jax.inverse.calibration.evaluate import _eval_key, make_evaluator
from ibmdem_jax.inverse.calibration.problem import Problem, noise_floor, parameter_uncertainty
from ibmdem_jax.inverse.calibration.report import write


def _gauss_newton(damping: float, max_step: float):
    """An optax transformation: the damped Gauss–Newton step from the gradient Jᵀr and the matrix
    JᵀJ (passed as ``gauss_newton_matrix``), clipped to ``max_step`` in norm."""
    import optax

    def init(params):
        return optax.EmptyState()

    def update(updates, state, params=None, *, gauss_newton_matrix, **_):
        A = gauss_newton_matrix
        A = A + damping * jnp.diag(jnp.diag(A)) + 1e-12 * jnp.eye(A.shape[0])
        step = jnp.linalg.solve(A, updates)
        norm = jnp.linalg.norm(step)
        return step * jnp.minimum(1.0, max_step / jnp.maximum(norm, 1e-30)), state

    return optax.GradientTransformationExtraArgs(init, update)


def optimiser(o: dict):
    import optax

    if o["optimizer"] == "gauss-newton":
        return optax.chain(_gauss_newton(o["damping"], o["max_step"]), optax.scale(-o["learning_rate"]))
    if not hasattr(optax, o["optimizer"]):
        raise SceneError(f"calibration.optimizer: {o['optimizer']!r} is neither 'gauss-newton' nor an optax optimiser")
    return optax.chain(
        optax.clip_by_global_norm(o["max_step"] / o["learning_rate"]),
        getattr(optax, o["optimizer"])(o["learning_rate"]),
    )


def make_twin_targets(cfg: Config, log, progress: bool = False) -> dict:
    """Target values from replicas at the twin truth whose seeds the calibration does not use."""
    tw = cast(dict, cfg.twin)  # called for a config with twin targets
    out, done = {}, {}
    truth = {n: float(v) for n, v in tw["truth"].items()}
    for t in cfg.targets:
        if t["value"] is not None:
            continue
        key = _eval_key(t)
        if key not in done:  # one ensemble per scene/horizon/window, all its observables
            ev = make_evaluator(cfg, t, tw["seeds"], seed_offset=100000, progress=progress)
            names = sorted({u["observable"] for u in cfg.targets if _eval_key(u) == key})
            done[key] = (ev, ev.observations(truth, names))
        ev, obs = done[key]
        v = obs[t["observable"]]
        value = float(v.mean())
        stderr = float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else float("nan")
        t["value"], t["twin_stderr"] = value, stderr
        out[t["name"]] = (value, stderr, ev.simulations)
        scale, unit = UNIT.get(t["observable"], (1e3, "mm"))
        log(
            f"twin target {t['name']}: {value * scale:.3f} ± {stderr * scale:.3f} {unit} "
            f"({tw['seeds']} replicas at the truth)"
        )
    return out


def read_progress(out: pathlib.Path, cfg: Config) -> tuple[list, dict, list]:
    """(trajectory rows, twin targets, finished evaluations) of a calibration file written by
    :func:`run` (every iteration is written as it ends, every ensemble evaluation as it ends), for
    ``--resume``; the config must name the same parameters and targets."""
    out = pathlib.Path(out)
    if not out.is_file():
        raise SceneError(f"--resume: no calibration file {out} to resume")
    with h5py.File(out, "r") as f:
        saved = json.loads(f.attrs["config"])
        traj = json.loads(f.attrs["trajectory"]) if "trajectory" in f.attrs else None
        evaluations = json.loads(f.attrs["evaluations"]) if "evaluations" in f.attrs else []
    if traj is None:
        raise SceneError(f"--resume: {out} has no per-iteration trajectory (written before --resume existed)")
    if saved["names"] != cfg.names or [t["name"] for t in saved["targets"]] != [t["name"] for t in cfg.targets]:
        raise SceneError(
            f"--resume: {out} calibrates {saved['names']} against "
            f"{[t['name'] for t in saved['targets']]}, not this config's parameters and targets"
        )
    twin = {}
    for t, st in zip(cfg.targets, saved["targets"]):
        if t["value"] is None and st.get("value") is not None:  # twin targets: the saved values
            t["value"], t["twin_stderr"] = st["value"], st.get("twin_stderr", float("nan"))
            twin[t["name"]] = (t["value"], t["twin_stderr"], None)
    return traj, twin, evaluations


def run(cfg: Config, out: pathlib.Path, log=None, progress: bool = True, resume: bool = False) -> dict:
    """The gradient calibration (and the baselines when configured); returns the result JSON.
    ``resume``: continue the calibration file ``out`` from its last iteration (the Gauss–Newton step
    keeps no state; an optax optimiser's moments restart); the ensembles an interrupted iteration
    had finished are read back, not simulated again."""
    import optax
    from tqdm.auto import tqdm

    log = log or (lambda *a: print(*a, flush=True))
    t0 = time.perf_counter()
    traj: list[dict] = []
    evaluations: list[dict] = []
    if resume:
        traj, twin, evaluations = read_progress(out, cfg)
        log(
            f"resuming {out} after iteration {traj[-1]['iteration']} ({traj[-1]['simulations']} simulations)"
            if traj
            else f"resuming {out} with its twin targets, before iteration 0"
        )
    else:
        twin = make_twin_targets(cfg, log, progress) if cfg.twin else {}
        if twin:  # the twin targets (and their wall time) survive an interruption
            evaluations.append({"twin": True, "iteration": -1, "wall_s": time.perf_counter() - t0})
            write(out, cfg, [], {"partial": True, "twin": twin}, evaluations)
    prob = Problem(cfg, log, progress)
    partial = {"partial": True, "twin": twin}
    now = {"iteration": 0}

    def keep(entry):  # every finished ensemble is saved at once (--resume loses none)
        evaluations.append({**entry, "iteration": now["iteration"]})
        write(out, cfg, traj, partial, evaluations)

    prob.on_evaluation = keep
    o = cfg.opts
    opt = optimiser(o)
    u = jnp.asarray(to_u(traj[-1]["params"] if traj else cfg.start, cfg))
    state = opt.init(u)
    done_sims = traj[-1].get("simulations_with_gradient", traj[-1]["simulations"]) if traj else 0
    done_wall = traj[-1].get("wall_s_with_gradient", traj[-1]["wall_s"]) if traj else 0.0
    if resume and not traj:
        done_wall = sum(e["wall_s"] for e in evaluations if e.get("twin"))
    first = traj[-1]["iteration"] if traj else 0
    if traj and "jacobian_u" in traj[-1]:
        # the saved iteration's step, from its saved means and Jacobian: nothing is simulated again
        last = traj[-1]
        r = prob.residuals({k: (v, last["stderr"][k]) for k, v in last["means"].items()})
        J = np.asarray(last["jacobian_u"])
        updates, state = opt.update(
            jnp.asarray(J.T @ r if o["optimizer"] == "gauss-newton" else 2.0 * J.T @ r),
            state,
            u,
            gauss_newton_matrix=jnp.asarray(J.T @ J),
        )
        u = optax.apply_updates(u, updates)
        first += 1
    elif traj:
        traj.pop()  # a final row: its point is evaluated again (deterministic)
        done_sims = traj[-1]["simulations_with_gradient"] if traj else 0
        done_wall = (
            traj[-1].get("wall_s_with_gradient", traj[-1]["wall_s"])
            if traj
            else sum(e["wall_s"] for e in evaluations if e.get("twin"))
        )
    prob.restore(
        [e for e in evaluations if e["iteration"] >= first and not e.get("twin")]
    )  # after the last saved iteration
    bar = tqdm(total=o["iterations"], initial=first, desc="calibrate", file=sys.stderr, disable=not progress)
    best: dict | None = min(traj, key=lambda r: r["loss"]) if traj else None
    for it in range(first, o["iterations"] + 1):
        now["iteration"] = it
        p = from_u(u, cfg)
        means = prob.means(p)
        r = prob.residuals(means)
        L = float(r @ r)
        row: dict[str, Any] = {
            "iteration": it,
            "params": p,
            "loss": L,
            "simulations": done_sims + prob.simulations,
            "wall_s": done_wall + prob.restored_wall + time.perf_counter() - t0,
            "means": {k: v[0] for k, v in means.items()},
            "stderr": {k: v[1] for k, v in means.items()},
        }
        if best is None or L < best["loss"]:
            best = row
        if L < o["tolerance"] or it == o["iterations"]:
            traj.append(row)
            log(
                f"iter {it}: " + ", ".join(f"{n}={v:.4g}" for n, v in p.items()) + f"; loss {L:.3e}; "
                f"simulations {done_sims + prob.simulations}"
            )
            break
        J = prob.jacobian(p, np.asarray(u))
        g = J.T @ r * 2.0
        row["gradient_u"] = g.tolist()
        row["jacobian_u"] = J.tolist()
        row["simulations_with_gradient"] = done_sims + prob.simulations
        row["wall_s_with_gradient"] = done_wall + prob.restored_wall + time.perf_counter() - t0
        traj.append(row)
        log(
            f"iter {it}: " + ", ".join(f"{n}={v:.4g}" for n, v in p.items()) + f"; loss {L:.3e}; "
            f"grad_u [{', '.join(f'{x:.3g}' for x in g)}]; simulations {done_sims + prob.simulations}"
        )
        partial = {"recovered": best["params"], "loss": best["loss"], "partial": True, "twin": twin}
        write(out, cfg, traj, partial, evaluations)
        updates, state = opt.update(
            jnp.asarray(g / 2.0 if o["optimizer"] == "gauss-newton" else g),
            state,
            u,
            gauss_newton_matrix=jnp.asarray(J.T @ J),
        )
        u = optax.apply_updates(u, updates)
        bar.update(1)
    bar.close()
    best = cast(dict, best)  # not None: traj held rows, or the loop ran
    result = {
        "recovered": best["params"],
        "loss": best["loss"],
        "simulations": done_sims + prob.simulations,
        "iterations": len(traj) - 1,
        "wall_s": time.perf_counter() - t0,
        "targets": {t["name"]: t["value"] for t in cfg.targets},
        "twin": twin,
    }
    result["noise_floor_loss"] = noise_floor(cfg, traj[-1])
    with_j = [r for r in traj if "jacobian_u" in r]
    if with_j:  # the best point's Jacobian (else the last one) and standard errors
        result["uncertainty"] = parameter_uncertainty(cfg, best, best if "jacobian_u" in best else with_j[-1])
    if cfg.twin:
        truth = cfg.twin["truth"]
        result["relative_error"] = {n: abs(best["params"][n] / truth[n] - 1) for n in cfg.names if n in truth}
    if o["baselines"]:
        result["baseline_simulations"], result["baselines"] = baselines(cfg, best["loss"], log)
    result["wall_s_total"] = traj[-1]["wall_s"]  # over every run of a resumed calibration
    write(out, cfg, traj, result, evaluations)
    result["wall_s"] = time.perf_counter() - t0
    return result


def baselines(cfg: Config, reach: float, log) -> tuple[dict, dict]:
    """CMA-ES (cma) and Nelder–Mead (scipy) on the same loss (the same replicas, same transform):
    the simulations each needs to reach the gradient method's loss ``reach`` (None: not within the
    budget), and their best points."""
    import cma
    from scipy.optimize import minimize

    o = cfg.opts
    counts: dict[str, int | None] = {}
    detail: dict[str, dict] = {}
    for name in ("cma", "nelder_mead"):
        prob = Problem(cfg, log)
        budget = o["baseline_budget"]
        hit = {"sims": None}
        history = []

        def f(u):
            if prob.simulations >= budget:
                raise StopIteration
            L = prob.loss(from_u(u, cfg))
            history.append((prob.simulations, L))
            log(f"{name} evaluation {len(history)}: loss {L:.3e}; simulations {prob.simulations}")
            if hit["sims"] is None and L <= reach:
                hit["sims"] = prob.simulations
                raise StopIteration
            return L

        u0 = to_u(cfg.start, cfg)
        t0 = time.perf_counter()
        try:
            if name == "cma":
                es = cma.CMAEvolutionStrategy(u0, 0.5, {"seed": 1, "verbose": -9, "maxfevals": 10**6})
                while not es.stop():
                    xs = es.ask()
                    es.tell(xs, [f(x) for x in xs])
            else:
                minimize(f, u0, method="Nelder-Mead", options={"maxfev": 10**6, "xatol": 1e-4, "fatol": 1e-8})
        except StopIteration:
            pass
        best = min(history, key=lambda h: h[1]) if history else (0, float("nan"))
        counts[name] = hit["sims"]
        detail[name] = {
            "simulations_to_reach": hit["sims"],
            "simulations_used": prob.simulations,
            "best_loss": best[1],
            "history": history,
            "wall_s": time.perf_counter() - t0,
        }
        reached = (
            f"reached loss {reach:.3e} after {hit['sims']} simulations"
            if hit["sims"]
            else f"did not reach loss {reach:.3e}"
        )
        log(f"{name}: {reached}; best {best[1]:.3e} in {prob.simulations} simulations")
    return counts, detail
