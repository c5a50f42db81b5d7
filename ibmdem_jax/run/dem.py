"""DEM-only runs: the DEM model of the host loop (:mod:`runner`) and its public wrappers.

A chunk is one jitted ``lax.while_loop`` of DEM steps that stops at a target step count (an output
frame), a step budget or the first hard error; its bounds are runtime values, so one compiled
chunk serves every chunk length and a resumed run is bit-for-bit the straight one. Frame k is at
the first step at or after k · interval, the last at ``ceil(t_end / dt)``. A chunk whose
neighbour list overflowed is replayed from its starting state with a larger list (histories
carried over), so overflow never corrupts a run.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ibmdem_jax import errors
from ibmdem_jax.run import loop as runner
from ibmdem_jax.dem.diagnostics import frame_diagnostics
from ibmdem_jax.dem.model import DemParams, DemStatic, DemState, make_dem_step
from ibmdem_jax.run.loop import replay_on_overflow  # noqa: F401  (re-exported: the coupled loop and tests use it)


@functools.lru_cache(maxsize=16)
def _chunk(static: DemStatic, batched: bool):
    step = make_dem_step(static)
    hard = jnp.int32(runner.HARD)

    def one(state, params, target, active, max_steps):
        def cond(c):
            s, k = c
            return active & (s.step < target) & (k < max_steps) & ((s.error & hard) == 0)

        def body(c):
            s, k = c
            return step(s, params), k + 1

        return jax.lax.while_loop(cond, body, (state, jnp.int32(0)))[0]

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, 0, None)) if batched else one)


@functools.lru_cache(maxsize=16)
def _diag_fn(static: DemStatic, batched: bool):
    f = lambda p, s: frame_diagnostics(static, p, s)
    return jax.jit(jax.vmap(f) if batched else f)


def steps_for(t_end, dt):
    """The DEM steps that reach ``t_end`` at step ``dt``: ceil(t_end / dt), with the quotient rounded
    to 6 decimals first so that t_end = k·dt is k steps despite round-off (arrays: per member)."""
    return np.ceil(np.round(np.asarray(t_end, np.float64) / np.asarray(dt, np.float64), 6)).astype(np.int64)


class _Steps:
    """Frame schedule in steps: frame k at the first step at or after k · interval (per member:
    ceil(k · interval / dt)), the last frame (k = ceil(t_end / interval)) at the end, ceil(t_end / dt)
    — so a run ended early and resumed has its frames where a straight run has them."""

    def __init__(self, dt, t_end: float, interval: float):
        self.dt = np.atleast_1d(np.asarray(dt, np.float64))
        self.interval = interval
        self.total = steps_for(t_end, self.dt)
        self.n_frames = max(1, int(np.ceil(t_end / interval - 1e-6)))

    def _steps(self, k: int):
        if k >= self.n_frames:
            return self.total
        return np.minimum(np.ceil(np.round(max(k, 0) * self.interval / self.dt, 6)), self.total).astype(np.int64)

    def target(self, k: int):
        return self._steps(k).astype(np.int32)

    def time(self, k: int) -> float:
        return float(np.max(self._steps(max(k, 0)) * self.dt))

    def first_frame(self, state) -> int:
        s = np.min(np.atleast_1d(np.asarray(state.step)))
        k = 1
        while k <= self.n_frames and np.all(self._steps(k) <= s):
            k += 1
        return k

    def reached(self, state, target):
        return np.atleast_1d(np.asarray(state.step)) >= np.asarray(target)

    def at_start(self, state) -> bool:
        return bool(np.all(np.asarray(state.step) == 0))


class DemModel(runner.ModelBase):
    """The DEM-only model of :func:`runner.run` (``batched``: leading member axis)."""

    def __init__(self, static: DemStatic, batched: bool = False):
        self.static, self.batched = static, batched
        self.dem_static = static

    def chunk(self, state, params, target, active, max_steps):
        act = self.active_flags(active)
        tgt = np.asarray(target, np.int32) if self.batched else np.int32(np.asarray(target).reshape(-1)[0])
        return self.call_chunk(_chunk(self.static, self.batched), state, params, tgt, act, jnp.int32(max_steps))

    def schedule(self, params, state, t_end, interval):
        return _Steps(params.dt, t_end, interval)

    dem_of = staticmethod(lambda s: s)
    with_dem = staticmethod(lambda s, d: d)

    def clock(self, state):
        return state.step

    def time(self, state):
        return np.atleast_1d(np.asarray(state.time, np.float64))

    def step(self, state):
        return state.step

    def error_bits(self, state):
        return state.error

    def frame_marker(self, state):
        return None

    def describe_error(self, state, b, bits):
        s = runner.member(state, b) if self.batched else state
        return f"stopped at step {int(s.step)} (t = {float(s.time):.6g} s): " + "; ".join(
            errors.describe(bits & runner.HARD)
        )

    def diagnostics(self, params, state, last):
        return {k: np.asarray(v) for k, v in _diag_fn(self.static, self.batched)(params, state).items()}

    def write_frame(self, writer, state, diag):
        writer.append(state, diag)

    def write_fields(self, writer, state):
        pass

    def write_checkpoint(self, writer, state, params):
        writer.checkpoint(state, params)

    def postfix(self, diag, members):
        h = np.atleast_1d(diag["bed_height"])[members.active if members.active.any() else slice(None)]
        post = {"H": f"{np.mean(h) * 1e3:.1f}mm", "v": f"{float(np.mean(diag['rms_velocity'])):.3g}"}
        if self.batched:
            post["live"] = f"{int(members.active.sum())}/{len(members.active)}"
        return post

    def summary(self, params, state, stats, wall, members):
        diag = self.diagnostics(params, state, None)
        if self.batched:
            return {
                "members": len(members.status),
                "status": list(members.status),
                "wall_s": wall,
                "steps": np.asarray(state.step).tolist(),
                "sim_time_s": self.time(state).tolist(),
                "dt": np.asarray(params.dt, np.float64).tolist(),
                "neighbour_reallocations": stats["reallocations"],
                "pair_capacity": int(state.pair_idx.shape[-1]),
                "bodies_outside_domain": [self.outside(state, b).tolist() for b in range(len(members.status))],
                "failures": [m for m in members.message if m],
                **{k: v.tolist() for k, v in diag.items()},
            }
        return {
            "steps": int(state.step) - int(stats["initial"].step),
            "sim_time_s": float(state.time),
            "wall_s": wall,
            "dt": float(params.dt),
            "at_rest": members.status[0] == "at_rest",
            "neighbour_reallocations": stats["reallocations"],
            "pair_capacity": int(state.pair_idx.shape[1]),
            "bodies_outside_domain": self.outside(state, 0).tolist(),
            **{k: float(v) for k, v in diag.items()},
        }


def advance(
    static: DemStatic,
    params: DemParams,
    state: DemState,
    n_steps: int,
    max_reallocations: int = 8,
    stats: dict | None = None,
) -> DemState:
    """Advance ``n_steps`` (one jitted chunk); reallocate and replay on neighbour overflow; raise
    :class:`SimulationError` on a hard error."""
    stats = stats if stats is not None else {"reallocations": 0}
    model = DemModel(static)
    target = np.int32(int(state.step) + n_steps)
    new = replay_on_overflow(
        static,
        lambda s: model.chunk(s, params, target, True, n_steps),
        state,
        stats,
        max_reallocations=max_reallocations,
    )
    hard = int(new.error) & runner.HARD
    if hard:
        raise errors.SimulationError(
            f"stopped between steps {int(state.step)} and {int(new.step)} "
            f"(t = {float(state.time):.6g}–{float(new.time):.6g} s): " + "; ".join(errors.describe(hard))
        )
    return new


def run(static: DemStatic, params: DemParams, state: DemState, t_end: float, **options) -> tuple[DemState, dict]:
    """Run from ``state`` to ``t_end``; returns the final state and a summary. ``options``: those of
    :func:`ibmdem_jax.run.loop.run` (``writer``, ``output_interval``, ``checkpoint_interval``,
    ``chunk_steps``, ``stop_at_rest``, ``rest_velocity``, ``rest_min_time``, ``progress``, ``label``)."""
    state, summary, _ = runner.run(DemModel(static), params, state, t_end, **options)
    return state, summary
