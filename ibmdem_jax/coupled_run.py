"""The host loop of a coupled (IBM-DEM) scene: jitted chunks of the coupled step, and between chunks
only — DEM neighbour-list reallocation (replay), gas and DEM error checks, output frames,
checkpoints and the progress bar.

A chunk is a jitted ``lax.while_loop`` of coupled steps that runs until the gas time reaches the
next output time, ``max_steps`` steps are done, or any hard error bit (gas or DEM; the DEM's
neighbour overflow included) is set. A while loop rather than a fixed-length scan because the gas
step is adaptive: the number of steps to the next frame is not known in advance, and a while loop
compiles once for every chunk length. A chunk that overflowed the DEM neighbour list is replayed from
its starting state with a larger list (``dem.model.reallocate``; contact histories carried over),
so an overflow never corrupts a run (the same rule as ``simulation.advance``).

Run file: the DEM layout of :mod:`io` plus ``/particles/{fluid_force, fluid_torque}`` (the loads
held over the DEM sub-steps of the frame's last gas step, buoyancy included) and
``/diagnostics/{pressure_drop, gas_dt, dem_dt, gas_cfl}`` (pressure drop: see
``diagnostics.pressure_drop``; gas_dt: the last gas step of the frame; dem_dt = gas_dt / substeps, or with the multirate DEM the frame's mean DEM step).
With ``output.fields_every`` = n > 0, every n-th frame (and the last) also writes a gas snapshot
``/fields/{time, step, velocity, pressure, solid_fraction}`` (``io.RunWriter.append_fields``).
Checkpoints store the DEM checkpoint of :mod:`io` plus the gas fields and the coupling arrays under
``/checkpoint/coupled``, so ``--resume`` restarts from the exact state.
"""
from __future__ import annotations

import functools
import math
import sys
import time
import warnings

import h5py
import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from . import errors, io
from .coupling import CoupledParams, CoupledState, CoupledStatic, make_coupled_step, make_dem_flush
from .simulation import replay_on_overflow
from .diagnostics import frame_diagnostics, pressure_drop, pressure_tap_weights
from .fluid import FluidState, check_state
from .fluid.timestep import stability_numbers
from .ibm.volume_fraction import solid_fraction

EXTRA_PARTICLES = {"fluid_force": "N", "fluid_torque": "N m"}
EXTRA_DIAGNOSTICS = {"pressure_drop": "Pa", "gas_dt": "s", "dem_dt": "s", "gas_cfl": "1"}
_HARD = ~int(errors.SOFT)


@functools.lru_cache(maxsize=8)
def _chunk_fn(static: CoupledStatic):
    step = make_coupled_step(static)
    flush = make_dem_flush(static)

    @jax.jit
    def chunk(state: CoupledState, params: CoupledParams, t_target, max_steps):
        def cond(c):
            s, k = c
            hard = ((s.fluid.error | s.bodies.error) & _HARD) != 0
            return (s.fluid.t < t_target) & (k < max_steps) & ~hard

        def body(c):
            s, k = c
            return step(s, params), k + 1
        # a multirate DEM is brought to the gas time: frames and checkpoints are synchronised
        return flush(jax.lax.while_loop(cond, body, (state, jnp.int32(0)))[0], params)
    return chunk


def advance(static: CoupledStatic, params: CoupledParams, state: CoupledState, t_target: float,
            max_steps: int, stats: dict, max_reallocations: int = 8) -> CoupledState:
    """One chunk towards ``t_target``; reallocate and replay on DEM neighbour overflow; raise
    :class:`SimulationError` on a hard gas or DEM error."""
    dtype = state.fluid.t.dtype
    chunk = _chunk_fn(static)
    new = replay_on_overflow(
        static.dem, lambda s: chunk(s, params, jnp.asarray(t_target, dtype), jnp.int32(max_steps)), state,
        stats, dem_of=lambda s: s.bodies, with_dem=lambda s, d: s._replace(bodies=d),
        max_reallocations=max_reallocations)
    check_state(new.fluid)
    hard = int(new.bodies.error) & _HARD
    if hard:
        raise errors.SimulationError(
            f"DEM stopped between gas steps {int(state.fluid.step)} and {int(new.fluid.step)} "
            f"(t = {float(state.fluid.t):.6g}–{float(new.fluid.t):.6g} s): " + "; ".join(errors.describe(hard)))
    return new


def coupled_diagnostics(static: CoupledStatic, params: CoupledParams, state: CoupledState,
                        z_tap: float, dem_dt: float | None = None) -> dict:
    """Frame diagnostics; ``dem_dt``: the mean DEM step over the frame (multirate), else
    gas_dt / substeps."""
    d = {k: float(v) for k, v in frame_diagnostics(static.dem, params.dem, state.bodies).items()}
    f = state.fluid
    dt = float(f.dt_prev) if int(f.step) > 0 else float("nan")
    d["pressure_drop"] = float(pressure_drop(f.p, static.fluid.grid, z_tap))
    d["gas_dt"] = dt
    d["dem_dt"] = dt / static.substeps if dem_dt is None else dem_dt
    d["gas_cfl"] = float(stability_numbers(f.u, f.dt_prev, static.fluid, params.fluid)[0]) if int(f.step) else float("nan")
    return d


