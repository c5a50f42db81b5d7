"""The DEM model: static config, params, state, and the pure step ``step(state, params) -> state``.

One step (Δt from ``params.dt``) is kick–drift–kick (see :mod:`rigid_body`): half kick with the
loads of the previous step, drift (translation, DLM free rotation), neighbour update with history
remap, contact loads at the new pose with the half-step velocities, half kick. Loads are
gravity + contacts (+ optional external loads, the hook for the fluid coupling).

Over 500 lines on purpose: the DEM's containers, its contact loads, list updates and step share
private helpers (the sphere frame, mass properties) that the native kernels mirror one-to-one.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple, cast

import jax
import jax.numpy as jnp
import numpy as np

from .. import errors
from .._xla import materialize
from .._types import Array, Float, Int
from . import quaternion as quat
from . import rigid_body
from .contact import ContactCoefficients, damping_ratio, spring_dashpot
from .vec3 import V3
from .neighbours import (
    REBUILD_FRACTION,
    PairList,
    all_pairs,
    all_sphere_walls,
    batch_any,
    body_pair_segments,
    body_wall_segments,
    CELL_LIST_FROM,
    build_lists,
    cell_grid,
    capacities_for,
    pair_keys,
    remap_sorted,
    wall_keys,
)
from .shapes import Shape


def FLOAT():
    """The default float dtype: float32, or float64 inside ``jax.enable_x64(True)``."""
    return jax.dtypes.canonicalize_dtype(np.float64).type


PAIR_MODES = ("neighbour_list", "all")
KERNELS = ("auto", "native", "reference")


@dataclasses.dataclass(frozen=True)
class DemStatic:
    """Everything that fixes array shapes or code paths (hashable; a change recompiles)."""

    shape: Shape
    n_bodies: int
    domain: tuple  # (L_x, L_y, L_z), m; box [0, L]
    walls: tuple  # of Wall
    pair_mode: str = "neighbour_list"
    skin: float = 0.0  # Verlet-list skin, m (0 → half the smallest sphere radius)
    capacity_multiplier: float = 1.5
    clip_tension: bool = False
    shared_damping: bool = True
    max_overlap_fraction: float = 1.0  # overlap / smaller sphere radius that flags an error
    period: tuple = (0.0, 0.0, 0.0)  # per axis: the period L_a of a periodic axis, 0 if not periodic
    fixed: bool = False  # prescribed kinematics: bodies keep pose and (v, ω); no contacts
    kernels: str = "auto"  # contact loads: "native" (C++ custom call on CPU), "reference" (pure
    # JAX), "auto" (native when built); a GPU always runs the reference

    def __post_init__(self):
        if self.pair_mode not in PAIR_MODES:
            raise ValueError(f"pair_mode must be one of {PAIR_MODES}, got {self.pair_mode!r}")
        if self.kernels not in KERNELS:
            raise ValueError(f"kernels must be one of {KERNELS}, got {self.kernels!r}")
        period = tuple(float(p) for p in self.period)
        object.__setattr__(self, "period", period)
        if len(period) != 3 or any(p < 0 for p in period):
            raise ValueError(f"period must be 3 lengths >= 0 (0: not periodic), got {self.period}")
        for w in self.walls:
            a = next(k for k in range(3) if w.normal[k])
            if period[a] > 0:
                raise ValueError(f"wall {w.name} lies on the periodic axis {'xyz'[a]}")
        S = self.shape.n_spheres
        if self.n_bodies * S * S >= 2**32 - 1 or self.n_bodies * S >= 2**31 - 1:
            raise ValueError(
                f"{self.n_bodies} bodies of {S} spheres: N·S² must stay below 2³² (pair keys are "
                "two uint32 words: body, then (body·S + sphere)·S + sphere)"
            )

    @property
    def n_spheres(self) -> int:
        return self.n_bodies * self.shape.n_spheres

    @property
    def periodic(self) -> bool:
        return any(p > 0 for p in self.period)

    @property
    def native(self) -> bool:
        """Whether the contact loads run on the native CPU kernel (``kernels``; "auto": when it is built)."""
        from .. import native

        return native.chosen(self.kernels)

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


def make_params(
    dt,
    density=900.0,
    k_n=810.0,
    k_t=260.0,
    restitution=0.59,
    friction_pp=0.64,
    friction_pw=0.34,
    gravity=(0.0, 0.0, -9.81),
) -> DemParams:
    f = lambda v: jnp.asarray(v, FLOAT())
    return DemParams(f(dt), f(density), f(k_n), f(k_t), f(restitution), f(friction_pp), f(friction_pw), f(gravity))


class DemState(NamedTuple):
    position: Float[Array, "n 3"]
    orientation: Float[Array, "n 4"]
    velocity: Float[Array, "n 3"]
    angular_velocity: Float[Array, "n 3"]  # lab frame
    force: Float[Array, "n 3"]  # total load at the current pose (for the next kick)
    torque: Float[Array, "n 3"]
    contact_force: Float[Array, "n 3"]
    pair_idx: Int[Array, "2 p"]  # sphere pairs (padding = n_spheres)
    pair_shear: V3  # tangential spring per pair slot, components (p,)
    pair_segment: Int[Array, "p"]  # body-pair id per slot
    wall_idx: Int[Array, "2 c"]  # (sphere, wall) candidates (padding sphere = n_spheres)
    wall_shear: V3  # tangential spring per candidate slot, components (c,)
    wall_segment: Int[Array, "c"]  # body–wall id per slot
    pairs: Any  # neighbours.PairList (Verlet bookkeeping) or None (all pairs)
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


MIN_STEPS_STIFFEST = 8.0


def critical_time_step(params: DemParams, static: DemStatic, steps_per_collision: float = 20.0):
    """Automatic Δt and the stiffest collision time.

    Δt = min(t_c,1 / steps_per_collision, t_c,n / 8): a single sphere-pair collision (DESIGN's
    t_collision: 2.1 ms for the seed's cylinders) gets ``steps_per_collision`` steps, and the rare
    stiffest one — all ``n_parallel`` spheres of a flat face in contact, n springs in parallel,
    √n shorter — still gets at least 8 (Verlet is stable to ω₀Δt < 2, i.e. ≈ 1.6 steps; 8 keeps its
    restitution within a few %). A user's fixed Δt above t_c,n / 8 is refused.
    """
    wall = static.n_bodies < 2
    tc1 = collision_time(params, static, n_contacts=1, wall=wall)
    tcn = collision_time(params, static, n_contacts=static.shape.n_parallel, wall=wall)
    return min(tc1 / steps_per_collision, tcn / MIN_STEPS_STIFFEST), tcn


def _mass_props(static: DemStatic, params: DemParams):
    m = params.density * static.shape.volume
    inertia = m * jnp.asarray(static.shape.inertia_per_mass(), FLOAT())
    return m, inertia


def _sphere_frame(static: DemStatic, position, orientation):
    """World centres and arms (from the body centre) of the contact spheres as :class:`V3` of
    (N·S,) components; sphere k belongs to body k // S."""
    off = jnp.asarray(np.asarray(static.shape.offsets), FLOAT())
    R = quat.to_matrix(orientation)
    # arm_k[n, s] = Σ_j R[n, k, j] off[s, j], written out (a batched tiny einsum is a slow kernel on CPU)
    arms = V3(
        *(cast(Array, sum(R[:, k, j][:, None] * off[None, :, j] for j in range(3))).reshape(-1) for k in range(3))
    )
    n, S = static.n_bodies, static.shape.n_spheres
    centre = V3.of(position, axis=1).map(lambda c: jnp.broadcast_to(c[:, None], (n, S)).reshape(-1))
    return centre + arms, arms


def _sharing(static: DemStatic, segment, active):
    """Per slot: how many active slots of the same body pair (or body–wall pair) share its damping
    (``shared_damping``), else 1."""
    if not static.shared_damping:
        return jnp.ones(segment.shape, FLOAT())
    counts = jnp.zeros(segment.shape, FLOAT()).at[segment].add(active.astype(FLOAT()))
    return counts[segment]


def _loads(
    static: DemStatic,
    params: DemParams,
    position,
    orientation,
    velocity,
    omega,
    pair_idx,
    pair_shear,
    pair_segment,
    wall_idx,
    wall_shear,
    wall_segment,
    error,
    velocity_mid=None,
    omega_mid=None,
    frame=None,
):
    """Contact forces/torques per body (N, 3) and the updated histories.

    ``velocity``/``omega`` are the body velocities at the force's time level (dashpots);
    ``velocity_mid``/``omega_mid`` the mid-step ones that increment the tangential springs
    (default: the same). ``frame`` is the (centres, arms) of :func:`_sphere_frame` when the caller
    already has them. Histories are :class:`V3` of 1-D arrays: per pair slot, and per wall
    per sphere.
    """
    if velocity_mid is None:
        velocity_mid, omega_mid = velocity, omega
    S, N = static.shape.n_spheres, static.n_bodies
    NS = N * S
    uniform = len(set(static.shape.radii)) == 1
    r_tmpl = jnp.asarray(static.shape.radii, FLOAT())
    radii = jnp.tile(r_tmpl, N)
    m, _ = _mass_props(static, params)
    dt = params.dt
    gamma = damping_ratio(params.restitution)
    xs, arms = frame if frame is not None else _sphere_frame(static, position, orientation)
    X = V3.of(position, axis=1)
    v, w = V3.of(velocity, axis=1), V3.of(omega, axis=1)
    vm, wm = V3.of(velocity_mid, axis=1), V3.of(omega_mid, axis=1)

    # ---- sphere–sphere
    i, j = pair_idx[0], pair_idx[1]
    valid = i < NS
    ic, jc = jnp.minimum(i, NS - 1), jnp.minimum(j, NS - 1)
    bi, bj = ic // S, jc // S
    x_i = xs.take(ic)
    d = xs.take(jc) - x_i
    if static.periodic:
        d = d.wrap(static.period)
    dist = d.norm()
    normal = d / jnp.where(dist > 0, dist, 1.0)
    if uniform:  # a constant: no per-element modulo in the fused kernels
        ri = rj = static.shape.radii[0]
    else:
        ri, rj = radii[ic], radii[jc]
    overlap = ri + rj - dist
    active = valid & (overlap > 0)
    if static.periodic:  # levers from the sphere arms: no body-centre separation across a period
        lever_i = arms.take(ic) + normal * (ri - 0.5 * overlap)
        lever_j = arms.take(jc) - normal * (rj - 0.5 * overlap)
    else:
        contact_point = x_i + normal * (ri - 0.5 * overlap)
        lever_i = contact_point - X.take(bi)
        lever_j = contact_point - X.take(bj)

    def contact_velocity(v, w):
        return (v.take(bi) + w.take(bi).cross(lever_i)) - (v.take(bj) + w.take(bj).cross(lever_j))

    n_share = _sharing(static, pair_segment, active)
    coef = ContactCoefficients(params.k_n, params.k_t, gamma, params.friction_pp)
    f_pair, pair_shear = spring_dashpot(
        overlap,
        normal,
        contact_velocity(v, w),
        contact_velocity(vm, wm),
        pair_shear,
        0.5 * m,
        n_share,
        valid,
        coef,
        dt,
        static.clip_tension,
    )
    seg_i, seg_j = jnp.where(valid, bi, N), jnp.where(valid, bj, N)
    t_i, t_j = lever_i.cross(f_pair), lever_j.cross(f_pair)
    # the per-pair loads computed once into buffers: otherwise XLA fuses the whole contact law into
    # each scatter-add below, once per force and torque component (_xla.materialize)
    token = jnp.maximum(i[0], 0)
    f_pair, t_i, t_j, pair_shear = materialize((f_pair, t_i, t_j, pair_shear), token)

    # every load reaches the bodies through 1-D scatter-adds (XLA keeps them separate kernels;
    # reductions fused into a final stack would run as slow scalar code on CPU)
    f_parts = [(seg_i, f_pair), (seg_j, -f_pair)]
    t_parts = [(seg_i, t_i), (seg_j, -t_j)]
    deepest = jnp.max(jnp.where(active, overlap / jnp.minimum(ri, rj), 0.0), initial=0.0)

    # ---- sphere–wall: the candidate (sphere, wall) slots, same kernel as the pairs
    if static.walls:
        sw, wi = wall_idx[0], wall_idx[1]
        valid_w = sw < NS
        swc = jnp.minimum(sw, NS - 1)
        bw = swc // S
        points = jnp.asarray(np.asarray([wl.point for wl in static.walls]), FLOAT())
        normals = jnp.asarray(np.asarray([wl.normal for wl in static.walls]), FLOAT())
        P_w, N_w = V3.of(points[wi], axis=1), V3.of(normals[wi], axis=1)
        r_w = static.shape.radii[0] if uniform else radii[swc]
        x_s = xs.take(swc)
        ov = r_w - (x_s - P_w).dot(N_w)
        act = valid_w & (ov > 0)
        n_c = -N_w  # sphere → wall
        lever = arms.take(swc) + n_c * (r_w - 0.5 * ov)
        n_share_w = _sharing(static, wall_segment, act)
        coef_w = ContactCoefficients(params.k_n, params.k_t, gamma, params.friction_pw)
        f_w, wall_shear = spring_dashpot(
            ov,
            n_c,
            v.take(bw) + w.take(bw).cross(lever),
            vm.take(bw) + wm.take(bw).cross(lever),
            wall_shear,
            m,
            n_share_w,
            valid_w,
            coef_w,
            dt,
            static.clip_tension,
        )
        seg_w = jnp.where(valid_w, bw, N)
        f_w, t_w, wall_shear = materialize((f_w, lever.cross(f_w), wall_shear), token)
        f_parts.append((seg_w, f_w))
        t_parts.append((seg_w, t_w))
        deepest = jnp.maximum(deepest, jnp.max(jnp.where(act, ov / r_w, 0.0), initial=0.0))

    error = errors.raise_flag(error, deepest > static.max_overlap_fraction, errors.Flag.OVERLAP_TOO_DEEP)

    def accumulate(parts):
        out = []
        for c in range(3):
            acc = jnp.zeros((N + 1,), FLOAT())
            for index, vec in parts:
                acc = acc.at[index].add(vec[c])
            out.append(acc[:N])
        return jnp.stack(out, axis=1)

    return accumulate(f_parts), accumulate(t_parts), pair_shear, wall_shear, error


def contact_loads(static: DemStatic, params: DemParams, *args, frame=None, **kw):
    """:func:`_loads` on the path ``static.kernels`` selects: the native custom call on CPU
    (:mod:`native_kernels`, the same function), the pure-JAX reference on other platforms."""
    ref = lambda: _loads(static, params, *args, frame=frame, **kw)  # type: ignore[misc]  # args stop before frame
    if not static.native:
        return ref()
    from . import native_kernels

    return jax.lax.platform_dependent(cpu=lambda: native_kernels.loads(static, params, *args, **kw), default=ref)


def pairs_update(static: DemStatic, state: DemState, position, orientation, frame=None):
    """:func:`_pairs_update` for the pose (``position``, ``orientation``; ``frame`` its
    :func:`_sphere_frame` if the caller has it) on the path ``static.kernels`` selects."""

    def ref():
        xs = (frame if frame is not None else _sphere_frame(static, position, orientation))[0]
        return _pairs_update(static, state, position, xs)

    if not static.native or static.pair_mode == "all":
        return ref()
    from . import native_kernels

    return jax.lax.platform_dependent(
        cpu=lambda: native_kernels.pairs_update(static, state, position, orientation), default=ref
    )


def _build(static: DemStatic, position, xs, capacities):
    return build_lists(
        position,
        xs,
        static.shape.radii,
        static.shape.bounding_radius,
        static.skin_length,
        static.walls,
        capacities,
        static.period,
        grid=_cell_grid(static),
    )


def _cell_grid(static: DemStatic):
    """Stage 1's cell layout from :data:`neighbours.CELL_LIST_FROM` bodies (None: the dense pass)."""
    if static.n_bodies < CELL_LIST_FROM:
        return None
    reach = 2.0 * static.shape.bounding_radius + static.skin_length
    return cell_grid(static.domain, static.period, reach, static.n_bodies, static.shape.volume)


def _capacities(state: DemState):
    return (state.pairs.body_pairs.shape[1], state.pair_idx.shape[1], state.wall_idx.shape[1])


def _pairs_update(static: DemStatic, state: DemState, position, xs):
    """Rebuild the Verlet lists when a sphere moved more than ``REBUILD_FRACTION`` × skin since the
    last build (under ``vmap``: when any member's did, all rebuild; ``neighbours.batch_any``), moving
    the tangential springs to the new slots; flag an overflow when a list needed more slots than it
    has (the host then reallocates and replays)."""
    keep = (
        state.pairs,
        state.pair_idx,
        state.pair_shear,
        state.pair_segment,
        state.wall_idx,
        state.wall_shear,
        state.wall_segment,
        state.error,
    )
    if static.pair_mode == "all":
        return keep
    ref = state.pairs.reference
    moved = (xs - V3(ref[0], ref[1], ref[2])).wrap(static.period)
    moved2 = moved.dot(moved)
    need = jnp.any(moved2 > (REBUILD_FRACTION * static.skin_length) ** 2)
    N, S, W = static.n_bodies, static.shape.n_spheres, len(static.walls)

    def rebuild(_):
        b = _build(static, position, xs, _capacities(state))
        shear = remap_sorted(pair_keys(state.pair_idx, N, S), state.pair_shear, pair_keys(b.pair_idx, N, S))
        wshear = remap_sorted(
            wall_keys(state.wall_idx, N * S, S, max(W, 1)), state.wall_shear, wall_keys(b.wall_idx, N * S, S, max(W, 1))
        )
        over = jnp.any(b.needed > jnp.asarray(_capacities(state), jnp.int32))
        pairs = PairList(xs.stack(axis=0), b.body_pairs, b.needed)
        error = errors.raise_flag(state.error, over, errors.Flag.NEIGHBOUR_OVERFLOW)
        error = errors.raise_flag(error, b.cell_overflow, errors.Flag.CELL_OVERFLOW)
        return pairs, b.pair_idx, shear, b.pair_segment, b.wall_idx, wshear, b.wall_segment, error

    return jax.lax.cond(batch_any(need), rebuild, lambda _: keep, None)


def make_dem_step(static: DemStatic):
    """Build ``step(state, params, ext_force=None, ext_torque=None) -> state`` (pure, jittable).

    ``ext_force``/``ext_torque`` (N, 3) are held constant over the step (the fluid coupling hook).
    """
    if static.fixed:

        def hold(state: DemState, params: DemParams, ext_force=None, ext_torque=None) -> DemState:
            """Prescribed kinematics: the bodies keep pose and velocity; only the clock advances."""
            return state._replace(time=state.time + params.dt, step=state.step + 1)

        return hold

    ipm = np.asarray(static.shape.inertia_per_mass(), np.float64)
    isotropic = bool(np.allclose(ipm, ipm.mean(), rtol=1e-12, atol=0.0))  # a sphere: the exact rotation

    def step(state: DemState, params: DemParams, ext_force=None, ext_torque=None) -> DemState:
        m, inertia = _mass_props(static, params)
        inertia_b = jnp.broadcast_to(inertia, state.angular_velocity.shape)
        dt = params.dt
        with jax.named_scope("dem_kick_drift"):
            v = state.velocity + 0.5 * dt * state.force / m
            x = state.position + dt * v
            if static.periodic:  # body centres wrapped into [0, L) on periodic axes
                per = jnp.asarray(static.period, x.dtype)
                x = jnp.where(per > 0, x - per * jnp.floor(x / jnp.where(per > 0, per, 1.0)), x)
            if isotropic:  # L = I ω in any frame: the exact turn about the constant ω, no frames
                L = inertia_b * state.angular_velocity + 0.5 * dt * state.torque
                omega = L / inertia_b
                q = rigid_body.isotropic_turn(state.orientation, omega, dt)
                omega_of = lambda L_lab: L_lab / inertia_b
            else:
                L = rigid_body.angular_momentum_lab(state.orientation, state.angular_velocity, inertia_b)
                L = L + 0.5 * dt * state.torque
                R = quat.to_matrix(state.orientation)
                L_body = quat.matT_vec(R, L)
                q, L_body = rigid_body.free_rotation(state.orientation, L_body, inertia_b, dt)
                R = quat.to_matrix(q)
                omega = quat.mat_vec(R, L_body / inertia_b)
                L = quat.mat_vec(R, L_body)  # the lab-frame momentum after the free flow
                omega_of = lambda L_lab: rigid_body.omega_from_momentum(q, L_lab, inertia_b)
        with jax.named_scope("dem_neighbours"):
            frame = _sphere_frame(static, x, q) if not static.native else None
            pairs, idx, shear, seg, widx, wshear, wseg, error = pairs_update(static, state, x, q, frame)
        with jax.named_scope("dem_contact"):
            # dashpots see the end-of-step velocity predicted with the previous loads; the
            # springs are incremented with the mid-step velocity (both second order)
            v_pred = v + 0.5 * dt * state.force / m
            omega_pred = omega_of(L + 0.5 * dt * state.torque)
            fc, tc, shear, wshear, error = contact_loads(
                static,
                params,
                x,
                q,
                v_pred,
                omega_pred,
                idx,
                shear,
                seg,
                widx,
                wshear,
                wseg,
                error,
                v,
                omega,
                frame=frame,
            )
        force = fc + m * params.gravity
        torque = tc
        if ext_force is not None:
            force = force + ext_force
        if ext_torque is not None:
            torque = torque + ext_torque
        with jax.named_scope("dem_kick"):
            v = v + 0.5 * dt * force / m
            omega = omega_of(L + 0.5 * dt * torque)
        finite = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(v)) & jnp.all(jnp.isfinite(omega))
        error = errors.raise_flag(error, ~finite, errors.Flag.NON_FINITE)
        lo = jnp.zeros(3) - static.shape.bounding_radius
        hi = jnp.asarray(static.domain) + static.shape.bounding_radius
        bounded = jnp.asarray([p == 0 for p in static.period])
        outside = jnp.any(bounded & ((x < lo) | (x > hi)))
        error = errors.raise_flag(error, outside, errors.Flag.LEFT_DOMAIN)
        return DemState(
            x,
            q,
            v,
            omega,
            force,
            torque,
            fc,
            idx,
            shear,
            seg,
            widx,
            wshear,
            wseg,
            pairs,
            state.time + dt,
            state.step + 1,
            error,
        )

    return step


