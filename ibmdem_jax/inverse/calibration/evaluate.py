"""Evaluators: the replicas of one target scene and their ensemble-mean observable (DEM pours and coupled beds)."""

from __future__ import annotations

import json
import pathlib
import time
from typing import Any, cast

import jax
import numpy as np

from ibmdem_jax.inverse import ensemble
from ibmdem_jax.run import loop as runner
from ibmdem_jax.scene import schema
from ibmdem_jax.scene import build as scenes
from ibmdem_jax.errors import SceneError
from ibmdem_jax.inverse.gradients import dem_observable, with_params
from ibmdem_jax.run.loop import replay_on_overflow
from ibmdem_jax.run.dem import DemModel, steps_for
from ibmdem_jax.inverse.calibration.config import CALIBRATABLE, Config


class Evaluator:
    """Replicas of one target scene: ensemble means of its observable (and their gradients)."""

    def __init__(self, scene_path: pathlib.Path, horizon: float, seeds: int, jitter: float, seed_offset: int = 0):
        self.scene = scenes.load(scene_path, ["time.stop_at_rest=false"])
        if self.scene.coupled is not None:
            raise SceneError(f"{scene_path}: a coupled (IBM-DEM) scene: use CoupledEvaluator (make_evaluator)")
        self.static = self.scene.static
        self.n_steps = int(steps_for(horizon, float(self.scene.params.dt)))
        self.seeds = seeds
        st = self.scene.state
        base = int(self.scene.config["particles"]["seed"])
        v = np.asarray(st.velocity, np.float64)
        vel = [scenes.replica(None, v, base, seed_offset + s, "velocity", jitter)[1] for s in range(seeds)]
        from ibmdem_jax.dem.model import init_batch

        tile = lambda a: np.stack([np.asarray(a)] * seeds)
        self.states = init_batch(
            self.static,
            ensemble.tile(self.scene.params, seeds),
            tile(st.position),
            tile(st.orientation),
            np.stack(vel),
            tile(st.angular_velocity),
        )
        self.model = DemModel(self.static, batched=True)
        self.simulations = 0

    def params(self, p: dict):
        return with_params(self.scene.params, {CALIBRATABLE[n]: v for n, v in p.items()})

    def finals(self, p: dict, states=None):
        """Final states of the replicas at parameters p (one batched run)."""
        states = self.states if states is None else states
        S = int(np.asarray(states.step).shape[0])
        pb = ensemble.tile(self.params(p), S)
        target = (np.asarray(states.step) + self.n_steps).astype(np.int32)
        stats: dict[str, Any] = {"reallocations": 0}
        out = replay_on_overflow(
            self.static, lambda x: self.model.chunk(x, pb, target, np.ones(S, bool), 10**9), states, stats
        )
        if stats["reallocations"] and states is self.states:
            self.states = stats["start"]  # keep the capacity the pour needed: no overflow and replay next time
        self.simulations += S
        return out

    def observe(self, final, name: str) -> np.ndarray:
        f = jax.vmap(dem_observable(name))
        return np.asarray(f(final))

    def observations(self, p: dict, names) -> dict:
        """{observable: (seeds,) values} at p (one batched run)."""
        final = self.finals(p)
        return {n: self.observe(final, n) for n in names}

    def windowed(self, p: dict, name: str, window: int, n_seeds: int) -> tuple[dict, float]:
        """{parameter: mean windowed gradient} over the first ``n_seeds`` replicas, and its wall time."""
        t0 = time.perf_counter()
        sub = jax.tree_util.tree_map(lambda a: a[:n_seeds], self.states)
        params = self.params(p)
        _, starts = ensemble.forward_windows(self.static, params, sub, self.n_steps, window)
        self.simulations += n_seeds
        fields = tuple(CALIBRATABLE[n] for n in p)
        g = ensemble.windowed_gradient(self.static, params, starts, fields, window, observable=name, block=16)
        return {n: float(np.mean(g[CALIBRATABLE[n]])) for n in p}, time.perf_counter() - t0


class _Frames:
    """A run writer that keeps the frames' time, bed height, Δp and mean |ω| (over the particles and
    the three axes, lab frame) in memory (no file)."""

    path = "(memory)"

    def __init__(self):
        self.t, self.H, self.dp, self.w = [], [], [], []

    def append(self, bodies, diag, extra=None):
        self.t.append(np.asarray(bodies.time, np.float64))
        self.H.append(np.asarray(diag["bed_height"], np.float64))
        self.dp.append(np.asarray(diag["pressure_drop"], np.float64))
        self.w.append(np.mean(np.abs(np.asarray(bodies.angular_velocity, np.float64)), axis=(-2, -1)))

    def flush(self):
        pass

    def edit(self, fn):
        pass

    def mark_checkpoint(self):
        pass


