"""The least-squares problem: loss, residuals and Jacobian rows of the ensemble means, cached per point."""

from __future__ import annotations

import math
import time
from typing import Callable, cast

import numpy as np

from ibmdem_jax.inverse.calibration.config import Config, dp_du, to_u
from ibmdem_jax.inverse.calibration.evaluate import (
    CoupledEvaluator,
    Evaluator,
    _entry_key,
    _eval_key,
    _label,
    make_evaluator,
)


class Problem:
    """The loss over all targets, with per-target ensembles (one Evaluator per distinct scene)."""

    def __init__(self, cfg: Config, log=print, progress: bool = False):
        self.cfg, self.log = cfg, log
        self.evals: dict[tuple, Evaluator | CoupledEvaluator] = {}
        for t in cfg.targets:
            key = _eval_key(t)
            if key not in self.evals:
                self.evals[key] = make_evaluator(cfg, t, t["seeds"], progress=progress)
        self.cache: dict[tuple, dict[str, tuple]] = {}  # (ensemble key, point) -> {observable: means}
        self.restored: dict[str, dict] = {}  # evaluations an interrupted run finished: (key, point) -> entry
        self.restored_simulations, self.restored_wall = 0, 0.0
        # called with each new evaluation's entry (run() saves it at once)
        self.on_evaluation: Callable[[dict], None] | None = None

    @property
    def simulations(self) -> int:
        return sum(e.simulations for e in self.evals.values()) + self.restored_simulations

    def restore(self, entries) -> None:
        """Evaluations finished by an interrupted run (``run``'s saved entries): served from the file
        instead of simulated again (the replicas are deterministic in the point and the seeds), and
        their simulations and wall time counted as this run's."""
        for e in entries:
            self.restored[_entry_key(e["key"], e["point"])] = e

    def means(self, p: dict, only=None) -> dict:
        """{target name: (mean, standard error)} at p (the replicas of each evaluator run once, and
        cached); ``only``: the evaluator keys to run (default all)."""
        pkey = tuple(round(p[n], 12) for n in self.cfg.names)
        out = {}
        for key, ev in self.evals.items():
            if only is not None and key not in only:
                continue
            if (key, pkey) not in self.cache:
                saved = self.restored.pop(_entry_key(key, pkey), None)
                if saved is not None:
                    self.cache[(key, pkey)] = {n: tuple(v) for n, v in saved["means"].items()}
                    self.restored_simulations += saved["simulations"]
                    self.restored_wall += saved["wall_s"]
                    self.log(
                        f"  {saved['label']} at "
                        + ", ".join(f"{n}={v:.4g}" for n, v in p.items())
                        + ": from the interrupted run's file"
                    )
                else:
                    ts = [t for t in self.cfg.targets if _eval_key(t) == key]
                    sims0, t0 = ev.simulations, time.perf_counter()
                    obs = ev.observations(p, sorted({t["observable"] for t in ts}))
                    self.cache[(key, pkey)] = {
                        t["name"]: (
                            float(obs[t["observable"]].mean()),
                            float(obs[t["observable"]].std(ddof=1) / np.sqrt(len(obs[t["observable"]])))
                            if len(obs[t["observable"]]) > 1
                            else float("nan"),
                        )
                        for t in ts
                    }
                    if self.on_evaluation is not None:
                        self.on_evaluation(
                            {
                                "key": list(key),
                                "point": list(pkey),
                                "label": _label(key),
                                "means": self.cache[(key, pkey)],
                                "simulations": ev.simulations - sims0,
                                "wall_s": time.perf_counter() - t0,
                            }
                        )
            out.update(self.cache[(key, pkey)])
        return out

    def residuals(self, means: dict) -> np.ndarray:
        return np.asarray(
            [math.sqrt(t["weight"]) * (means[t["name"]][0] - t["value"]) / abs(t["value"]) for t in self.cfg.targets]
        )

    def loss(self, p: dict) -> float:
        r = self.residuals(self.means(p))
        return float(r @ r)

    def jacobian(self, p: dict, u) -> np.ndarray:
        """d r_t / d u_j (targets × parameters) from the configured estimator."""
        o, names = self.cfg.opts, self.cfg.names
        J = np.zeros((len(self.cfg.targets), len(names)))
        dpdu = dp_du(u, self.cfg)
        # bed targets always take finite differences (module doc); pours the configured estimator
        fd_keys = {k for k, ev in self.evals.items() if o["estimator"] == "fd" or isinstance(ev, CoupledEvaluator)}
        if fd_keys:
            for j, n in enumerate(names):
                h = o["fd_step"] * p[n]
                hi, lo = self.means({**p, n: p[n] + h}, fd_keys), self.means({**p, n: p[n] - h}, fd_keys)
                for i, t in enumerate(self.cfg.targets):
                    if _eval_key(t) in fd_keys:
                        J[i, j] = (hi[t["name"]][0] - lo[t["name"]][0]) / (2 * h)
        for key, ev in self.evals.items():
            if key in fd_keys:
                continue
            for i, t in enumerate(self.cfg.targets):
                if _eval_key(t) == key:
                    ev = cast(Evaluator, ev)  # a CoupledEvaluator's key is in fd_keys
                    g, wall = ev.windowed(p, t["observable"], o["window"], min(o["gradient_seeds"], t["seeds"]))
                    J[i] = [g[n] for n in names]
        scale = np.asarray([math.sqrt(t["weight"]) / abs(t["value"]) for t in self.cfg.targets])
        return J * scale[:, None] * dpdu[None, :]


