"""The one host loop, for DEM-only, coupled (IBM-DEM) and batched (sweep) runs.

The physics lives in a *model* (``simulation.DemModel``, ``coupled_run.CoupledModel``): its jitted
chunk advances the state until a target (a step count for the DEM, a gas time for the coupled
step), a step budget, or a hard error — one ``lax.while_loop`` whose bounds are runtime values, so
it compiles once and a run gives bit-identical states however it is cut into chunks (a resumed
run equals a straight one). Between chunks, and only there, this loop does the host work: replay
on neighbour-list overflow, error decoding, output frames and gas snapshots, checkpoints, the
at-rest stop and the progress bar.

A batch (``model.batched``: every state and params leaf has a leading member axis) runs the same
loop: the chunk is the single chunk under ``vmap`` (every member with its own step or gas time
step; ``while_loop`` under ``vmap`` runs until every member is at the target, so members reach
each frame together), a list overflow in any member reallocates the shared capacity and replays
the whole batch, and a member that hits a hard error (NaN, too deep an overlap, a gas CFL
blow-up) is frozen (``active`` false: its chunk no longer steps) and reported with its step and
cause while the others go on. A single run raises :class:`errors.SimulationError` instead.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Protocol

import jax
import numpy as np
from tqdm.auto import tqdm

from ibmdem_jax import errors

HARD = ~int(errors.SOFT)


@dataclass
class Members:
    """Per-member bookkeeping of a batch (B members; a single run is B = 1)."""

    active: np.ndarray  # bool (B,): still stepping
    status: list = field(default_factory=list)  # "running" | "done" | "at_rest" | "failed"
    message: list = field(default_factory=list)  # why a member failed ("" otherwise)
    # the three arrays: always given (by fresh()), the None defaults are placeholders
    failed_step: np.ndarray = None  # type: ignore[assignment]  # int (B,), -1 if not failed
    failed_time: np.ndarray = None  # type: ignore[assignment]
    left_warned: np.ndarray = None  # type: ignore[assignment]

    @classmethod
    def fresh(cls, n: int, active=None):
        a = np.ones(n, bool) if active is None else np.asarray(active, bool).copy()
        return cls(
            a,
            ["running" if x else "padding" for x in a],
            [""] * n,
            np.full(n, -1),
            np.full(n, np.nan),
            np.zeros(n, bool),
        )


class Model(Protocol):
    """What :func:`run` needs of a model (:class:`ibmdem_jax.run.dem.DemModel`,
    :class:`ibmdem_jax.run.coupled.CoupledModel`); ``batched``: every leaf has a member axis."""

    batched: bool
    dem_static: Any  # the DemStatic (lists are reallocated against it)

    def chunk(self, state, params, target, active, max_steps): ...
    def schedule(self, params, state, t_end: float, interval: float): ...
    def dem_of(self, state): ...
    def with_dem(self, state, dem): ...
    def clock(self, state): ...
    def time(self, state) -> np.ndarray: ...
    def step(self, state): ...
    def error_bits(self, state): ...
    def frame_marker(self, state): ...
    def describe_error(self, state, b: int, bits: int) -> str: ...
    def outside(self, state, b: int) -> np.ndarray: ...
    def diagnostics(self, params, state, last) -> dict: ...
    def write_frame(self, writer, state, diag) -> None: ...
    def write_fields(self, writer, state) -> None: ...
    def write_checkpoint(self, writer, state, params) -> None: ...
    def postfix(self, diag, members: Members) -> dict: ...
    def summary(self, params, state, stats: dict, wall: float, members: Members) -> dict: ...


class ModelBase:
    """What the two models share: the member flags a chunk takes and the bodies outside the box."""

    batched: bool
    dem_static: Any
    dem_of: Any  # state -> its DemState (a staticmethod of each model)

    def call_chunk(self, fn, state, params, target, active, max_steps):
        """``fn(state, params, target, active, max_steps)`` (a jitted chunk); across processes
        (:mod:`distributed`) as one SPMD computation with the batch sharded over every process's
        devices, host values in and out."""
        from ibmdem_jax.run import distributed

        args = (state, params, target, active, max_steps)
        if not (self.batched and distributed.active()):
            return fn(*args)
        return distributed.call(fn, len(active), *args)

    def active_flags(self, active):
        """The chunk's ``active`` argument: (B,) bools for a batch, one bool for a single run."""
        return np.asarray(active, bool) if self.batched else bool(np.asarray(active).reshape(-1)[0])

    def outside(self, state, b):
        """Indices of member b's bodies whose centre is outside the domain box."""
        x = np.asarray(self.dem_of(state).position)
        x = x[b] if self.batched else x
        return np.nonzero(np.any((x < 0) | (x > np.asarray(self.dem_static.domain)), axis=-1))[0]