# --- checkpoints ----------------------------------------------------------------------------------

_COUPLED = ("fluid_force", "fluid_torque", "enclosed_p", "enclosed_l", "dem_lag", "impulse_f", "impulse_t")


def write_checkpoint(path, state: CoupledState, params: CoupledParams):
    io.write_checkpoint(path, state.bodies, params.dem)
    with h5py.File(path, "a") as f:
        g = f["checkpoint"].create_group("coupled")
        for k in FluidState._fields:
            g.create_dataset(f"fluid_{k}", data=np.asarray(getattr(state.fluid, k)))
        for k in _COUPLED:
            g.create_dataset(k, data=np.asarray(getattr(state, k)))


def read_checkpoint(path, static: CoupledStatic, template: CoupledState) -> CoupledState:
    bodies, _ = io.read_checkpoint(path, static.dem, template.bodies)
    with h5py.File(path, "r") as f:
        if "coupled" not in f["checkpoint"]:
            raise FileNotFoundError(f"{path}: the checkpoint is a DEM-only one (no gas state)")
        g = f["checkpoint/coupled"]
        fluid = FluidState(**{k: jnp.asarray(g[f"fluid_{k}"][()]) for k in FluidState._fields})
        # checkpoints written before the multirate DEM have no lag (chunks end synchronised anyway)
        rest = {k: jnp.asarray(g[k][()]) if k in g else jnp.zeros_like(getattr(template, k)) for k in _COUPLED}
    return CoupledState(fluid, bodies, **rest)


# --- the run ----------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=8)
def _solid_fraction_fn(static: CoupledStatic):
    return jax.jit(lambda b: solid_fraction(static.ibm, b.position, b.orientation))


def write_fields(writer, static: CoupledStatic, state: CoupledState):
    """A gas snapshot of ``state`` into the run file (``io.RunWriter.append_fields``)."""
    f = state.fluid
    writer.append_fields(int(state.bodies.step), float(f.t), static.fluid.grid, f.u, f.p,
                         _solid_fraction_fn(static)(state.bodies))


def run(static: CoupledStatic, params: CoupledParams, state: CoupledState, t_end: float, *, writer=None,
        output_interval: float | None = None, checkpoint_interval: float = 0.0, chunk_steps: int = 500,
        z_tap: float = 0.2, progress: bool = True, label: str = "bed",
        fields_every: int = 0) -> tuple[CoupledState, dict]:
    """Run from ``state`` to gas time ``t_end``; returns the final state and a summary. With a
    ``writer``, every output frame is appended, and every ``fields_every``-th frame (counting from
    t = 0) also writes a gas snapshot."""
    interval = output_interval or t_end
    t = float(state.fluid.t)
    step0 = int(state.fluid.step)
    dem0 = int(state.bodies.step)
    last_frame = (t, dem0)     # multirate: the frame's mean DEM step from these
    # frame times are multiples of the interval (a hair below, so float32 time lands on them)
    eps = 1e-9 * max(1.0, t_end)
    next_frame = (math.floor(t / interval + 1e-6) + 1) * interval
    next_ckpt = ((math.floor(t / checkpoint_interval + 1e-6) + 1) * checkpoint_interval
                 if checkpoint_interval > 0 else None)
    stats = {"reallocations": 0}
    bar = tqdm(total=round(t_end * 1e3, 6), initial=round(min(t, t_end) * 1e3, 6), desc=label, unit="ms",
               file=sys.stderr, disable=not progress, dynamic_ncols=True,
               bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} ms [{elapsed}<{remaining}{postfix}]")
    if writer is not None and step0 == 0:
        writer.append(state.bodies, coupled_diagnostics(static, params, state, z_tap),
                      {"fluid_force": state.fluid_force, "fluid_torque": state.fluid_torque})
        if fields_every:
            write_fields(writer, static, state)
    warned_left = False
    t0 = time.perf_counter()
    while t < t_end - eps:   # t: host view of the gas time (snapped onto reached frame times)
        target = min(next_frame, t_end)
        # the loop stops at t >= tt in the state's precision: compare with that very value here
        tt = float(np.asarray(target - eps, dtype=np.asarray(state.fluid.t).dtype))
        state = advance(static, params, state, tt, chunk_steps, stats)
        t_new = float(state.fluid.t)
        # advance the bar to the reached time (never past its total: float32 time can overshoot t_end)
        bar.update(max(0.0, min(bar.total, round(min(t_new, t_end) * 1e3, 6)) - bar.n))
        t = t_new
        if t >= tt:           # frame (or end) reached: snap the host's view onto the target
            t = max(t, target)
        if not warned_left and int(state.bodies.error) & errors.Flag.LEFT_DOMAIN:
            warnings.warn(f"t = {t:.4g} s: a body left the domain; it is kept and reported in the summary")
            warned_left = True
        if t >= next_frame - eps or t >= t_end - eps:
            n_dem = int(state.bodies.step) - last_frame[1]
            mean_dem = (t_new - last_frame[0]) / n_dem if static.dem_dt_cap > 0 and n_dem > 0 else None
            last_frame = (t_new, int(state.bodies.step))
            diag = coupled_diagnostics(static, params, state, z_tap, mean_dem)
            if writer is not None:
                writer.append(state.bodies, diag, {"fluid_force": state.fluid_force,
                                                   "fluid_torque": state.fluid_torque})
                frame = round(min(t, t_end) / interval)
                if fields_every and (frame % fields_every == 0 or t >= t_end - eps):
                    write_fields(writer, static, state)
            bar.set_postfix(dp=f"{diag['pressure_drop']:.1f}Pa", H=f"{diag['bed_height'] * 1e3:.1f}mm",
                            dt=f"{diag['gas_dt']:.2e}s")
            while next_frame <= t + eps:
                next_frame += interval
        if writer is not None and next_ckpt is not None and t >= next_ckpt - eps:
            write_checkpoint(writer.path, state, params)
            while next_ckpt <= t + eps:
                next_ckpt += checkpoint_interval
    bar.close()
    wall = time.perf_counter() - t0
    if writer is not None:
        write_checkpoint(writer.path, state, params)
    diag = coupled_diagnostics(static, params, state, z_tap)
    x = np.asarray(state.bodies.position)
    left = np.nonzero(np.any((x < 0) | (x > np.asarray(static.dem.domain)), axis=1))[0]
    steps = int(state.fluid.step) - step0
    summary = {"gas_steps": steps, "dem_steps": int(state.bodies.step) - dem0, "substeps": static.substeps,
               "dem_multirate": static.dem_dt_cap > 0,
               "sim_time_s": float(state.fluid.t), "wall_s": wall,
               "wall_per_gas_step_s": wall / max(steps, 1),
               "neighbour_reallocations": stats["reallocations"],
               "pressure_tap_height": pressure_tap_weights(static.fluid.grid, z_tap)[3],
               "bodies_outside_domain": left.tolist(), **diag}
    return state, summary


