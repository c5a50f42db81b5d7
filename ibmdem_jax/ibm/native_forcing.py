"""Kajishima's direct forcing on the native CPU kernel (``native/ibm.cc``), the same function as the reference.

Physics contract: :func:`forced_velocity` returns (u* + Δt f, F, T) for the predicted velocity u*,
the old pressure p and the particles, where û = u* − Δt ∇(p/ρ_f) and (f, F, T) are what
``component_boxes`` followed by :func:`ibmdem_jax.ibm.forcing.direct_forcing` give for û — the
coupled step's IBM stage (:mod:`ibmdem_jax.coupling`) in one XLA custom call that visits only the
box points inside the particles' reach and the faces they touch, and passes u*'s buffer through
(``input_output_aliases``), so the cells away from the particles cost nothing. Its reverse-mode
derivative is the VJP of that pure-JAX reference (:func:`reference_forced_velocity`): gradients are
exactly today's. Under ``vmap`` the members go to the kernel at once. The caller
(:func:`ibmdem_jax.coupling.ibm_stage`) keeps the reference on every platform but CPU.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .. import native
from ..fluid import gradient_centre_to_face
from ..fluid.containers import OUTLET, PERIODIC
from .forcing import direct_forcing
from .volume_fraction import component_boxes

_INTS = ("shape", "periodic", "fixed_high", "ghost")


def _attributes(ibm, fluid) -> tuple:
    g, geo = ibm.grid, ibm.geometry
    width = ibm.ramp * ibm.h
    ghost = tuple(1 if lo == PERIODIC else (2 if hi == OUTLET else 0) for lo, hi in fluid.bc)
    return (
        ("shape", tuple(int(n) for n in g.shape)),
        ("origin", tuple(float(o) for o in g.origin)),
        ("h", float(ibm.h)),
        ("periodic", tuple(int(p) for p in ibm.periodic)),
        ("fixed_high", tuple(int(p) for p in ibm.fixed_high)),
        ("ghost", ghost),
        ("cylinder", int(geo.kind == "cylinder")),
        ("radius", 0.5 * float(geo.diameter)),
        ("half_length", 0.5 * float(geo.length)),
        ("width", float(width)),
        ("shift", float(geo.ramp_shift(width) + (ibm.retraction * ibm.h if ibm.adaptive_re == 0.0 else 0.0))),
        ("reach", float(ibm.reach)),
        ("box", int(ibm.box)),
        ("relax", int(ibm.relax_dt > 0)),
        ("sharpness", int(ibm.sharpness)),
        ("adaptive_re", float(ibm.adaptive_re)),
        ("retraction", float(ibm.retraction)),
    )


def _kwargs(attrs) -> dict:
    out: dict[str, np.ndarray | np.generic] = {}
    for name, v in attrs:
        if isinstance(v, tuple):
            out[name] = np.asarray(v, np.int64 if name in _INTS else np.float64)
        elif isinstance(v, int):
            out[name] = np.int64(v)
        else:
            out[name] = np.float64(v)
    return out


def _call(attrs, u_star, p, position, orientation, velocity, omega, prm):
    dt = position.dtype
    out = (
        jax.ShapeDtypeStruct(u_star.shape, dt),
        jax.ShapeDtypeStruct(position.shape, dt),
        jax.ShapeDtypeStruct(position.shape, dt),
    )
    call = jax.ffi.ffi_call("ibmdem_ibm_forcing_fwd", out, vmap_method="broadcast_all", input_output_aliases={0: 0})
    return call(u_star, p, position, orientation, velocity, omega, prm, **_kwargs(attrs))


def reference_forced_velocity(ibm, fluid, u_star, p, position, orientation, velocity, omega, prm):
    """The pure-JAX definition of the kernel's function (``prm`` = (Δt, ρ_f, relax Δt_ref, ν))."""
    dt, rho = prm[0], prm[1]
    u_hat = u_star - dt * gradient_centre_to_face(p / rho, fluid)
    boxes = component_boxes(ibm, position, orientation)
    relax = prm[2] if ibm.relax_dt > 0 else None
    f, F, T = direct_forcing(ibm, boxes, u_hat, velocity, omega, dt, rho, relax, prm[3])
    return u_star + dt * f, F, T


@functools.partial(jax.custom_vjp, nondiff_argnums=(0, 1, 2))
def _forced(ibm, fluid, attrs, *args):
    return _call(attrs, *args)


def _fwd(ibm, fluid, attrs, *args):
    return _call(attrs, *args), args


def _bwd(ibm, fluid, attrs, args, cts):
    _, pull = jax.vjp(lambda *a: reference_forced_velocity(ibm, fluid, *a), *args)
    return pull(cts)


_forced.defvjp(_fwd, _bwd)


def forced_velocity(ibm, fluid, u_star, p, position, orientation, velocity, omega, dt, rho_f, relax_dt=None, nu=1.0):
    """(u* + Δt f (3, *shape), F (N, 3), T (N, 3)) (module doc). ``relax_dt``: a sweep member's traced
    reference step, else ``ibm.relax_dt``; ``nu``: the gas viscosity (the adaptive forcing's)."""
    native.require()
    dtype = u_star.dtype
    ref = ibm.relax_dt if relax_dt is None else relax_dt
    prm = jnp.stack(
        [
            jnp.asarray(dt, dtype),
            jnp.asarray(rho_f, dtype),
            jnp.asarray(ref if ibm.relax_dt > 0 else 1.0, dtype),
            jnp.asarray(nu, dtype),
        ]
    )
    c = lambda a: jnp.asarray(a, dtype)
    return _forced(
        ibm, fluid, _attributes(ibm, fluid), u_star, c(p), c(position), c(orientation), c(velocity), c(omega), prm
    )