def run_options(cfg: dict, rest: bool = True) -> dict:
    """The keyword arguments of :func:`run` that a validated scene's ``[output]`` and ``[time]``
    set (``rest=False``: without the at-rest stop, which coupled runs do not take)."""
    out, tim = cfg["output"], cfg["time"]
    opts = {
        "output_interval": out["interval"],
        "checkpoint_interval": out["checkpoint_interval"],
        "chunk_steps": tim["chunk_steps"],
    }
    if rest:
        opts.update(
            stop_at_rest=tim["stop_at_rest"], rest_velocity=tim["rest_velocity"], rest_min_time=tim["rest_min_time"]
        )
    return opts


def overflowed(dem) -> bool:
    """Host side: whether a DEM state (single or batched) flags a neighbour-list overflow."""
    return (
        dem is not None
        and dem.pairs is not None
        and bool(np.any(np.asarray(dem.error) & errors.Flag.NEIGHBOUR_OVERFLOW))
    )


def replay_on_overflow(
    dem_static, run_chunk, state, stats: dict, dem_of=lambda s: s, with_dem=lambda s, d: d, max_reallocations: int = 8
):
    """Host side: ``run_chunk(state)``; while the DEM part of the result (``dem_of``) flags a
    neighbour-list overflow, give the *starting* state lists with room for what the overflowing
    build needed (``needed`` of the result, × the capacity multiplier; histories carried over) and
    replay the chunk. Returns the first result that did not overflow. ``dem_of`` / ``with_dem`` get
    and set the DEM state inside a larger (coupled) state; a batch (leading member axis) is
    replayed whole when any member overflowed, with the capacity its most demanding member needs.
    After a reallocation ``stats["start"]`` holds the reallocated starting state, for callers that
    replay the same start again (calibration evaluations)."""
    from ibmdem_jax.dem.model import reallocate

    for _ in range(max_reallocations + 1):
        new = run_chunk(state)
        dem = dem_of(new)
        if overflowed(dem):
            needed = np.asarray(dem.pairs.needed).reshape(-1, 3).max(axis=0)
            state = with_dem(state, reallocate(dem_static, dem_of(state), needed=needed))
            stats["reallocations"] += 1
            stats["start"] = state
            continue
        return new
    raise errors.SimulationError("neighbour list kept overflowing after reallocation")


def _members(x, batched: bool) -> np.ndarray:
    a = np.asarray(x)
    return a if batched else a[None]


