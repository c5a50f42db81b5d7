"""The native CPU kernels (C++ XLA custom calls, ``ibmdem_jax/native``) against the pure-JAX reference.

The reference stays the definition and the GPU path; these tests keep the two equal: one call of the
contact loads and its adjoint on states built to reach every branch of the contact law (float64,
1e-12), 50 steps of a pour from its lattice (float64 1e-10, float32 within the round-off that the
pour's contacts amplify), a vmapped batch whose members rebuild their lists at different steps,
reverse-mode gradients through a rollout, and a coupled IBM-DEM bed."""

import dataclasses
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ibmdem_jax import native
from ibmdem_jax.scene import build as scenes
from ibmdem_jax.run import dem as simulation
from ibmdem_jax.inverse import gradients as G
from ibmdem_jax.dem import model, native_kernels
from ibmdem_jax.dem.model import DemStatic, init_state, make_params
from ibmdem_jax.dem.shapes import Shape
from ibmdem_jax.dem.walls import box_walls

ROOT = pathlib.Path(__file__).resolve().parents[1]
POUR = ROOT / "experiments" / "pour_h50.toml"


@pytest.fixture
def x64():
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", False)


def paths(static):
    return dataclasses.replace(static, kernels="reference"), dataclasses.replace(static, kernels="native")


def rel(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(a)), 1e-300)) if a.size else 0.0


def assert_states_equal(a, b, tol):
    """Every leaf of two DEM states: integer leaves (lists, bits, steps) identical, floats within tol."""
    for la, lb in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        la, lb = np.asarray(la), np.asarray(lb)
        if la.dtype.kind in "iub":
            np.testing.assert_array_equal(la, lb)
        else:
            assert rel(la, lb) <= tol


def test_native_kernels_are_built():
    """The install built the library (CI would otherwise test only the fallback)."""
    assert native.library_path() is not None and native.available()
    sc = scenes.load(POUR, ["particles.count=4"])
    assert sc.static.native


def branch_counts(static, params, s, vm):
    """How many pair/wall slots are in each branch of spring_dashpot (active/slip, active/stick,
    the contact-window 'near' case), computed from the reference's own pieces."""
    xs, _ = model._sphere_frame(static, s.position, s.orientation)
    NS = static.n_spheres
    i, j = np.asarray(s.pair_idx)
    ok = i < NS
    d = np.stack([np.asarray(c)[np.minimum(j, NS - 1)] - np.asarray(c)[np.minimum(i, NS - 1)] for c in xs])
    r = np.tile(np.asarray(static.shape.radii), static.n_bodies)
    ov = r[np.minimum(i, NS - 1)] + r[np.minimum(j, NS - 1)] - np.linalg.norm(d, axis=0)
    return int(np.sum(ok & (ov > 0))), int(np.sum(ok & (ov <= 0) & (ov > -1e-4)))


def loads_args(s, vm, wm):
    return (s.position, s.orientation, s.velocity, s.angular_velocity, s.pair_shear, s.wall_shear, vm, wm)


def check_loads(static, params, s, seed=0):
    """One call of the loads and its VJP (random cotangents): native against reference."""
    rng = np.random.default_rng(seed)
    vm = s.velocity + 0.05 * rng.standard_normal(s.velocity.shape)
    wm = s.angular_velocity + 5.0 * rng.standard_normal(s.velocity.shape)

    def fn(st):
        loads = native_kernels.loads if st.kernels == "native" else model._loads

        def f(pos, q, v, w, psh, wsh, vm, wm, prm):
            return loads(
                st, prm, pos, q, v, w, s.pair_idx, psh, s.pair_segment, s.wall_idx, wsh, s.wall_segment, s.error, vm, wm
            )

        return f

    ref, nat = (fn(st) for st in paths(static))
    args = loads_args(s, vm, wm) + (params,)
    out_r, out_n = jax.jit(ref)(*args), jax.jit(nat)(*args)
    for a, b in zip(jax.tree_util.tree_leaves(out_r), jax.tree_util.tree_leaves(out_n)):
        assert rel(a, b) < 1e-12
    cts = jax.tree_util.tree_map(
        lambda a: jnp.asarray(rng.standard_normal(a.shape), a.dtype) if a.dtype.kind == "f" else None, out_r
    )

    def vjp(f):
        def g(*a):
            out, pull = jax.vjp(f, *a)
            return pull(
                jax.tree_util.tree_map(
                    lambda o, c: c if c is not None else jnp.zeros(o.shape, jax.dtypes.float0),
                    out,
                    cts,
                    is_leaf=lambda x: x is None,
                )
            )

        return jax.jit(g)

    g_r, g_n = vjp(ref)(*args), vjp(nat)(*args)
    for a, b in zip(jax.tree_util.tree_leaves(g_r), jax.tree_util.tree_leaves(g_n)):
        if np.asarray(a).dtype.kind == "f" and np.any(np.asarray(a) != 0):
            assert rel(a, b) < 1e-10