def _zeros_v3(n: int) -> V3:
    z = jnp.zeros((n,), FLOAT())
    return V3(z, z, z)


@functools.lru_cache(maxsize=64)
def _build_fn(static: DemStatic, capacities: tuple, batched: bool):
    def one(position, orientation):
        xs = _sphere_frame(static, position, orientation)[0]
        return _build(static, position, xs, capacities), xs.stack(axis=0)

    return jax.jit(jax.vmap(one) if batched else one)


def _lists(static: DemStatic, position, orientation, minimum=(0, 0, 0), multiplier=None, floors=True):
    """Host side: Verlet lists for the pose (N, 3) — or poses (B, N, 3) of a batch, sharing one
    capacity — with room for what it needs (and headroom, ``neighbours.capacities_for``)."""
    N, NS = static.n_bodies, static.n_spheres
    batched = position.ndim == 3
    mult = static.capacity_multiplier if multiplier is None else multiplier
    build = lambda caps: _build_fn(static, caps, batched)(position, orientation)
    need_of = lambda b: np.asarray(b.needed).reshape(-1, 3).max(axis=0)
    # stage-1 and wall counts are exact at any capacity; stage 2 is exact once stage 1 is not truncated.
    # The first build is at the floor capacities: a loose pose (most scenes' start) fits them, and that
    # build is then the answer (one compile instead of three)
    first = capacities_for((0, 0, 0), N, NS, mult, minimum, floors) if floors else (1, 1, 1)
    b, xs = build(first)
    needed = need_of(b)
    if needed[0] > first[0]:
        needed = need_of(build((int(needed[0]), 1, 1))[0])
    caps = capacities_for(needed, N, NS, mult, minimum, floors)
    if caps != first:
        b, xs = build(caps)
    if np.any(np.asarray(b.cell_overflow)):
        raise errors.SimulationError(errors.MESSAGES[errors.Flag.CELL_OVERFLOW] + " in the initial pose")
    return b, PairList(xs, b.body_pairs, b.needed)


