"""Flow past one particle with prescribed kinematics: the drag/torque set-ups of the IBM validation
and of the seed's grid study (Figs. 6–8).

A box of ``width × width × length`` particle diameters (nondimensional: D = 1, U = 1, ρ_f = 1,
ν = U D / Re) with a uniform inlet at z = 0, a pressure outlet at z = length and ``lateral`` faces
(``periodic``, ``slip`` or ``wall``). The particle centre sits on the axis at ``upstream`` diameters
from the inlet, shifted by a sub-cell ``offset`` (in cells) so a vmapped batch of offsets samples
how the result depends on where the surface cuts the grid. Everything is one compiled step per
resolution; a batch of offsets is ``jax.vmap`` over the particle position.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from ibmdem_jax.coupling import Bodies, CoupledParams, CoupledStatic, init_coupled_state, make_coupled_step
from ibmdem_jax.fluid import FluidStatic, check_state, init_state, make_params
from ibmdem_jax.fluid.grid import Grid
from ibmdem_jax.ibm.geometry import Geometry
from ibmdem_jax.ibm.volume_fraction import FORCINGS, IbmStatic

LATERAL = ("periodic", "slip", "wall")


@dataclasses.dataclass(frozen=True)
class Channel:
    """Geometry of the single-particle flow (lengths in particle diameters)."""

    dp_over_dx: float
    reynolds: float
    shape: str = "sphere"  # sphere | cylinder (L = D)
    width: float = 6.0
    length: float = 12.0
    upstream: float = 4.0
    lateral: str = "periodic"
    inlet_velocity: float = 1.0  # 0 for a quiescent box (rotating-particle case)
    cfl: float = 0.4
    forcing: str = "kajishima"  # the IBM forcing (ibm.volume_fraction.FORCINGS)

    def __post_init__(self):
        if self.forcing not in FORCINGS:
            raise ValueError(f"ibm forcing {self.forcing!r}; allowed: {tuple(FORCINGS)}")
        if self.lateral not in LATERAL:
            raise ValueError(f"lateral boundary {self.lateral!r}; allowed: {LATERAL}")

    @property
    def h(self) -> float:
        return 1.0 / self.dp_over_dx

    def cells(self) -> tuple[int, int, int]:
        n = lambda L: int(round(L * self.dp_over_dx))
        return n(self.width), n(self.width), n(self.length)

    def build(self):
        """(CoupledStatic, CoupledParams) of this set-up."""
        shape = self.cells()
        grid = Grid(shape, (self.h,) * 3)
        lat = ("periodic", "periodic") if self.lateral == "periodic" else (self.lateral,) * 2
        axial = ("inlet", "outlet") if self.inlet_velocity != 0 else ("wall", "wall")
        fluid = FluidStatic(grid, (lat, lat, axial))
        geom = Geometry(self.shape, 1.0, 1.0 if self.shape == "cylinder" else 0.0)
        ibm = IbmStatic.for_fluid(fluid, geom, 1, **FORCINGS[self.forcing])
        fp = make_params(
            fluid, nu=1.0 / self.reynolds, rho=1.0, inlet_velocity=self.inlet_velocity, cfl=self.cfl, viscous_number=0.2
        )
        return CoupledStatic(fluid, ibm), CoupledParams(fp, None)

    def centre(self) -> np.ndarray:
        w = 0.5 * self.width
        return np.array([w, w, self.upstream])


def axis_orientation(axis: str) -> np.ndarray:
    """Quaternion putting the cylinder axis along the flow (``along``, z) or across it (``across``, x)."""
    if axis == "along":
        return np.array([1.0, 0.0, 0.0, 0.0])
    if axis == "across":
        return np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])  # body z -> lab x
    raise ValueError(f"axis {axis!r}; allowed: along, across")


def initial_states(
    channel: Channel,
    static: CoupledStatic,
    params: CoupledParams,
    offsets,
    orientation=None,
    angular_velocity=(0.0, 0.0, 0.0),
    u0=None,
):
    """A batch of coupled states (leading axis = offsets (B, 3), in cells) at t = 0, the gas at the
    uniform inlet velocity or at the face velocity ``u0`` (3, *shape) (e.g. a coarser grid's field)."""
    offsets = np.atleast_2d(np.asarray(offsets, float))
    dtype = jnp.zeros(()).dtype
    q = np.asarray(axis_orientation("along") if orientation is None else orientation, float)
    if u0 is None:
        u0 = np.zeros((3,) + static.fluid.grid.shape)
        u0[2] = channel.inlet_velocity
    u0 = np.asarray(u0)
    fluid0 = init_state(static.fluid, u0.astype(dtype))

    def one(off):
        pos = jnp.asarray(channel.centre()[None] + off[None] * channel.h, dtype)
        b = Bodies(
            pos,
            jnp.asarray(q[None], dtype),
            jnp.zeros((1, 3), dtype),
            jnp.asarray(np.asarray(angular_velocity, float)[None], dtype),
        )
        return init_coupled_state(static, params, fluid0, b)

    return jax.vmap(one)(jnp.asarray(offsets, dtype))


def fixed_bodies_batch(static: CoupledStatic, params: CoupledParams, fluid0, position, orientation):
    """A batch of one coupled state (leading axis 1) of particles held fixed at ``position`` (n, 3),
    ``orientation`` (n, 4) in the gas state ``fluid0``: the set-up of the frozen packings."""
    position = jnp.asarray(position, jnp.float32)
    zero = jnp.zeros_like(position)
    bodies = Bodies(position, jnp.asarray(orientation, jnp.float32), zero, zero)
    state = init_coupled_state(static, params, fluid0, bodies)
    return jax.tree_util.tree_map(lambda a: a[None], state)


def record_loads(state):
    """The default per-step record: (t, fluid force (3,), fluid torque (3,)) of particle 0."""
    return state.fluid.t, state.fluid_force[0], state.fluid_torque[0]


@functools.lru_cache(maxsize=16)
def _batched_chunk(static: CoupledStatic, length: int, record):
    step = make_coupled_step(static)

    def run(states, params):
        def body(s, _):
            s = step(s, params)
            return s, record(s)

        return jax.lax.scan(body, states, None, length=length)

    return jax.jit(jax.vmap(run, in_axes=(0, None)))


def run_batch(
    static: CoupledStatic, params: CoupledParams, states, t_end: float, record=record_loads, chunk: int = 200
):
    """Advance a batch (leading axis) of coupled states to ``t_end`` in jitted chunks of ``chunk``
    steps, checking the gas error flags between chunks. ``record(state)`` (a module-level function,
    so the compiled chunk is cached) gives per-step values; returns (states, list of arrays (B, n,
    ...) one per recorded value (n = 0 if already at t_end), wall seconds)."""
    run = _batched_chunk(static, chunk, record)
    parts = []
    t0 = time.perf_counter()
    while float(jnp.min(states.fluid.t)) < t_end:
        states, rec = run(states, params)
        check_state(states.fluid)
        parts.append([np.asarray(r) for r in rec])
    wall = time.perf_counter() - t0
    if not parts:
        shapes = jax.eval_shape(jax.vmap(record), states)
        return states, [np.zeros((sh.shape[0], 0) + sh.shape[1:]) for sh in shapes], wall
    return states, [np.concatenate(col, 1) for col in zip(*parts)], wall


def run_history(static: CoupledStatic, params: CoupledParams, states, t_end: float, chunk: int = 200):
    """Advance a batch to ``t_end``; returns (states, t (B, n), force (B, n, 3), torque (B, n, 3),
    wall seconds, steps). Errors (CFL, non-finite) raise between chunks."""
    states, (t, f, q), wall = run_batch(static, params, states, t_end, chunk=chunk)
    return states, t, f, q, wall, t.shape[1]


def drag_coefficient(force_z, area: float, velocity: float = 1.0) -> np.ndarray:
    """Seed eq. 16: C_D = 2 F_d / (ρ_f u_s² A) (ρ_f = 1)."""
    return 2.0 * np.asarray(force_z) / (velocity**2 * area)


def projected_area(shape: str, axis: str = "along") -> float:
    """Area normal to the flow of a unit-diameter sphere or L = D cylinder."""
    if shape == "sphere":
        return np.pi / 4
    return np.pi / 4 if axis == "along" else 1.0


def mean_drag(
    channel: Channel, offsets=((0.0, 0.0, 0.0),), t_end: float = 12.0, axis: str = "along", window: float = 0.3
):
    """C_D (mean over the last ``window`` fraction of the run) per offset, plus run info."""
    static, params = channel.build()
    states = initial_states(channel, static, params, offsets, axis_orientation(axis))
    _, t, f, _, wall, steps = run_history(static, params, states, t_end)
    m = t[0] >= (1.0 - window) * t[0, -1]
    cd = drag_coefficient(f[:, m, 2].mean(1), projected_area(channel.shape, axis))
    return cd, {
        "wall_s": wall,
        "steps": int(steps),
        "cells": int(np.prod(channel.cells())),
        "t": t[0],
        "cd_history": drag_coefficient(f[:, :, 2], projected_area(channel.shape, axis)),
    }
