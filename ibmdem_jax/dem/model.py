"""The DEM model: static config, params, state, and the pure step ``step(state, params) -> state``.

One step (Δt from ``params.dt``) is kick–drift–kick (see :mod:`rigid_body`): half kick with the
loads of the previous step, drift (translation, DLM free rotation), neighbour update with history
remap, contact loads at the new pose with the half-step velocities, half kick. Loads are
gravity + contacts (+ optional external loads, the hook for the fluid coupling).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from .. import errors
from .._types import Array, Float, Int
from . import quaternion as quat
from . import rigid_body
from .contact import ContactCoefficients, damping_ratio, safe_norm, spring_dashpot
from .neighbours import (all_pairs, body_pair_segments, clip_into_box, did_rebuild,
                         make_neighbour_fn, remap_history)
from .shapes import Shape
from .walls import Wall, wall_arrays, wall_overlap

PAIR_MODES = ("neighbour_list", "all")


@dataclasses.dataclass(frozen=True)
class DemStatic:
    """Everything that fixes array shapes or code paths (hashable; a change recompiles)."""
    shape: Shape
    n_bodies: int
    domain: tuple                 # (L_x, L_y, L_z), m; box [0, L]
    walls: tuple                  # of Wall
    pair_mode: str = "neighbour_list"
    skin: float = 0.0             # neighbour-list skin, m (0 → half the smallest sphere radius)
    capacity_multiplier: float = 1.5
    clip_tension: bool = False
    shared_damping: bool = True
    max_overlap_fraction: float = 0.5   # overlap / smaller sphere radius that flags an error

    def __post_init__(self):
        if self.pair_mode not in PAIR_MODES:
            raise ValueError(f"pair_mode must be one of {PAIR_MODES}, got {self.pair_mode!r}")
        if self.n_spheres >= 65536:
            raise ValueError("more than 65535 contact spheres are not supported (pair keys are uint32)")

    @property
    def n_spheres(self) -> int:
        return self.n_bodies * self.shape.n_spheres

    @property
    def skin_length(self) -> float:
        return self.skin if self.skin > 0 else 0.5 * self.shape.min_sphere_radius


class DemParams(NamedTuple):
    """Array leaves a user may sweep (vmap) or differentiate (grad)."""
    dt: Float[Array, ""]
    density: Float[Array, ""]
    k_n: Float[Array, ""]
    k_t: Float[Array, ""]
    restitution: Float[Array, ""]
    friction_pp: Float[Array, ""]
    friction_pw: Float[Array, ""]
    gravity: Float[Array, "3"]


def make_params(dt, density=900.0, k_n=810.0, k_t=260.0, restitution=0.59, friction_pp=0.64,
                friction_pw=0.34, gravity=(0.0, 0.0, -9.81)) -> DemParams:
    f = lambda v: jnp.asarray(v, jnp.float32)
    return DemParams(f(dt), f(density), f(k_n), f(k_t), f(restitution), f(friction_pp),
                     f(friction_pw), f(gravity))


class DemState(NamedTuple):
    position: Float[Array, "n 3"]
    orientation: Float[Array, "n 4"]
    velocity: Float[Array, "n 3"]
    angular_velocity: Float[Array, "n 3"]    # lab frame
    force: Float[Array, "n 3"]               # total load at the current pose (for the next kick)
    torque: Float[Array, "n 3"]
    contact_force: Float[Array, "n 3"]
    pair_idx: Int[Array, "2 p"]              # sphere pairs (padding = n_spheres)
    pair_shear: Float[Array, "p 3"]          # tangential spring per pair slot
    pair_segment: Int[Array, "p"]            # body-pair id per slot
    wall_shear: Float[Array, "n s w 3"]
    nbrs: Any                                # jax_md NeighborList or None
    time: Float[Array, ""]
    step: Int[Array, ""]
    error: Int[Array, ""]


def collision_time(params: DemParams, static: DemStatic, n_contacts: int = 1, wall: bool = False):
    """Duration of a linear spring–dashpot collision of two equal bodies (or body on a wall) with
    ``n_contacts`` sphere pairs in parallel (shared damping keeps the damping ratio at γ)."""
    m = float(params.density) * static.shape.volume
    m_eff = m if wall else m / 2.0
    gamma = float(damping_ratio(params.restitution))
    if not static.shared_damping:
        gamma = min(gamma * math.sqrt(n_contacts), 0.999)
    w0 = math.sqrt(n_contacts * float(params.k_n) / m_eff)
    return math.pi / (w0 * math.sqrt(1.0 - gamma * gamma))


def critical_time_step(params: DemParams, static: DemStatic, steps_per_collision: float = 20.0):
    """Automatic Δt: the stiffest collision (all ``n_parallel`` spheres, particle–particle) resolved
    by ``steps_per_collision`` steps."""
    n = static.shape.n_parallel
    tc = collision_time(params, static, n_contacts=n, wall=static.n_bodies < 2)
    return tc / steps_per_collision, tc


def _mass_props(static: DemStatic, params: DemParams):
    m = params.density * static.shape.volume
    inertia = m * jnp.asarray(static.shape.inertia_per_mass(), jnp.float32)
    return m, inertia


def _sphere_frame(static: DemStatic, position, orientation):
    """World centres (N·S, 3) and arms from the body centre (N·S, 3) of the contact spheres."""
    off = jnp.asarray(np.asarray(static.shape.offsets), jnp.float32)
    R = quat.to_matrix(orientation)
    arms = jnp.einsum("nij,sj->nsi", R, off)
    xs = position[:, None, :] + arms
    return xs.reshape(-1, 3), arms.reshape(-1, 3)


def _loads(static: DemStatic, params: DemParams, position, orientation, velocity, omega,
           pair_idx, pair_shear, pair_segment, wall_shear, error, velocity_mid=None, omega_mid=None):
    """Contact forces/torques per body and the updated histories.

    ``velocity``/``omega`` are the body velocities at the force's time level (dashpots);
    ``velocity_mid``/``omega_mid`` the mid-step ones that increment the tangential springs
    (default: the same).
    """
    if velocity_mid is None:
        velocity_mid, omega_mid = velocity, omega
    S, N = static.shape.n_spheres, static.n_bodies
    NS = N * S
    radii = jnp.tile(jnp.asarray(static.shape.radii, jnp.float32), N)
    m, _ = _mass_props(static, params)
    dt = params.dt
    gamma = damping_ratio(params.restitution)
    xs, arms = _sphere_frame(static, position, orientation)

    # ---- sphere–sphere
    i, j = pair_idx[0], pair_idx[1]
    valid = i < NS
    ic, jc = jnp.minimum(i, NS - 1), jnp.minimum(j, NS - 1)
    bi, bj = ic // S, jc // S
    d = xs[jc] - xs[ic]
    dist = safe_norm(d)
    normal = d / jnp.where(dist > 0, dist, 1.0)[:, None]
    ri, rj = radii[ic], radii[jc]
    overlap = ri + rj - dist
    active = valid & (overlap > 0)
    contact_point = xs[ic] + normal * (ri - 0.5 * overlap)[:, None]
    lever_i = contact_point - position[bi]
    lever_j = contact_point - position[bj]
    def contact_velocity(v, w):
        return (v[bi] + jnp.cross(w[bi], lever_i)) - (v[bj] + jnp.cross(w[bj], lever_j))
    v_rel = contact_velocity(velocity, omega)
    v_mid = contact_velocity(velocity_mid, omega_mid)
    if static.shared_damping:
        counts = jnp.zeros(pair_segment.shape, jnp.float32).at[pair_segment].add(active.astype(jnp.float32))
        n_share = counts[pair_segment]
    else:
        n_share = jnp.ones_like(overlap)
    coef = ContactCoefficients(params.k_n, params.k_t, gamma, params.friction_pp)
    m_eff = jnp.full_like(overlap, 0.5 * m)
    f_pair, pair_shear = spring_dashpot(overlap, normal, v_rel, v_mid, pair_shear, m_eff, n_share,
                                        active, coef, dt, static.clip_tension)
    seg_i = jnp.where(valid, bi, N)
    seg_j = jnp.where(valid, bj, N)
    force = jnp.zeros((N + 1, 3), jnp.float32).at[seg_i].add(f_pair).at[seg_j].add(-f_pair)
    torque = (jnp.zeros((N + 1, 3), jnp.float32).at[seg_i].add(jnp.cross(lever_i, f_pair))
              .at[seg_j].add(-jnp.cross(lever_j, f_pair)))
    force, torque = force[:N], torque[:N]
    deepest = jnp.max(jnp.where(active, overlap / jnp.minimum(ri, rj), 0.0), initial=0.0)

    # ---- sphere–wall
    if static.walls:
        W = len(static.walls)
        points, normals = wall_arrays(static.walls)
        ov = wall_overlap(xs, radii, points, normals)                # (NS, W)
        act = ov > 0
        n_c = -normals[None, :, :] * jnp.ones((NS, 1, 1))            # sphere → wall
        lever = arms[:, None, :] + n_c * (radii[:, None] - 0.5 * ov)[..., None]
        def sphere_velocity(v, w):
            vb = jnp.repeat(v, S, axis=0)[:, None, :]
            wb = jnp.repeat(w, S, axis=0)[:, None, :]
            return vb + jnp.cross(wb, lever)
        v_sph = sphere_velocity(velocity, omega)
        v_sph_mid = sphere_velocity(velocity_mid, omega_mid)
        if static.shared_damping:
            n_share = jnp.sum(act.reshape(N, S, W), axis=1, keepdims=True) * jnp.ones((1, S, 1))
            n_share = n_share.reshape(NS, W).astype(jnp.float32)
        else:
            n_share = jnp.ones_like(ov)
        coef_w = ContactCoefficients(params.k_n, params.k_t, gamma, params.friction_pw)
        f_w, ws = spring_dashpot(ov.reshape(-1), n_c.reshape(-1, 3), v_sph.reshape(-1, 3),
                                 v_sph_mid.reshape(-1, 3), wall_shear.reshape(-1, 3), jnp.full((NS * W,), m), n_share.reshape(-1),
                                 act.reshape(-1), coef_w, dt, static.clip_tension)
        f_w = f_w.reshape(NS, W, 3)
        wall_shear = ws.reshape(wall_shear.shape)
        force = force + jnp.sum(f_w.reshape(N, S * W, 3), axis=1)
        torque = torque + jnp.sum(jnp.cross(lever, f_w).reshape(N, S * W, 3), axis=1)
        deepest = jnp.maximum(deepest, jnp.max(jnp.where(act, ov / radii[:, None], 0.0), initial=0.0))

    error = errors.raise_flag(error, deepest > static.max_overlap_fraction, errors.Flag.OVERLAP_TOO_DEEP)
    return force, torque, pair_shear, wall_shear, error


def _pairs_update(static: DemStatic, state: DemState, neighbour_fn, xs):
    """Update the neighbour list; on a rebuild move the histories to the new slots."""
    if static.pair_mode == "all":
        return state.nbrs, state.pair_idx, state.pair_shear, state.pair_segment, state.error
    box = static.domain
    nbrs = state.nbrs.update(clip_into_box(xs, box))
    rebuilt = did_rebuild(state.nbrs, nbrs)

    def remap(_):
        shear = remap_history(state.pair_idx, state.pair_shear, nbrs.idx, static.n_spheres)
        seg = body_pair_segments(nbrs.idx, static.n_spheres, static.shape.n_spheres, static.n_bodies)
        return shear, seg

    shear, seg = jax.lax.cond(rebuilt, remap, lambda _: (state.pair_shear, state.pair_segment), None)
    error = errors.raise_flag(state.error, nbrs.did_buffer_overflow, errors.Flag.NEIGHBOUR_OVERFLOW)
    return nbrs, nbrs.idx, shear, seg, error


def make_dem_step(static: DemStatic):
    """Build ``step(state, params, ext_force=None, ext_torque=None) -> state`` (pure, jittable).

    ``ext_force``/``ext_torque`` (N, 3) are held constant over the step (the fluid coupling hook).
    """
    neighbour_fn = _neighbour_fn(static)

    def step(state: DemState, params: DemParams, ext_force=None, ext_torque=None) -> DemState:
        m, inertia = _mass_props(static, params)
        inertia_b = jnp.broadcast_to(inertia, state.angular_velocity.shape)
        dt = params.dt
        with jax.named_scope("dem_kick_drift"):
            v = state.velocity + 0.5 * dt * state.force / m
            L = rigid_body.angular_momentum_lab(state.orientation, state.angular_velocity, inertia_b)
            L = L + 0.5 * dt * state.torque
            x = state.position + dt * v
            R = quat.to_matrix(state.orientation)
            L_body = jnp.einsum("nji,nj->ni", R, L)
            q, L_body = rigid_body.free_rotation(state.orientation, L_body, inertia_b, dt)
            R = quat.to_matrix(q)
            omega = jnp.einsum("nij,nj->ni", R, L_body / inertia_b)
        with jax.named_scope("dem_neighbours"):
            xs, _ = _sphere_frame(static, x, q)
            nbrs, idx, shear, seg, error = _pairs_update(static, state, neighbour_fn, xs)
        with jax.named_scope("dem_contact"):
            # dashpots see the end-of-step velocity predicted with the previous loads; the
            # springs are incremented with the mid-step velocity (both second order)
            v_pred = v + 0.5 * dt * state.force / m
            L_pred = jnp.einsum("nij,nj->ni", R, L_body * inertia_b) + 0.5 * dt * state.torque
            omega_pred = rigid_body.omega_from_momentum(q, L_pred, inertia_b)
            fc, tc, shear, wall_shear, error = _loads(static, params, x, q, v_pred, omega_pred, idx,
                                                      shear, seg, state.wall_shear, error, v, omega)
        force = fc + m * params.gravity
        torque = tc
        if ext_force is not None:
            force = force + ext_force
        if ext_torque is not None:
            torque = torque + ext_torque
        with jax.named_scope("dem_kick"):
            v = v + 0.5 * dt * force / m
            L = jnp.einsum("nij,nj->ni", R, L_body * inertia_b) + 0.5 * dt * torque
            omega = rigid_body.omega_from_momentum(q, L, inertia_b)
        finite = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(v)) & jnp.all(jnp.isfinite(omega))
        error = errors.raise_flag(error, ~finite, errors.Flag.NON_FINITE)
        lo = jnp.zeros(3) - static.shape.bounding_radius
        hi = jnp.asarray(static.domain) + static.shape.bounding_radius
        outside = jnp.any((x < lo) | (x > hi))
        error = errors.raise_flag(error, outside, errors.Flag.LEFT_DOMAIN)
        return DemState(x, q, v, omega, force, torque, fc, idx, shear, seg, wall_shear, nbrs,
                        state.time + dt, state.step + 1, error)

    return step


def _neighbour_fn(static: DemStatic):
    if static.pair_mode == "all":
        return None
    contact = 2.0 * static.shape.max_sphere_radius
    return make_neighbour_fn(static.domain, contact, static.skin_length, static.shape.n_spheres,
                             static.capacity_multiplier)


def init_state(static: DemStatic, params: DemParams, position, orientation=None, velocity=None,
               angular_velocity=None, extra_capacity: int = 0) -> DemState:
    """State at t = 0 with the loads of the initial pose evaluated (host side, not jitted)."""
    N, S = static.n_bodies, static.shape.n_spheres
    f = lambda a, shape: (jnp.zeros(shape, jnp.float32) if a is None else jnp.asarray(a, jnp.float32).reshape(shape))
    position = f(position, (N, 3))
    orientation = (jnp.tile(jnp.array([1.0, 0, 0, 0], jnp.float32), (N, 1)) if orientation is None
                   else quat.normalize(jnp.asarray(orientation, jnp.float32).reshape(N, 4)))
    velocity, omega = f(velocity, (N, 3)), f(angular_velocity, (N, 3))
    xs, _ = _sphere_frame(static, position, orientation)
    if static.pair_mode == "all":
        idx = jnp.asarray(all_pairs(N, S)) if N > 1 else jnp.full((2, 1), N * S, jnp.int32)
        nbrs = None
    else:
        nbrs = _neighbour_fn(static).allocate(clip_into_box(xs, static.domain), extra_capacity=extra_capacity)
        idx = nbrs.idx
    seg = body_pair_segments(idx, static.n_spheres, S, N)
    W = len(static.walls)
    state = DemState(position, orientation, velocity, omega, jnp.zeros((N, 3)), jnp.zeros((N, 3)),
                     jnp.zeros((N, 3)), idx, jnp.zeros((idx.shape[1], 3)), seg,
                     jnp.zeros((N, S, W, 3)), nbrs, jnp.float32(0.0), jnp.int32(0), jnp.int32(0))
    return refresh_loads(static, params, state)


def refresh_loads(static: DemStatic, params: DemParams, state: DemState) -> DemState:
    """Recompute ``force``/``torque`` at the current pose without advancing (zero-length step
    semantics: histories unchanged)."""
    m, _ = _mass_props(static, params)
    p0 = params._replace(dt=jnp.float32(0.0))
    fc, tc, _, _, err = _loads(static, p0, state.position, state.orientation, state.velocity,
                               state.angular_velocity, state.pair_idx, state.pair_shear,
                               state.pair_segment, state.wall_shear, state.error)
    return state._replace(force=fc + m * params.gravity, torque=tc, contact_force=fc, error=err)


def reallocate(static: DemStatic, state: DemState, extra_capacity: int) -> DemState:
    """Host side: a larger neighbour list for the current pose, histories carried over."""
    xs, _ = _sphere_frame(static, state.position, state.orientation)
    nbrs = _neighbour_fn(static).allocate(clip_into_box(xs, static.domain), extra_capacity=extra_capacity)
    shear = remap_history(state.pair_idx, state.pair_shear, nbrs.idx, static.n_spheres)
    seg = body_pair_segments(nbrs.idx, static.n_spheres, static.shape.n_spheres, static.n_bodies)
    return state._replace(nbrs=nbrs, pair_idx=nbrs.idx, pair_shear=shear, pair_segment=seg,
                          error=state.error & ~jnp.int32(int(errors.Flag.NEIGHBOUR_OVERFLOW)))


def energies(static: DemStatic, params: DemParams, state: DemState) -> dict:
    """Kinetic (translational, rotational), gravitational potential and elastic spring energy."""
    m, inertia = _mass_props(static, params)
    tr, rot = rigid_body.kinetic_energy(m, jnp.broadcast_to(inertia, state.position.shape),
                                        state.orientation, state.velocity, state.angular_velocity)
    pot = -jnp.sum(m * state.position @ params.gravity)
    S, N = static.shape.n_spheres, static.n_bodies
    NS = N * S
    xs, _ = _sphere_frame(static, state.position, state.orientation)
    radii = jnp.tile(jnp.asarray(static.shape.radii, jnp.float32), N)
    i, j = state.pair_idx
    valid = i < NS
    ic, jc = jnp.minimum(i, NS - 1), jnp.minimum(j, NS - 1)
    ov = jnp.where(valid, radii[ic] + radii[jc] - safe_norm(xs[jc] - xs[ic]), 0.0)
    elastic = 0.5 * params.k_n * jnp.sum(jnp.maximum(ov, 0.0) ** 2)
    elastic = elastic + 0.5 * params.k_t * jnp.sum(state.pair_shear ** 2)
    if static.walls:
        points, normals = wall_arrays(static.walls)
        wov = wall_overlap(xs, radii, points, normals)
        elastic = elastic + 0.5 * params.k_n * jnp.sum(jnp.maximum(wov, 0.0) ** 2)
        elastic = elastic + 0.5 * params.k_t * jnp.sum(state.wall_shear ** 2)
    return {"kinetic_translational": jnp.sum(tr), "kinetic_rotational": jnp.sum(rot),
            "potential_gravity": pot, "elastic": elastic}