def init_state(
    static: DemStatic, params: DemParams, position, orientation=None, velocity=None, angular_velocity=None
) -> DemState:
    """State at t = 0 with the loads of the initial pose evaluated (host side, not jitted).

    The Verlet lists get room for what the pose needs × ``capacity_multiplier`` and at least one
    sphere pair per sphere (a loose initial lattice needs almost none; the bed it settles into needs
    about half a pair per sphere), see ``neighbours.capacities_for``.
    """
    N, S = static.n_bodies, static.shape.n_spheres
    f = lambda a, shape: jnp.zeros(shape, FLOAT()) if a is None else jnp.asarray(a, FLOAT()).reshape(shape)
    position = f(position, (N, 3))
    orientation = (
        jnp.tile(jnp.array([1.0, 0, 0, 0], FLOAT()), (N, 1))
        if orientation is None
        else quat.normalize(jnp.asarray(orientation, FLOAT()).reshape(N, 4))
    )
    velocity, omega = f(velocity, (N, 3)), f(angular_velocity, (N, 3))
    if static.fixed:  # no contacts: one padding slot each
        idx = jnp.full((2, 1), N * S, jnp.int32)
        widx = jnp.full((2, 1), N * S, jnp.int32).at[1].set(0)
        seg = wseg = jnp.zeros((1,), jnp.int32)
        pairs = None
    elif static.pair_mode == "all":
        idx = jnp.asarray(all_pairs(N, S)) if N > 1 else jnp.full((2, 1), N * S, jnp.int32)
        seg = body_pair_segments(idx, static.n_spheres, S, N)
        widx, wseg = _all_wall_list(static)
        pairs = None
    else:
        b, pairs = _lists(static, position, orientation)
        idx, seg, widx, wseg = b.pair_idx, b.pair_segment, b.wall_idx, b.wall_segment
    state = DemState(
        position,
        orientation,
        velocity,
        omega,
        jnp.zeros((N, 3)),
        jnp.zeros((N, 3)),
        jnp.zeros((N, 3)),
        idx,
        _zeros_v3(idx.shape[1]),
        seg,
        widx,
        _zeros_v3(widx.shape[1]),
        wseg,
        pairs,
        jnp.asarray(0.0, FLOAT()),
        jnp.int32(0),
        jnp.int32(0),
    )
    return _refresh_one(static)(params, state)