def test_contact_loads_and_adjoint_equal_the_reference(x64):
    """The pour mid-collapse with perturbed velocities and springs (active, sliding, and contact-window
    slots all present), and a periodic box of mixed-radius dumbbells with clipped tension and
    per-sphere damping (the other static branches)."""
    sc = scenes.load(POUR, ["particles.count=40"])
    st = dataclasses.replace(sc.static, kernels="reference")
    s = simulation.advance(paths(sc.static)[1], sc.params, sc.state, 2500)  # a pile forming
    rng = np.random.default_rng(1)
    s = s._replace(
        velocity=s.velocity + 0.3 * rng.standard_normal(s.velocity.shape),
        angular_velocity=s.angular_velocity + 30 * rng.standard_normal(s.velocity.shape),
        pair_shear=s.pair_shear.map(lambda c: c + 3e-4 * rng.standard_normal(c.shape)),
        wall_shear=s.wall_shear.map(lambda c: c + 3e-4 * rng.standard_normal(c.shape)),
    )
    active, near = branch_counts(st, sc.params, s, None)
    assert active >= 50 and near >= 20
    check_loads(st, sc.params, s)

    shape = Shape("cylinder", "dumbbell", 0.01, 0.02, ((0.0, 0.0, -0.005), (0.0, 0.0, 0.004)), (0.005, 0.004), 1)
    size = (0.04, 0.04, 0.06)
    dumb = DemStatic(
        shape,
        12,
        size,
        box_walls(size, faces=("z-",)),
        period=(0.04, 0.04, 0.0),
        clip_tension=True,
        shared_damping=False,
    )
    p = make_params(dt=2e-5)
    g = np.stack(np.meshgrid(np.arange(3), np.arange(2), np.arange(2), indexing="ij"), -1).reshape(-1, 3)
    pos = 0.004 + g * np.array([0.0125, 0.016, 0.011]) + 0.001 * rng.standard_normal((12, 3))
    pos[:, 0] = np.mod(pos[:, 0] - 0.008, 0.04)  # pairs across the periodic face; a compressed, overlapping lattice
    q = rng.standard_normal((12, 4))
    s2 = init_state(dumb, p, pos, q / np.linalg.norm(q, axis=1, keepdims=True), rng.uniform(-0.3, 0.3, (12, 3)))
    s2 = s2._replace(pair_shear=s2.pair_shear.map(lambda c: c + 3e-4 * rng.standard_normal(c.shape)))
    assert branch_counts(dumb, p, s2, None)[0] >= 5  # (the count ignores the periodic images)
    check_loads(dumb, p, s2, seed=2)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_pour_50_steps_equal(dtype, request):
    """50 automatic-Δt steps of a 40-cylinder pour as its pile forms (from 0.15 s on), with list
    rebuilds: the same lists, and float states equal to 1e-10 in float64. In float32 the two paths
    round differently (XLA's fused kernels vs C++), and a forming pile amplifies round-off: each
    float leaf must stay within 10x of the divergence that one ulp in the initial positions causes
    in the reference itself (the chaotic floor; measured 3e-4 relative in the contact forces)."""
    if dtype == "float64":
        request.getfixturevalue("x64")
    sc = scenes.load(POUR, ["particles.count=40"])
    s0 = simulation.advance(sc.static, sc.params, sc.state, 1500)
    ref, nat = paths(sc.static)
    out = [simulation.advance(st, sc.params, s0, 50) for st in (ref, nat)]
    assert int(out[0].pairs.needed[1]) > 20 and not np.array_equal(out[0].pairs.reference, s0.pairs.reference)
    if dtype == "float64":
        assert_states_equal(out[0], out[1], 1e-10)
        return
    eps = np.finfo(np.float32).eps * np.random.default_rng(0).choice([-1.0, 1.0], s0.position.shape)
    nudged = simulation.advance(ref, sc.params, s0._replace(position=s0.position * (1 + eps)), 50)
    for name in ("position", "orientation", "velocity", "angular_velocity", "force", "torque", "contact_force"):
        floor = rel(getattr(out[0], name), getattr(nudged, name))
        assert rel(getattr(out[0], name), getattr(out[1], name)) <= max(10 * floor, 1e-6), name
    for name in ("pair_idx", "pair_segment", "wall_idx", "wall_segment", "error", "step"):
        np.testing.assert_array_equal(getattr(out[0], name), getattr(out[1], name))


