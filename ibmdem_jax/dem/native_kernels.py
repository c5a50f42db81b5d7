"""The contact loads on the native CPU kernel (``native/dem_contact.cc``), same function as the reference.

Physics contract: :func:`loads` computes exactly what :func:`ibmdem_jax.dem.model._loads` computes
(contact force and torque per body, the updated tangential springs of the pair and wall slots, the
overlap error bit), in one XLA custom call instead of ~400 small XLA-CPU kernels. Its reverse-mode
derivative is the kernel's hand-written adjoint (``dem_contact_bwd``), so ``jax.grad`` through a
rollout costs a few custom calls per step too; it is tested against ``jax.vjp`` of the reference in
float64 (tests/test_native.py). Under ``vmap`` the members (every leading axis) are handed to the
kernel at once and spread over XLA's intra-op threads.

Dispatch: ``jax.lax.platform_dependent`` puts the kernel on CPU and the pure-JAX reference
everywhere else (a GPU keeps the reference); ``DemStatic.kernels`` chooses statically between
``"native"`` (this module on CPU) and ``"reference"``. Forward-mode autodiff (``jax.jvp``) is not
defined for the custom call: use ``kernels="reference"`` there.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .. import native
from .vec3 import V3

N_ARGS = 18  # the primal inputs of the custom call (native/dem_contact.cc, member_at)


@functools.lru_cache(maxsize=64)
def _attributes(static) -> tuple:
    """The kernel's static attributes for a ``DemStatic`` (hashable: a tuple of (name, value))."""
    shape = static.shape
    walls = static.walls
    flags = (
        (1 if len(set(shape.radii)) == 1 else 0)
        | (2 if static.shared_damping else 0)
        | (4 if static.clip_tension else 0)
    )
    return (
        ("spheres", int(shape.n_spheres)),
        ("offsets", tuple(float(v) for o in shape.offsets for v in o)),
        ("radii", tuple(float(r) for r in shape.radii)),
        ("wall_points", tuple(float(v) for w in walls for v in w.point)),
        ("wall_normals", tuple(float(v) for w in walls for v in w.normal)),
        ("period", tuple(float(p) for p in static.period)),
        ("flags", int(flags)),
        ("max_overlap", float(static.max_overlap_fraction)),
        ("volume", float(shape.volume)),
    )


def _ffi_kwargs(attrs: tuple) -> dict:
    out: dict[str, np.ndarray | np.generic] = {}
    for name, value in attrs:
        if isinstance(value, tuple):
            out[name] = np.asarray(value, np.float64)
        elif isinstance(value, int):
            out[name] = np.int64(value)
        else:
            out[name] = np.float64(value)
    return out


def _forward(attrs, args):
    pos, P, C = args[0], args[7].shape[-1], args[12].shape[-1]
    lead, dt = pos.shape[:-2], pos.dtype
    N = pos.shape[-2]
    sd = lambda *s: jax.ShapeDtypeStruct(lead + s, dt)
    out = (sd(N, 3), sd(N, 3), sd(P), sd(P), sd(P), sd(C), sd(C), sd(C), jax.ShapeDtypeStruct(lead, jnp.int32))
    call = jax.ffi.ffi_call("ibmdem_dem_contact_fwd", out, vmap_method="broadcast_all")
    return call(*args, **_ffi_kwargs(attrs))


def _backward(attrs, args, cts):
    out = tuple(jax.ShapeDtypeStruct(a.shape, a.dtype) for i, a in enumerate(args) if i in _FLOAT_ARGS)
    call = jax.ffi.ffi_call("ibmdem_dem_contact_bwd", out, vmap_method="broadcast_all")
    return call(*args, *cts, **_ffi_kwargs(attrs))


_FLOAT_ARGS = (0, 1, 2, 3, 4, 5, 6, 8, 9, 10, 13, 14, 15)  # the differentiable inputs, in the kernel's order


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def _contact(attrs, *args):
    return _forward(attrs, args)


def _contact_fwd(attrs, *args):
    return _forward(attrs, args), args


def _contact_bwd(attrs, args, cts):
    g = _backward(attrs, args, tuple(cts[:8]))  # the error bit (int) has no cotangent
    grads = [None] * N_ARGS
    for k, i in enumerate(_FLOAT_ARGS):
        grads[i] = g[k]
    return tuple(grads)


_contact.defvjp(_contact_fwd, _contact_bwd)