def init_batch(
    static: DemStatic, params: DemParams, position, orientation, velocity=None, angular_velocity=None
) -> DemState:
    """A batch of initial states (every argument with a leading member axis B; params too): one
    Verlet-list capacity for all members (what the most demanding one needs), loads evaluated."""
    B = position.shape[0]
    N = static.n_bodies
    f = lambda a, w: jnp.zeros((B, N, w), FLOAT()) if a is None else jnp.asarray(a, FLOAT()).reshape(B, N, w)
    position, velocity, omega = f(position, 3), f(velocity, 3), f(angular_velocity, 3)
    orientation = quat.normalize(f(orientation, 4))
    if static.pair_mode == "all":
        one = init_state(static, jax.tree_util.tree_map(lambda a: a[0], params), position[0], orientation[0])
        tile = lambda a: jnp.broadcast_to(jnp.asarray(a), (B,) + jnp.shape(a))
        state = jax.tree_util.tree_map(tile, one)._replace(
            position=position, orientation=orientation, velocity=velocity, angular_velocity=omega
        )
    else:
        b, pairs = _lists(static, position, orientation)
        z3 = jnp.zeros((B, N, 3), FLOAT())
        zv = lambda n: V3(*(jnp.zeros((B, n), FLOAT()),) * 3)
        state = DemState(
            position,
            orientation,
            velocity,
            omega,
            z3,
            z3,
            z3,
            b.pair_idx,
            zv(b.pair_idx.shape[-1]),
            b.pair_segment,
            b.wall_idx,
            zv(b.wall_idx.shape[-1]),
            b.wall_segment,
            pairs,
            jnp.zeros((B,), FLOAT()),
            jnp.zeros((B,), jnp.int32),
            jnp.zeros((B,), jnp.int32),
        )
    return _refresh_batch(static)(params, state)