def test_batch_with_members_rebuilding_apart_equals_the_reference(x64):
    """Three members that differ in their velocities (each needs its rebuilds at other steps; under
    vmap every member rebuilds when one does, neighbours.batch_any) — the same batch on both paths."""
    sc = scenes.load(POUR, ["particles.count=40"])
    rng = np.random.default_rng(3)
    B = 3
    pb = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), sc.params)
    vel = np.asarray(sc.state.velocity)[None] + rng.uniform(-0.2, 0.2, (B,) + sc.state.velocity.shape)
    out = []
    for st in paths(sc.static):
        sb = model.init_batch(
            st,
            pb,
            jnp.broadcast_to(sc.state.position, (B, 40, 3)),
            jnp.broadcast_to(sc.state.orientation, (B, 40, 4)),
            vel,
        )
        out.append(simulation._chunk(st, True)(sb, pb, np.full(B, 80, np.int32), np.ones(B, bool), jnp.int32(80)))
    assert np.all(np.asarray(out[0].step) == 80)
    assert_states_equal(out[0], out[1], 1e-10)


def test_cell_list_pour_equals_the_reference(x64):
    """From 512 bodies stage 1 is a cell list on both paths (the native one over the centres'
    extent, the reference over the box): 700 spheres of 4 mm with a periodic axis, 300 steps and then
    200 more with rebuilds — the same lists, states equal to 1e-10."""
    over = ["particles.count=700", "particles.shape=sphere", "particles.diameter=0.004", "particles.length=0.004"]
    over += ["particles.template=1-sphere", 'domain.periodic=["y"]', 'domain.walls=["x-","x+","z-"]']
    sc = scenes.load(POUR, over)
    assert model._cell_grid(sc.static) is not None and sc.static.period[1] > 0
    s0 = simulation.advance(sc.static, sc.params, sc.state, 300)
    out = [simulation.advance(st, sc.params, s0, 200) for st in paths(sc.static)]
    assert int(out[0].pairs.needed[0]) > 1000 and not np.array_equal(out[0].pairs.reference, s0.pairs.reference)
    assert_states_equal(out[0], out[1], 1e-10)


def test_rollout_gradient_equals_the_reference(x64):
    """jax.grad of 2<z> after 30 steps of the forming pile with respect to (e, mu_pp, mu_pw, k_n, k_t):
    native (the kernels' adjoints) against reference to 1e-9."""
    sc = scenes.load(POUR, ["particles.count=40"])
    s0 = simulation.advance(sc.static, sc.params, sc.state, 1500)
    names = ("restitution", "friction_pp", "friction_pw", "k_n", "k_t")
    th = {k: getattr(sc.params, k) for k in names}
    grads = []
    for st in paths(sc.static):
        step = model.make_dem_step(st)
        f = lambda t, step=step: (
            G.rollout(step, s0, G.with_params(sc.params, t), 30, checkpoints="all")[0].position[:, 2].mean()
        )
        grads.append(jax.jit(jax.grad(f))(th))
    for k in names:
        assert float(grads[0][k]) != 0.0
        assert abs(float(grads[1][k]) - float(grads[0][k])) <= 1e-9 * abs(float(grads[0][k])), k


