"""Gas through a fixed random packing of spheres: the IBM's resistance in a dense packing, against
Carman–Kozeny / Beetstra et al. (2007) and Ergun, with no walls, no cylinder shape and no DEM clumps.

Set-up (nondimensional: sphere diameter d = 1, superficial velocity U = 1, ρ_f = 1, ν = 1/Re): an
``L × L`` box periodic in x and y (or, with ``depth``, no-slip walls at y = 0 and y = depth), a
uniform inlet at z = 0 ramped over 1 d/U, a pressure outlet at z = UPSTREAM + H + DOWNSTREAM; the
spheres fill the slab z ∈ [UPSTREAM, UPSTREAM + H] (``random_packing``, overlaps < 10⁻³ d). IBM and
gas as in the bed (ramp 0.75 cells, time-consistent forcing with Δt_ref = the expected CFL step at
U, ``bed.expected_gas_step``; ``relax_scale`` multiplies Δt_ref, 0 gives the per-step form).

Physics contract: in steady flow the spheres take the whole pressure gradient, so over the slab's
interior z ∈ [UPSTREAM + 1, UPSTREAM + H − 1] (one diameter away from its faces) −dp/dz = n F̄, n the
number density φ_in / (π/6) from the grid's layer solid fraction φ_in and F̄ the mean axial fluid force
on the spheres centred there (``gradient_force``); the layer-mean pressure's slope there is the check
(``gradient_pressure``). Both are means over the last 30 % of the run; ``gradient_force_earlier``
(40–70 %) shows whether it was steady. References at φ_in: ``analysis.beetstra_gradient`` (Stokes
limit Carman–Kozeny) and ``analysis.ergun_gradient`` (d_v = d, sphericity 1).

``energy_budget`` splits the steady state's kinetic-energy balance, Σ_faces u·(tendency) ΔV for the
pressure gradient, the IBM forcing, the viscous term and the advection term (the last minus the net
kinetic-energy flux through inlet and outlet is the advection scheme's numerical dissipation); in a
steady state the four sum to ≈ 0 and each is reported as a fraction of the pressure work.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ibmdem_jax.report import analysis
from ibmdem_jax.scene.coupled import expected_gas_step
from ibmdem_jax.coupling import CoupledParams, CoupledStatic
from ibmdem_jax.fluid import FluidStatic, init_state, make_params
from ibmdem_jax.fluid.grid import Grid
from ibmdem_jax.fluid.projection import gradient_centre_to_face
from ibmdem_jax.fluid.solver import advection_tendency, diffusion_tendency, make_fluid_stages
from ibmdem_jax.studies.fixed_particle import fixed_bodies_batch, run_batch
from ibmdem_jax.ibm.forcing import direct_forcing
from ibmdem_jax.ibm.geometry import Geometry
from ibmdem_jax.ibm.volume_fraction import FORCINGS, IbmStatic, component_boxes, solid_fraction

UPSTREAM, DOWNSTREAM = 2.0, 3.0


def random_packing(
    n: int, L: float, H: float, seed: int = 0, depth: float | None = None, tol: float = 1e-3, sweeps: int = 20000
) -> np.ndarray:
    """Centres (n, 3) of ``n`` unit spheres in the slab z ∈ [UPSTREAM + ½, UPSTREAM + H − ½] of an
    ``L``-periodic box (x and y; with ``depth``, y ∈ [½, depth − ½] between walls), overlaps < ``tol``.

    Random centres, then sweeps of pairwise overlap removal (each overlapping pair pushed apart by a
    little more than half its overlap) while the diameter grows from 0.8 to 1 over the first 2,000
    sweeps; raises ``RuntimeError`` if the density cannot be reached (φ ≈ 0.57 is the limit of this
    protocol in a 5 d slab, 0.52 between walls 2 d apart)."""
    rng = np.random.default_rng(seed)
    W = L if depth is None else depth
    z0, z1 = UPSTREAM + 0.5, UPSTREAM + H - 0.5
    x = np.column_stack([rng.uniform(0, L, n), rng.uniform(0, W, n), rng.uniform(z0, z1, n)])
    per = slice(0, 2) if depth is None else slice(0, 1)
    for sweep in range(sweeps):
        target = min(1.0, 0.8 + 0.2 * sweep / 2000) * (1 + tol)
        r = x[:, None, :] - x[None, :, :]
        r[..., per] -= L * np.round(r[..., per] / L)
        dist = np.linalg.norm(r, axis=-1) + np.eye(n) * 1e9
        over = np.clip(target - dist, 0, None)
        if target >= 1.0 and over.max() < tol:
            return x
        x += ((0.55 * over / dist)[..., None] * r).sum(1)
        x[:, per] %= L
        x[:, 2] = np.clip(x[:, 2], z0, z1)
        if depth is not None:
            x[:, 1] = np.clip(x[:, 1], 0.5, depth - 0.5)
    raise RuntimeError(f"random_packing: {n} spheres do not fit at this density after {sweeps} sweeps")


def build_case(
    centres,
    L: float,
    H: float,
    dp_over_dx: int,
    re: float,
    depth: float | None = None,
    relax_scale: float = 1.0,
    forcing: str = "kajishima",
):
    """(CoupledStatic, CoupledParams, batched initial state, Grid, IbmStatic, Bodies) of one point;
    ``forcing``: the IBM forcing (``ibm.volume_fraction.FORCINGS``)."""
    h = 1.0 / dp_over_dx
    W = L if depth is None else depth
    grid = Grid((round(L / h), round(W / h), round((UPSTREAM + H + DOWNSTREAM) / h)), (h,) * 3)
    ybc = ("periodic", "periodic") if depth is None else ("wall", "wall")
    fs = FluidStatic(grid, (("periodic", "periodic"), ybc, ("inlet", "outlet")))
    nu = 1.0 / re
    ibm = IbmStatic.for_fluid(
        fs,
        Geometry("sphere", 1.0, 0.0),
        len(centres),
        relax_dt=relax_scale * expected_gas_step(h, 1.0, nu, 0.4),
        **FORCINGS[forcing],
    )
    ramp = 1.0
    cs = CoupledStatic(fs, ibm, None, enclosed_fluid=False, inlet_ramp=ramp)
    cp = CoupledParams(make_params(fs, nu=nu, rho=1.0, inlet_velocity=1.0, max_dt=ramp / 10), None)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (len(centres), 1))
    batch = fixed_bodies_batch(cs, cp, init_state(fs), centres, q)
    return cs, cp, batch, grid, ibm, jax.tree_util.tree_map(lambda a: a[0], batch.bodies)


def _record(s):
    return s.fluid.t, s.fluid_force[:, 2], jnp.mean(s.fluid.p, axis=(0, 1))


def energy_budget(cs: CoupledStatic, cp: CoupledParams, state) -> dict:
    """Kinetic-energy budget of one (unbatched) coupled state with fixed ``Bodies`` (module doc)."""
    fs, fp, b = cs.fluid, cp.fluid, state.bodies
    u = state.fluid.u
    predict, _ = make_fluid_stages(fs)
    u_star, _, dt = predict(state.fluid, fp)
    grad_p = gradient_centre_to_face(state.fluid.p / fp.rho, fs)
    boxes = component_boxes(cs.ibm, b.position, b.orientation)
    f, _, _ = direct_forcing(cs.ibm, boxes, u_star - dt * grad_p, b.velocity, b.angular_velocity, dt, fp.rho, nu=fp.nu)
    power = lambda tendency: float(jnp.sum(u * tendency) * fs.grid.cell_volume)
    out = {
        "pressure": power(-grad_p),
        "forcing": power(f),
        "viscous": power(diffusion_tendency(u, fs, fp)),
        "advection": power(advection_tendency(u, fs, fp)),
    }
    face = fs.grid.spacing[0] * fs.grid.spacing[1]
    top = [np.asarray(u[d][:, :, -1], float) for d in range(3)]
    ke_out = 0.5 * float(np.sum((top[0] ** 2 + top[1] ** 2 + top[2] ** 2) * top[2]) * face)
    ke_in = 0.5 * float(fp.inlet_velocity) ** 3 * fs.grid.shape[0] * fs.grid.shape[1] * face
    out["ke_flux_in"] = ke_in - ke_out
    out["numerical_advection"] = out["advection"] - out["ke_flux_in"]
    out["residual"] = out["pressure"] + out["forcing"] + out["viscous"] + out["advection"]
    return {k: v / out["pressure"] for k, v in out.items()} | {"pressure_work": out["pressure"]}


def resistance(
    centres,
    L: float,
    H: float,
    dp_over_dx: int,
    re: float,
    t_end: float = 15.0,
    depth: float | None = None,
    relax_scale: float = 1.0,
    energy: bool = False,
    forcing: str = "kajishima",
) -> dict:
    """Run one point to ``t_end`` d/U; the interior −dp/dz two ways and its references (module doc);
    with ``energy`` also the final state's ``energy_budget`` (fractions of the pressure work)."""
    cs, cp, batch, grid, ibm, b = build_case(centres, L, H, dp_over_dx, re, depth, relax_scale, forcing)
    final, (t, fz, p_layer), wall = run_batch(cs, cp, batch, t_end, record=_record)
    t, fz, p_layer = t[0], fz[0], p_layer[0]
    late = t >= 0.7 * t[-1]
    mid = (t >= 0.4 * t[-1]) & (t < 0.7 * t[-1])
    zc = np.asarray(grid.centres(2))
    lo, hi = UPSTREAM + 1.0, UPSTREAM + H - 1.0
    layers = (zc >= lo) & (zc <= hi)
    alpha = np.asarray(solid_fraction(ibm, b.position, b.orientation)).mean(axis=(0, 1))
    phi_in = float(alpha[layers].mean())
    inside = (centres[:, 2] >= lo) & (centres[:, 2] <= hi)
    grad = lambda m: float(fz[m][:, inside].mean() * phi_in / (np.pi / 6))
    grad_p = -float(np.polyfit(zc[layers], p_layer[late][:, layers].mean(0), 1)[0])
    nu = 1.0 / re
    ergun = float(analysis.ergun_gradient(1.0, 1.0 - phi_in, 1.0, 1.0, 1.0, nu))
    beet = float(analysis.beetstra_gradient(1.0, 1.0 - phi_in, 1.0, 1.0, nu))
    g = grad(late)
    budget = {"energy": energy_budget(cs, cp, jax.tree_util.tree_map(lambda a: a[0], final))} if energy else {}
    return budget | {
        "re": re,
        "dp_over_dx": dp_over_dx,
        "relax_scale": relax_scale,
        "forcing": forcing,
        "depth": depth,
        "phi_interior": phi_in,
        "n_interior": int(inside.sum()),
        "cells": grid.n_cells,
        "steps": int(len(t)),
        "wall_s": wall,
        "gradient_force": g,
        "gradient_force_earlier": grad(mid),
        "gradient_pressure": grad_p,
        "ergun": ergun,
        "beetstra": beet,
        "force_over_ergun": g / ergun,
        "force_over_beetstra": g / beet,
        "pressure_over_ergun": grad_p / ergun,
    }


def nominal_count(phi: float, L: float, H: float, depth: float | None = None) -> int:
    """Number of unit spheres that fill the slab at solid fraction ``phi``."""
    return int(round(phi * L * (L if depth is None else depth) * H / (np.pi / 6)))
