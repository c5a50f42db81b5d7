"""HDF5 run files (DESIGN §5 layout) and bit-exact restart checkpoints.

Layout (SI units; a ``units`` attribute on every dataset)::

    /time                               (frames,)
    /particles/{position, velocity, angular_velocity, contact_force}   (frames, N, 3)
    /particles/orientation              (frames, N, 4)   unit quaternion (w, x, y, z), body → lab
    /diagnostics/{bed_height, surface_height, kinetic_energy, rotational_energy, rms_velocity}   (frames,)
    /checkpoint/...                     the full state at the last checkpoint (contact history too)
    root attributes: scene (the scene text), version, git_commit, created, dt, dt_auto, ...

DEM-only scenes have no fluid, so they write no ``fluid_force``/``fluid_torque`` datasets. Coupled
scenes (``ibmdem_jax.coupled_run``) pass ``extra_particles`` / ``extra_diagnostics`` to the writer:
``/particles/{fluid_force, fluid_torque}`` and ``/diagnostics/{pressure_drop, gas_dt, dem_dt, ...}``.
"""
from __future__ import annotations

import datetime
import pathlib
import subprocess

import h5py
import jax.numpy as jnp
import numpy as np

from . import __version__
from .dem.model import DemState
from .dem.neighbours import PairList
from .dem.vec3 import V3

PARTICLE_FIELDS = {"position": ("position", "m"), "orientation": ("orientation", "1"),
                   "velocity": ("velocity", "m/s"), "angular_velocity": ("angular_velocity", "rad/s"),
                   "contact_force": ("contact_force", "N")}
DIAGNOSTICS = {"bed_height": "m", "surface_height": "m", "kinetic_energy": "J", "rotational_energy": "J",
               "rms_velocity": "m/s"}
_STATE_ARRAYS = ("position", "orientation", "velocity", "angular_velocity", "force", "torque",
                 "contact_force", "pair_idx", "pair_shear", "pair_segment", "wall_idx", "wall_shear",
                 "wall_segment", "time", "step", "error")


_V3_FIELDS = ("pair_shear", "wall_shear")


def git_commit() -> str:
    try:
        here = pathlib.Path(__file__).resolve().parent
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                              timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