@pytest.mark.parametrize(
    "shape,faces,relax,forcing",
    [
        ("cylinder", (("wall", "wall"), ("wall", "wall"), ("inlet", "outlet")), 0.0, "kajishima"),
        ("sphere", (("periodic", "periodic"), ("slip", "slip"), ("periodic", "periodic")), 3e-5, "kajishima"),
        ("cylinder", (("periodic", "periodic"), ("wall", "wall"), ("inlet", "outlet")), 3e-5, "sharpened"),
        ("sphere", (("wall", "wall"), ("periodic", "periodic"), ("inlet", "outlet")), 0.0, "adaptive"),
    ],
)
def test_ibm_stage_equals_the_reference(x64, shape, faces, relax, forcing):
    """The IBM stage (u* + Δt f, F, T) for overlapping particles that reach the walls and the periodic
    faces, with and without the time-consistent forcing, Kajishima's, the sharpened and the adaptive forcing:
    native against reference to 1e-12, and the gradient through it (the kernel's VJP is the
    reference's) equal too."""
    from ibmdem_jax.fluid import FluidStatic
    from ibmdem_jax.fluid.grid import Grid
    from ibmdem_jax.ibm import Geometry, IbmStatic
    from ibmdem_jax.ibm import native_forcing as nf
    from ibmdem_jax.ibm.volume_fraction import FORCINGS

    D, h = 0.01, 0.002
    grid = Grid((20, 10, 24), (h, h, h))
    fluid = FluidStatic(grid, faces)
    ibm = IbmStatic.for_fluid(fluid, Geometry(shape, D, D), 5, relax_dt=relax, **FORCINGS[forcing])
    rng = np.random.default_rng(4)
    pos = jnp.asarray(
        [[0.004, 0.005, 0.01], [0.012, 0.01, 0.012], [0.021, 0.012, 0.02], [0.037, 0.008, 0.045], [0.03, 0.015, 0.003]]
    )  # near walls, across periodic faces, overlapping ramps
    q = rng.standard_normal((5, 4))
    q = jnp.asarray(q / np.linalg.norm(q, axis=1, keepdims=True))
    v, w = jnp.asarray(rng.normal(0, 0.3, (5, 3))), jnp.asarray(rng.normal(0, 30, (5, 3)))
    us = jnp.asarray(rng.normal(0, 1, (3,) + grid.shape))
    p = jnp.asarray(rng.normal(0, 50, grid.shape))
    dt, rho = jnp.asarray(3e-5), jnp.asarray(1.205)
    nu = jnp.asarray(2e-3)  # |û − u_p| Δ / ν spans 0–3 here: the adaptive weight's whole range
    prm = jnp.stack([dt, rho, jnp.asarray(relax if relax else 1.0), nu])
    ref = lambda us, pos, v: nf.reference_forced_velocity(ibm, fluid, us, p, pos, q, v, w, prm)
    nat = lambda us, pos, v: nf.forced_velocity(ibm, fluid, us, p, pos, q, v, w, dt, rho, relax or None, nu)
    a, b = jax.jit(ref)(us, pos, v), jax.jit(nat)(us, pos, v)
    for x, y, base in zip(a, b, (us, 0.0, 0.0)):
        assert float(jnp.max(jnp.abs(x - base))) > 0
        assert float(jnp.max(jnp.abs(x - y))) <= 1e-12 * float(jnp.max(jnp.abs(x - base)))
    loss = lambda f: lambda us, pos, v: sum(jnp.sum(o * o) for o in f(us, pos, v))
    ga, gb = jax.jit(jax.grad(loss(ref), (1, 2)))(us, pos, v), jax.jit(jax.grad(loss(nat), (1, 2)))(us, pos, v)
    for x, y in zip(ga, gb):
        assert rel(x, y) < 1e-10


def test_coupled_bed_equals_the_reference(x64):
    """Ten cylinders poured into a small fluidized bed (d_p/Δ = 5, multirate DEM): 40 coupled steps
    with both kernels on each path — the same gas field, particles and lists to 1e-10."""
    from test_bed import _raw

    out = []
    for k in ("reference", "native"):
        sc = scenes.build(_raw(contact__kernels=k, fluid__kernels=k))
        c = sc.coupled
        from ibmdem_jax.coupling import make_coupled_step

        one = make_coupled_step(c.static)
        step = jax.jit(lambda s, p, one=one: jax.lax.fori_loop(0, 40, lambda i, s: one(s, p), s))
        out.append(step(c.state, c.params))
    assert out[0].fluid.step == 40 and float(jnp.max(jnp.abs(out[0].fluid_force))) > 0
    for la, lb in zip(jax.tree_util.tree_leaves(out[0]), jax.tree_util.tree_leaves(out[1])):
        la, lb = np.asarray(la), np.asarray(lb)
        if la.dtype.kind in "iub":
            np.testing.assert_array_equal(la, lb)
        else:
            assert rel(la, lb) <= 1e-10