def run(
    model: Model,
    params,
    state,
    t_end: float,
    *,
    writer=None,
    output_interval: float | None = None,
    checkpoint_interval: float = 0.0,
    chunk_steps: int = 2000,
    stop_at_rest: bool = False,
    rest_velocity: float = 0.01,
    rest_min_time: float = 0.0,
    progress: bool = True,
    label: str = "run",
    fields_every: int = 0,
    members: Members | None = None,
    describe_member=None,
):
    """Run from ``state`` to ``t_end`` (see the module doc); returns (state, summary, members).

    ``writer``: an ``io.RunWriter`` (every frame is appended; frame 0 when the run starts at t = 0);
    ``fields_every`` = n > 0: a gas snapshot every n-th frame (coupled models); ``describe_member``:
    b -> text naming member b's parameters, for the failure reports of a batch.
    """
    batched = model.batched
    sched = model.schedule(params, state, t_end, output_interval or t_end)
    B = int(np.asarray(model.clock(state)).reshape(-1).shape[0])
    members = members or Members.fresh(B)
    stats = {"reallocations": 0, "initial": state}  # summaries count steps from the run's start
    k = sched.first_frame(state)
    next_ckpt = (
        (math.floor(sched.time(k - 1) / checkpoint_interval + 1e-6) + 1) * checkpoint_interval
        if checkpoint_interval > 0
        else None
    )
    eps = 1e-9 * max(1.0, t_end)
    bar = tqdm(
        total=round(t_end * 1e3, 6),
        initial=round(min(sched.time(k - 1), t_end) * 1e3, 6),
        desc=label,
        unit="ms",
        file=sys.stderr,
        disable=not progress,
        dynamic_ncols=True,
        bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} ms [{elapsed}<{remaining}{postfix}]",
    )
    last = model.frame_marker(state)
    if writer is not None and sched.at_start(state):
        diag = model.diagnostics(params, state, None)
        model.write_frame(writer, state, diag)
        if fields_every:
            model.write_fields(writer, state)
        # the first commit holds the first frame and a checkpoint: a kill at any moment resumes
        model.write_checkpoint(writer, state, params)
    t0 = time.perf_counter()
    stop: dict = {}
    restore = _stop_on_signals(stop) if writer is not None else None
    try:
        while members.active.any() and k <= sched.n_frames:
            target = sched.target(k)
            good = state
            state = replay_on_overflow(
                model.dem_static,
                lambda s: model.chunk(s, params, target, members.active, chunk_steps),
                state,
                stats,
                model.dem_of,
                model.with_dem,
            )
            try:
                _check(model, state, members, batched, describe_member)
            except errors.SimulationError as exc:
                if writer is None:
                    raise
                good = stats.get("start", good) if stats["reallocations"] else good
                model.write_checkpoint(writer, good, params)  # the last good state, committed
                t_good = float(np.min(model.time(good)))
                raise errors.SimulationError(
                    f"{exc}; the last good state (t = {t_good:.6g} s, before the failing "
                    f"chunk) is the checkpoint of {writer.path}"
                ) from None
            now = model.time(state)
            live = members.active
            shown = float(np.min(now[live])) if live.any() else float(np.max(now))
            bar.update(max(0.0, min(bar.total, round(min(shown, t_end) * 1e3, 6)) - bar.n))
            if not np.all(sched.reached(state, target)[live]):
                if stop:
                    break  # a signal: stop after this chunk (a checkpoint between frames)
                continue  # the step budget ran out before the frame: another chunk
            diag = model.diagnostics(params, state, last)
            last = model.frame_marker(state)
            if writer is not None:
                model.write_frame(writer, state, diag)
                if fields_every and (k % fields_every == 0 or k == sched.n_frames):
                    model.write_fields(writer, state)
            bar.set_postfix(model.postfix(diag, members))
            if stop_at_rest:
                rest = (
                    (now >= rest_min_time) & (_members(diag["rms_velocity"], batched) < rest_velocity) & members.active
                )
                for b in np.nonzero(rest)[0]:
                    members.active[b], members.status[b] = False, "at_rest"
            tk = sched.time(k)
            if writer is not None and next_ckpt is not None and tk >= next_ckpt - eps:
                model.write_checkpoint(writer, state, params)
                while next_ckpt <= tk + eps:
                    next_ckpt += checkpoint_interval
            k += 1
            if stop:
                break  # a signal: stop after this frame
        if stop:  # SIGTERM / SIGINT: a final checkpoint of the last chunk's state, then stop
            model.write_checkpoint(writer, state, params)
            writer.flush()
            t_stop = float(np.min(model.time(state)))
            name = signal.Signals(stop["signum"]).name
            raise errors.Interrupted(
                f"{name} received: stopped at t = {t_stop:.6g} s with a checkpoint in "
                f"{writer.path}; continue with --resume",
                stop["signum"],
            )
    finally:
        if restore is not None:
            restore()
        if writer is not None:
            writer.flush()  # the frames so far reach the disk whatever happens
    bar.close()
    wall = time.perf_counter() - t0
    for b in range(B):
        if members.status[b] == "running":
            members.status[b] = "done"
    if writer is not None:
        model.write_checkpoint(writer, state, params)
    summary = model.summary(params, state, stats, wall, members)
    return state, summary, members


def _stop_on_signals(stop: dict):
    """Make SIGTERM (what a batch scheduler sends before it kills a job) and SIGINT (Ctrl-C) ask the
    loop to stop after its current frame with a final checkpoint (``stop["signum"]`` is set); a
    second SIGINT stops at once (KeyboardInterrupt). Returns the function that restores the previous
    handlers; a no-op outside the main thread (Python delivers signals only there)."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum, frame):
        if signum == signal.SIGINT and stop:
            raise KeyboardInterrupt
        stop.setdefault("signum", signum)

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGINT)}

    def restore():
        for sig, h in old.items():
            signal.signal(sig, h)

    return restore


def _check(model, state, members: Members, batched: bool, describe_member) -> None:
    """Decode the error bits after a chunk: freeze members with a hard error (raise for a single
    run), warn once per member about bodies that left the domain."""
    bits = _members(model.error_bits(state), batched)
    step = _members(model.step(state), batched)
    now = model.time(state)
    for b in np.nonzero(members.active & ((bits & HARD) != 0))[0]:
        text = model.describe_error(state, b, int(bits[b]))
        if not batched:
            raise errors.SimulationError(text)
        who = describe_member(b) if describe_member else f"member {b}"
        members.active[b] = False
        members.status[b], members.message[b] = "failed", f"{who}: {text}"
        members.failed_step[b], members.failed_time[b] = int(step[b]), float(now[b])
        warnings.warn(f"sweep {who} failed and is frozen (the others go on): {text}", stacklevel=2)
    for b in np.nonzero((bits & int(errors.Flag.LEFT_DOMAIN)) != 0)[0]:
        if not members.left_warned[b]:
            members.left_warned[b] = True
            who = f" ({describe_member(b) if describe_member else f'member {b}'})" if batched else ""
            warnings.warn(
                f"t = {float(now[b]):.4g} s{who}: bodies {model.outside(state, b)[:10].tolist()} left the "
                "domain; they are kept and reported in the summary",
                stacklevel=2,
            )


def member(tree, b: int):
    """Member ``b`` of a batched pytree (host side)."""
    return jax.tree_util.tree_map(lambda a: a[b], tree)