class CoupledEvaluator:
    """Replicas of a fluidized-bed target scene (module doc): time means over [average_from, horizon]."""

    def __init__(
        self,
        scene_path: pathlib.Path,
        horizon: float,
        average_from: float,
        seeds: int,
        jitter: float,
        seed_offset: int = 0,
        progress: bool = False,
    ):
        from ibmdem_jax.run import sweep

        raw, text = scenes.read(scene_path, [f"time.end={horizon}", "output.fields_every=0"])
        spec = cast(  # not None: the table is not empty
            "sweep.SweepSpec",
            sweep.parse({"seeds": seeds, "seed_mode": "velocity", "seed_velocity": jitter}, schema.validate(raw)),
        )
        spec.seeds = spec.seeds + seed_offset  # seed 0 (unperturbed) only without an offset
        self.batch = sweep.build(raw, spec, base_dir=scene_path.parent, text=text, name=scene_path.stem)
        self.scene = self.batch.scene
        self.horizon, self.average_from, self.seeds = horizon, average_from, seeds
        self.progress, self.label = progress, f"{scene_path.stem} x{seeds}"
        self.simulations = 0

    def params(self, p: dict):
        B = len(self.batch.active)
        dem = with_params(self.batch.params.dem, {CALIBRATABLE[n]: np.full(B, v) for n, v in p.items()})
        return self.batch.params._replace(dem=dem)

    def frames(self, p: dict) -> _Frames:
        """The replicas' frames at p (one batched run from the scene's initial state)."""
        from ibmdem_jax.run import sweep
        from ibmdem_jax.errors import SimulationError

        b, cfg = self.batch, self.batch.scene.config
        model = sweep._model(b)
        rec = _Frames()
        _, _, members = runner.run(
            model,
            sweep.shard(self.params(p)),
            sweep.shard(b.state),
            self.horizon,
            writer=rec,
            output_interval=cfg["output"]["interval"],
            chunk_steps=cfg["time"]["chunk_steps"],
            progress=self.progress,
            label=self.label,
            members=runner.Members.fresh(len(b.active), b.active),
            describe_member=b.spec.describe,
        )
        failed = [m for m in members.message if m]
        if failed:
            raise SimulationError(f"calibration at {p}: " + "; ".join(failed))
        self.simulations += self.seeds
        return rec

    def observations(self, p: dict, names) -> dict:
        from ibmdem_jax.report.bed import _window

        rec = self.frames(p)
        t, H, dp, w = (np.stack(x, axis=1)[: self.seeds] for x in (rec.t, rec.H, rec.dp, rec.w))  # (seeds, frames)
        out = {n: np.zeros(self.seeds) for n in names}
        for m in range(self.seeds):
            sel = _window(t[m], self.average_from)
            if "bed_height" in out:
                out["bed_height"][m] = H[m][sel].mean()
            if "pressure_drop_std" in out:
                out["pressure_drop_std"][m] = dp[m][sel].std()
            if "mean_abs_omega" in out:
                out["mean_abs_omega"][m] = w[m][sel].mean()
        return out


def make_evaluator(cfg: Config, t: dict, seeds: int, seed_offset: int = 0, progress: bool = False):
    """The evaluator of target ``t``: a batch of DEM pours, or of coupled beds (``progress``: a bar
    per bed ensemble, which takes minutes to hours)."""
    path = cfg.base_dir / t["scene"]
    if t["coupled"]:
        return CoupledEvaluator(
            path, t["horizon"], t["average_from"], seeds, cfg.opts["seed_velocity"], seed_offset, progress
        )
    return Evaluator(path, t["horizon"], seeds, cfg.opts["seed_velocity"], seed_offset)


def _eval_key(t: dict) -> tuple:
    """Targets with the same scene, horizon, window and replicas share one ensemble."""
    return (t["scene"], t["horizon"], t.get("average_from"), t["seeds"])


def _entry_key(key, point) -> str:
    """A saved evaluation's identity: its ensemble (``_eval_key``) and its point, as JSON."""
    return json.dumps([list(key), [round(float(x), 12) for x in point]])


def _label(key) -> str:
    return f"{pathlib.Path(key[0]).stem} x{key[3]}"


# --- the calibration ---------------------------------------------------------------------------------------