def run_scene(scene, out, *, resume: bool = False, progress: bool = True) -> dict:
    """``ibmdem run`` for a coupled scene: writer, optional resume, the run; returns the summary."""
    c = scene.coupled
    cfg = scene.config
    state = c.state
    attrs = {f"dem_{k}": v for k, v in scene.dt_info.items()}
    attrs.update({f"coupled_{k}": v for k, v in c.info.items()})
    wall_before = 0.0
    if resume:
        state = read_checkpoint(out, c.static, c.state)
        with h5py.File(out, "r") as f:    # wall time of the earlier legs (a leg cut short adds none)
            wall_before = float(f.attrs.get("wall_s_total", f.attrs.get("summary_wall_s", 0.0)))
        writer = io.RunWriter(out, c.static.dem.n_bodies, resume_at_step=int(state.bodies.step))
    else:
        writer = io.RunWriter(out, c.static.dem.n_bodies, scene.text, attrs=attrs,
                              extra_particles=EXTRA_PARTICLES, extra_diagnostics=EXTRA_DIAGNOSTICS)
        with h5py.File(out, "a") as f:
            k0, k1, w1, z = pressure_tap_weights(c.static.fluid.grid, cfg["output"]["pressure_tap_height"])
            f["diagnostics/pressure_drop"].attrs["definition"] = (
                "mean cell-centre pressure of the first cell layer minus the mean at z_tap (linear "
                "interpolation between the two cell-centre layers around it); includes the gas's "
                "hydrostatic head")
            f["diagnostics/pressure_drop"].attrs["z_tap"] = z
            f["diagnostics/gas_dt"].attrs["definition"] = "the last gas step of the frame"
            f["diagnostics/dem_dt"].attrs["definition"] = (
                "multirate DEM: the frame's simulated time / its DEM steps (each at most time.dt); "
                "otherwise gas_dt / substeps (DEM sub-step)")
    state, summary = run(c.static, c.params, state, cfg["time"]["end"], writer=writer,
                         output_interval=cfg["output"]["interval"],
                         checkpoint_interval=cfg["output"]["checkpoint_interval"],
                         chunk_steps=cfg["time"]["chunk_steps"],
                         z_tap=cfg["output"]["pressure_tap_height"], progress=progress, label=scene.name,
                         fields_every=cfg["output"]["fields_every"])
    summary["wall_s_total"] = wall_before + summary["wall_s"]
    writer.set_attrs(wall_s_total=summary["wall_s_total"],
                     **{f"summary_{k}": v for k, v in summary.items() if not isinstance(v, list)})
    return summary