@functools.lru_cache(maxsize=16)
def _refresh_batch(static: DemStatic):
    return jax.jit(jax.vmap(lambda p, s: refresh_loads(static, p, s)))


@functools.lru_cache(maxsize=16)
def _refresh_one(static: DemStatic):
    """``refresh_loads`` compiled once per static: run eagerly it is ~150 op-by-op compiles (5 s on
    a 2-core CPU for every scene built); jitted, one program (and the persistent cache's)."""
    return jax.jit(lambda p, s: refresh_loads(static, p, s))


def _all_wall_list(static: DemStatic):
    """Every (sphere, wall) combination (the all-pairs mode)."""
    NS, W = static.n_spheres, len(static.walls)
    if W == 0:
        idx = jnp.full((2, 1), NS, jnp.int32).at[1].set(0)
        return idx, jnp.zeros((1,), jnp.int32)
    idx = jnp.asarray(all_sphere_walls(NS, W))
    return idx, body_wall_segments(idx, NS, static.shape.n_spheres, W)


def refresh_loads(static: DemStatic, params: DemParams, state: DemState) -> DemState:
    """Recompute ``force``/``torque`` at the current pose without advancing (zero-length step
    semantics: histories unchanged)."""
    m, _ = _mass_props(static, params)
    p0 = params._replace(dt=FLOAT()(0.0))
    fc, tc, _, _, err = contact_loads(
        static,
        p0,
        state.position,
        state.orientation,
        state.velocity,
        state.angular_velocity,
        state.pair_idx,
        state.pair_shear,
        state.pair_segment,
        state.wall_idx,
        state.wall_shear,
        state.wall_segment,
        state.error,
    )
    return state._replace(force=fc + m * params.gravity, torque=tc, contact_force=fc, error=err)