def noise_floor(cfg: Config, row: dict) -> float:
    """The loss expected at the true parameters from the ensembles' sampling error alone:
    Σ_t w_t (σ_target² + σ_eval²) / y_t², σ_eval the standard error of the last evaluation's mean
    and σ_target the twin target's (0 for a measured value, whose error the user knows). Iterates
    below it are statistically indistinguishable from the truth (docs/calibration.md)."""
    return float(sum(_residual_variances(cfg, row)))


def _residual_variances(cfg: Config, row: dict) -> list:
    """Per target, the sampling variance of its residual: w_t (σ_eval² + σ_target²) / y_t² (an
    unknown standard error counts as 0)."""
    out = []
    for t in cfg.targets:
        se = row["stderr"].get(t["name"], float("nan"))
        st = t.get("twin_stderr", 0.0)
        out.append(t["weight"] * ((0.0 if se != se else se) ** 2 + (0.0 if st != st else st) ** 2) / t["value"] ** 2)
    return out


def parameter_uncertainty(cfg: Config, row: dict, jac_row: dict) -> dict:
    """The recovered parameters' linearised sampling uncertainty: how far the least-squares point
    moves when the ensemble means and the targets are redrawn with their standard errors.

    With residual noise δr (independent across targets, variance w_t (σ_eval² + σ_target²)/y_t², the
    terms of :func:`noise_floor`) and the Jacobian J_p = ∂r/∂p, the solution moves by
    δp = −J_p⁺ δr, so Cov(p) = J_p⁺ Σ_r J_p⁺ᵀ (J_p⁺ the pseudo-inverse). J_p is ``jac_row``'s
    ``jacobian_u`` divided by dp/du at ``jac_row``'s point; σ_eval are ``row``'s standard errors.
    The noise in J itself (finite differences of ensemble means) is not propagated: this is the
    floor on the recovery error at these replica counts, not its bound. Returns {"sigma": {name:
    1σ}, "relative": {name: 1σ / p}, "correlation": matrix, "point": row's params}."""
    J = np.asarray(jac_row["jacobian_u"], float) / dp_du(to_u(jac_row["params"], cfg), cfg)[None, :]
    Jp = np.linalg.pinv(J)
    cov = Jp @ np.diag(_residual_variances(cfg, row)) @ Jp.T
    sig = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sig, sig) if np.all(sig > 0) else np.full_like(cov, np.nan)
    p = row["params"]
    return {
        "sigma": {n: float(s) for n, s in zip(cfg.names, sig)},
        "relative": {n: float(s / abs(p[n])) for n, s in zip(cfg.names, sig)},
        "correlation": corr.tolist(),
        "point": dict(p),
        "jacobian_iteration": jac_row["iteration"],
    }