def loads(
    static,
    params,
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
):
    """:func:`ibmdem_jax.dem.model._loads` on the native kernel (same arguments, same results)."""
    native.require()
    if velocity_mid is None:
        velocity_mid, omega_mid = velocity, omega
    dt = position.dtype
    prm = jnp.stack(
        [
            jnp.asarray(params.dt, dt),
            jnp.asarray(params.density, dt),
            jnp.asarray(params.k_n, dt),
            jnp.asarray(params.k_t, dt),
            jnp.asarray(params.restitution, dt),
            jnp.asarray(params.friction_pp, dt),
            jnp.asarray(params.friction_pw, dt),
        ]
    )
    cast = lambda a: jnp.asarray(a, dt)
    args = (
        position,
        orientation,
        cast(velocity),
        cast(omega),
        cast(velocity_mid),
        cast(omega_mid),
        prm,
        pair_idx.astype(jnp.int32),
        cast(pair_shear.x),
        cast(pair_shear.y),
        cast(pair_shear.z),
        pair_segment.astype(jnp.int32),
        wall_idx.astype(jnp.int32),
        cast(wall_shear.x),
        cast(wall_shear.y),
        cast(wall_shear.z),
        wall_segment.astype(jnp.int32),
        jnp.asarray(error, jnp.int32),
    )
    F, T, sx, sy, sz, wx, wy, wz, err = _contact(_attributes(static), *args)
    return F, T, V3(sx, sy, sz), V3(wx, wy, wz), err


# --- the Verlet-list update (native/dem_neighbours.cc) ----------------------------------------------


@functools.lru_cache(maxsize=64)
def _neighbour_attributes(static) -> tuple:
    from .neighbours import REBUILD_FRACTION

    shape = static.shape
    return (
        ("spheres", int(shape.n_spheres)),
        ("offsets", tuple(float(v) for o in shape.offsets for v in o)),
        ("radii", tuple(float(r) for r in shape.radii)),
        ("wall_points", tuple(float(v) for w in static.walls for v in w.point)),
        ("wall_normals", tuple(float(v) for w in static.walls for v in w.normal)),
        ("period", tuple(float(p) for p in static.period)),
        ("bounding", float(shape.bounding_radius)),
        ("skin", float(static.skin_length)),
        ("fraction", float(REBUILD_FRACTION)),
    )


def _nb_forward(attrs, args):
    like = lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype)
    # outputs: the 15 inputs after position/orientation, then the member's "rebuilt" flag
    out = tuple(like(a) for a in args[2:]) + (jax.ShapeDtypeStruct(args[15].shape, jnp.int32),)
    call = jax.ffi.ffi_call("ibmdem_dem_neighbours_fwd", out, vmap_method="broadcast_all")
    return call(*args, **_ffi_kwargs(attrs))


_NB_FLOAT_OUT = (0, 4, 5, 6, 9, 10, 11)  # reference, pair shear x/y/z, wall shear x/y/z
_NB_FLOAT_IN = (0, 1, 2, 6, 7, 8, 11, 12, 13)  # position, orientation, reference, the shears


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def _neighbours(attrs, *args):
    return _nb_forward(attrs, args)[:-1]


def _neighbours_fwd(attrs, *args):
    out = _nb_forward(attrs, args)
    return out[:-1], (args[0], args[1], out[-1], args[5], out[3], args[10], out[8])


def _neighbours_bwd(attrs, res, cts):
    pos, q, rebuilt, old_p, new_p, old_w, new_w = res
    g = tuple(cts[i] for i in _NB_FLOAT_OUT)
    out = tuple(jax.ShapeDtypeStruct(a.shape, a.dtype) for a in (pos, q, g[0], g[1], g[2], g[3], g[4], g[5], g[6]))
    call = jax.ffi.ffi_call("ibmdem_dem_neighbours_bwd", out, vmap_method="broadcast_all")
    gs = call(pos, q, rebuilt, old_p, new_p, old_w, new_w, *g, **_ffi_kwargs(attrs))
    grads = [None] * 16
    for k, i in enumerate(_NB_FLOAT_IN):
        grads[i] = gs[k]
    return tuple(grads)


_neighbours.defvjp(_neighbours_fwd, _neighbours_bwd)


def pairs_update(static, state, position, orientation):
    """:func:`ibmdem_jax.dem.model._pairs_update` on the native kernel: the same lists, histories and
    bits for the new pose (``position``, ``orientation``; the sphere centres are computed inside)."""
    from .neighbours import PairList

    native.require()
    pl = state.pairs
    dt = position.dtype
    i32 = lambda a: jnp.asarray(a, jnp.int32)
    args = (
        position,
        orientation,
        jnp.asarray(pl.reference, dt),
        i32(pl.body_pairs),
        i32(pl.needed),
        i32(state.pair_idx),
        state.pair_shear.x,
        state.pair_shear.y,
        state.pair_shear.z,
        i32(state.pair_segment),
        i32(state.wall_idx),
        state.wall_shear.x,
        state.wall_shear.y,
        state.wall_shear.z,
        i32(state.wall_segment),
        jnp.asarray(state.error, jnp.int32),
    )
    ref, bp, need, idx, sx, sy, sz, seg, widx, wx, wy, wz, wseg, err = _neighbours(_neighbour_attributes(static), *args)
    return PairList(ref, bp, need), idx, V3(sx, sy, sz), seg, widx, V3(wx, wy, wz), wseg, err