def reallocate(
    static: DemStatic, state: DemState, needed=None, multiplier: float | None = None, floors: bool = True
) -> DemState:
    """Host side: Verlet lists for the current pose with room for ``needed`` (3,) slots (body pairs,
    sphere pairs, wall slots; default: what the pose needs) × ``multiplier`` (default the static's;
    1.0 = no headroom beyond ``capacities_for``'s floor), histories carried over. A state with a
    leading member axis (a sweep) gets the capacities the most demanding member needs.
    ``floors=False, multiplier=1``: exactly the current need, no headroom (tests)."""
    N, S, W = static.n_bodies, static.shape.n_spheres, len(static.walls)
    batched = state.position.ndim == 3
    mult = static.capacity_multiplier if multiplier is None else multiplier
    minimum = (0, 0, 0)
    if needed is not None:
        minimum = capacities_for(needed, N, static.n_spheres, mult)
    b, pairs = _lists(static, state.position, state.orientation, minimum=minimum, multiplier=mult, floors=floors)
    remap = lambda oi, ov, ni, key: remap_sorted(key(oi), ov, key(ni))
    pk = lambda i: pair_keys(i, N, S)
    wk = lambda i: wall_keys(i, N * S, S, max(W, 1))
    if batched:
        shear = jax.vmap(lambda oi, ov, ni: remap(oi, ov, ni, pk))(state.pair_idx, state.pair_shear, b.pair_idx)
        wshear = jax.vmap(lambda oi, ov, ni: remap(oi, ov, ni, wk))(state.wall_idx, state.wall_shear, b.wall_idx)
    else:
        shear = remap(state.pair_idx, state.pair_shear, b.pair_idx, pk)
        wshear = remap(state.wall_idx, state.wall_shear, b.wall_idx, wk)
    return state._replace(
        pairs=pairs,
        pair_idx=b.pair_idx,
        pair_shear=shear,
        pair_segment=b.pair_segment,
        wall_idx=b.wall_idx,
        wall_shear=wshear,
        wall_segment=b.wall_segment,
        error=state.error & ~jnp.int32(int(errors.Flag.NEIGHBOUR_OVERFLOW)),
    )