class RunWriter:
    """Appends frames to a run file; on resume it truncates the frames written after the checkpoint.

    ``members`` = M (a sweep): every per-run dataset gets a leading member axis — ``/time`` and
    ``/step`` (M, frames), ``/particles/*`` (M, frames, N, w), ``/diagnostics/*`` (M, frames),
    ``/fields/*`` (M, snapshots, ...) — and ``append`` takes arrays with that leading axis.
    """

    def __init__(self, path, n_bodies: int, scene_text: str = "", attrs: dict | None = None,
                 resume_at_step: int | None = None, extra_particles: dict | None = None,
                 extra_diagnostics: dict | None = None, members: int | None = None,
                 resume: bool = False):
        """``extra_particles`` / ``extra_diagnostics``: {name: unit} of further (frames, N, 3) and
        (frames,) datasets; ``append`` then takes their values (``particles=`` and ``diag``).
        Resuming (``resume`` or ``resume_at_step``) keeps the frames the checkpoint had written
        (its ``frames`` attribute; older files: the frames up to ``resume_at_step``)."""
        self.path = pathlib.Path(path)
        self.members = members
        if resume or resume_at_step is not None:
            with h5py.File(self.path, "a") as f:
                self.members = f.attrs.get("members", None)
                self.members = None if self.members is None else int(self.members)
                ax = self._axis
                ck = f.get("checkpoint")
                if ck is not None and "frames" in ck.attrs:
                    keep, keep_fields = int(ck.attrs["frames"]), int(ck.attrs.get("field_frames", 0))
                else:
                    keep = int(np.searchsorted(f["step"][:], resume_at_step, side="right"))
                    keep_fields = (int(np.searchsorted(f["fields/step"][:], resume_at_step, side="right"))
                                   if "fields" in f else 0)
                for ds in _frame_datasets(f):
                    ds.resize(keep, axis=ax)
                if "fields" in f:
                    for ds in f["fields"].values():
                        ds.resize(keep_fields, axis=ax)
            return
        lead = () if members is None else (members,)
        with h5py.File(self.path, "w") as f:
            f.attrs["scene"] = scene_text
            f.attrs["version"] = __version__
            f.attrs["git_commit"] = git_commit()
            f.attrs["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat()
            if members is not None:
                f.attrs["members"] = members
            for k, v in (attrs or {}).items():
                f.attrs[k] = v

            def frames(group, name, tail, dtype, unit):
                shape = lead + (0,) + tail
                ds = group.create_dataset(name, shape, maxshape=lead + (None,) + tail, dtype=dtype,
                                          chunks=lead + (1,) + tail if tail else None)
                ds.attrs["units"] = unit
                return ds
            frames(f, "time", (), "f8", "s")
            frames(f, "step", (), "i8", "1")
            g = f.create_group("particles")
            for name, (_, unit) in PARTICLE_FIELDS.items():
                frames(g, name, (n_bodies, 4 if name == "orientation" else 3), "f4", unit)
            for name, unit in (extra_particles or {}).items():
                frames(g, name, (n_bodies, 3), "f4", unit)
            d = f.create_group("diagnostics")
            for name, unit in {**DIAGNOSTICS, **(extra_diagnostics or {})}.items():
                frames(d, name, (), "f8", unit)
            d["bed_height"].attrs["definition"] = "2 x mean height of the body centres of mass"
            d["surface_height"].attrs["definition"] = "mean centre height of the highest 20 % of the bodies"

    @property
    def _axis(self) -> int:
        """The frame axis of the per-run datasets (1 behind a member axis)."""
        return 0 if self.members is None else 1

    def frames_written(self) -> int:
        with h5py.File(self.path, "r") as f:
            return int(f["time"].shape[self._axis])

    def append(self, state: DemState, diag: dict, particles: dict | None = None):
        """One frame: the DEM state's fields, ``diag`` (every diagnostics dataset of the file) and
        ``particles`` (the extra per-particle datasets, e.g. the fluid loads); with members, each
        value carries the leading member axis."""
        ax = self._axis
        with h5py.File(self.path, "a") as f:
            n = f["time"].shape[ax]
            for ds in _frame_datasets(f):
                ds.resize(n + 1, axis=ax)
            at = (slice(None), n) if ax else (n,)
            f["time"][at] = np.asarray(state.time, np.float64)
            f["step"][at] = np.asarray(state.step)
            for name, (field, _) in PARTICLE_FIELDS.items():
                f["particles"][name][at] = np.asarray(getattr(state, field))
            for name in f["particles"]:
                if name not in PARTICLE_FIELDS:
                    f["particles"][name][at] = np.asarray(particles[name])
            for name in f["diagnostics"]:
                f["diagnostics"][name][at] = np.asarray(diag[name], np.float64)

    def append_fields(self, step, time, grid, velocity, pressure, solid_fraction):
        """One gas snapshot under ``/fields``: the staggered face velocities (3, nx, ny, nz) — component
        d at x_d = origin_d + (k + 1) Δ, the others at cell centres — and the cell-centre pressure and
        solid fraction (nx, ny, nz); float32, gzip-compressed, one chunk per snapshot (and member)."""
        lead = () if self.members is None else (self.members,)
        ax = self._axis
        with h5py.File(self.path, "a") as f:
            if "fields" not in f:
                g = f.create_group("fields")
                g.attrs["origin"], g.attrs["spacing"] = np.asarray(grid.origin), np.asarray(grid.spacing)
                g.attrs["shape"] = np.asarray(grid.shape)
                for name, shape, unit, dt in (("time", (), "s", "f8"), ("step", (), "1", "i8"),
                                              ("velocity", (3,) + tuple(grid.shape), "m/s", "f4"),
                                              ("pressure", tuple(grid.shape), "Pa", "f4"),
                                              ("solid_fraction", tuple(grid.shape), "1", "f4")):
                    kw = dict(chunks=(1,) * len(lead) + (1,) + shape, compression="gzip", compression_opts=1) if shape else {}
                    g.create_dataset(name, lead + (0,) + shape, maxshape=lead + (None,) + shape, dtype=dt,
                                     **kw).attrs["units"] = unit
                g["velocity"].attrs["staggering"] = "component d at x_d = origin_d + (k + 1) dx; others at cell centres"
                g["pressure"].attrs["definition"] = "gas pressure at cell centres (Pa), 0 at the outlet face; includes the gas's hydrostatic head"
            g = f["fields"]
            n = g["time"].shape[ax]
            for ds in g.values():
                ds.resize(n + 1, axis=ax)
            at = (slice(None), n) if ax else (n,)
            g["time"][at], g["step"][at] = np.asarray(time, np.float64), np.asarray(step)
            g["velocity"][at] = np.asarray(velocity)
            g["pressure"][at] = np.asarray(pressure)
            g["solid_fraction"][at] = np.asarray(solid_fraction)

    def field_frames(self) -> int:
        with h5py.File(self.path, "r") as f:
            return int(f["fields/time"].shape[self._axis]) if "fields" in f else 0

    def set_attrs(self, **attrs):
        with h5py.File(self.path, "a") as f:
            for k, v in attrs.items():
                f.attrs[k] = v

    def checkpoint(self, state: DemState, params):
        write_checkpoint(self.path, state, params)
        self.mark_checkpoint()

    def mark_checkpoint(self, **attrs):
        """Record in the checkpoint how many frames (and gas snapshots) it covers, for resume."""
        n, nf = self.frames_written(), self.field_frames()
        with h5py.File(self.path, "a") as f:
            f["checkpoint"].attrs["frames"] = n
            f["checkpoint"].attrs["field_frames"] = nf
            for k, v in attrs.items():
                f["checkpoint"].attrs[k] = v


def _frame_datasets(f):
    yield f["time"]
    yield f["step"]
    for name in f["particles"]:
        yield f["particles"][name]
    for name in f["diagnostics"]:
        yield f["diagnostics"][name]


def write_checkpoint(path, state: DemState, params):
    """Store every array of the state, including contact histories and the neighbour list."""
    with h5py.File(path, "a") as f:
        if "checkpoint" in f:
            del f["checkpoint"]
        g = f.create_group("checkpoint")
        for k in _STATE_ARRAYS:
            v = getattr(state, k)
            g.create_dataset(k, data=np.stack([np.asarray(c) for c in v]) if k in _V3_FIELDS else np.asarray(v))
        p = g.create_group("params")
        for k, v in params._asdict().items():
            p.create_dataset(k, data=np.asarray(v))
        if state.pairs is not None:
            n = g.create_group("pair_list")
            for k, v in state.pairs._asdict().items():
                n.create_dataset(k, data=np.asarray(v))


def read_checkpoint(path, static, template_state: DemState | None = None):
    """Rebuild the exact state of the last checkpoint (``template_state`` is not needed any more and
    kept for the callers' signature)."""
    with h5py.File(path, "r") as f:
        if "checkpoint" not in f:
            raise FileNotFoundError(f"{path} holds no checkpoint to resume from")
        g = f["checkpoint"]
        arrays = {k: jnp.asarray(g[k][()]) for k in _STATE_ARRAYS}
        for k in _V3_FIELDS:
            arrays[k] = V3(*arrays[k])
        params = {k: jnp.asarray(g["params"][k][()]) for k in g["params"]}
        pairs = None
        if "pair_list" in g:
            pairs = PairList(**{k: jnp.asarray(g["pair_list"][k][()]) for k in PairList._fields})
        elif "neighbour_list" in g:
            raise ValueError(f"{path}: the checkpoint holds a jax-md neighbour list (written before "
                             "2026-12-16); it cannot be resumed by this version — rerun from the start")
    return DemState(pairs=pairs, **arrays), params


def read_final_frame(path) -> dict:
    """The last frame's bodies of a run file (the packing a later scene starts from)."""
    with h5py.File(path, "r") as f:
        if "particles" not in f or f["particles/position"].shape[0] == 0:
            raise ValueError(f"{path} holds no particle frames")
        return {k: f["particles"][k][-1] for k in ("position", "orientation", "velocity", "angular_velocity")}