def energies(static: DemStatic, params: DemParams, state: DemState) -> dict:
    """Kinetic (translational, rotational), gravitational potential and elastic spring energy."""
    m, inertia = _mass_props(static, params)
    tr, rot = rigid_body.kinetic_energy(
        m, jnp.broadcast_to(inertia, state.position.shape), state.orientation, state.velocity, state.angular_velocity
    )
    pot = -jnp.sum(m * state.position @ params.gravity)
    S, N = static.shape.n_spheres, static.n_bodies
    NS = N * S
    xs, _ = _sphere_frame(static, state.position, state.orientation)
    radii = jnp.tile(jnp.asarray(static.shape.radii, FLOAT()), N)
    i, j = state.pair_idx
    valid = i < NS
    ic, jc = jnp.minimum(i, NS - 1), jnp.minimum(j, NS - 1)
    ov = jnp.where(valid, radii[ic] + radii[jc] - (xs.take(jc) - xs.take(ic)).wrap(static.period).norm(), 0.0)
    elastic = 0.5 * params.k_n * jnp.sum(jnp.maximum(ov, 0.0) ** 2)
    elastic = elastic + 0.5 * params.k_t * jnp.sum(state.pair_shear.dot(state.pair_shear))
    for w in static.walls:
        wov = radii - sum((xs[k] - w.point[k]) * w.normal[k] for k in range(3) if w.normal[k])
        elastic = elastic + 0.5 * params.k_n * jnp.sum(jnp.maximum(wov, 0.0) ** 2)
    elastic = elastic + 0.5 * params.k_t * jnp.sum(state.wall_shear.dot(state.wall_shear))
    return {
        "kinetic_translational": jnp.sum(tr),
        "kinetic_rotational": jnp.sum(rot),
        "potential_gravity": pot,
        "elastic": elastic,
    }
