"""Unit tests of the gas solver's pieces: transforms, Poisson solvers, boundary kinds, time-step
control and error reporting, the force hook, dtype handling and vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.fft

from ibmdem_jax.errors import Flag, SimulationError
from ibmdem_jax.fluid import (
    FluidStatic,
    check_state,
    dct2,
    divergence_face_to_centre,
    idct2,
    init_state,
    laplacian_centre,
    make_fluid_stages,
    make_fluid_step,
    make_params,
    make_poisson_solver,
    sample_velocity,
    simulate,
)
from ibmdem_jax.fluid.grid import Grid
from ibmdem_jax.validation import gas

PER = ("periodic", "periodic")
WALLS = ("wall", "wall")


@pytest.mark.parametrize("n", [8, 9, 16])
def test_dct2_matches_scipy_and_inverts(n):
    x = np.random.default_rng(n).standard_normal((3, n, 5))
    with jax.enable_x64(True):
        y = dct2(jnp.asarray(x), 1)
        np.testing.assert_allclose(y, scipy.fft.dct(x, type=2, axis=1), atol=1e-12)
        np.testing.assert_allclose(idct2(y, 1), x, atol=1e-13)


@pytest.mark.parametrize(
    "bc",
    [
        (PER, PER, PER),
        (WALLS, PER, ("slip", "slip")),
        (WALLS, WALLS, ("inlet", "outlet")),
        (PER, ("slip", "slip"), ("inlet", "outlet")),
        (("inlet", "outlet"), WALLS, PER),
    ],
)
def test_fast_poisson_is_exact_and_matches_cg(bc):
    grid = Grid((8, 6, 10), (0.1, 0.2, 0.15))
    rhs = np.random.default_rng(0).standard_normal(grid.shape)
    with jax.enable_x64(True):
        st = FluidStatic(grid, bc)
        if st.outlet_axis is None:
            rhs = rhs - rhs.mean()
        phi = make_poisson_solver(st)(jnp.asarray(rhs))
        assert float(jnp.abs(laplacian_centre(phi, st) - rhs).max()) < 1e-10
        st_cg = FluidStatic(grid, bc, pressure_solver="cg", cg_tol=1e-13)
        phi_cg = make_poisson_solver(st_cg)(jnp.asarray(rhs))
        assert float(jnp.abs(phi_cg - phi).max()) < 1e-8 * float(jnp.abs(phi).max())


def test_dense_and_fft_dct_paths_agree(monkeypatch):
    """Short Neumann axes use a dense cosine matrix, long ones the FFT-based DCT: same solution."""
    from ibmdem_jax.fluid import pressure

    grid = Grid((20, 6, 12), (0.1, 0.2, 0.15))
    bc = (("wall", "wall"), ("wall", "wall"), ("inlet", "outlet"))
    rhs = np.random.default_rng(1).standard_normal(grid.shape)
    with jax.enable_x64(True):
        st = FluidStatic(grid, bc)
        dense = make_poisson_solver(st)(jnp.asarray(rhs))
        monkeypatch.setattr(pressure, "DENSE_DCT_MAX", 0)
        fft = make_poisson_solver(st)(jnp.asarray(rhs))
        assert float(jnp.abs(laplacian_centre(fft, st) - rhs).max()) < 1e-10
        assert float(jnp.abs(dense - fft).max()) < 1e-10 * float(jnp.abs(fft).max())


def test_bad_boundary_layouts_are_refused():
    g = Grid((8, 8), (1.0, 1.0))
    for bc in [
        (("periodic", "wall"), WALLS),
        (("outlet", "inlet"), WALLS),
        (("inlet", "wall"), WALLS),
        (("lid", "wall"), WALLS),
    ]:
        with pytest.raises(ValueError):
            FluidStatic(g, bc)


@pytest.mark.parametrize("profile,expected_peak", [("uniform", 1.0), ("parabolic", 2.25), ("jet", 3.0)])
def test_inlet_profiles_conserve_mass(profile, expected_peak):
    """The outflow equals the inflow of each profile (mean = inlet velocity except the jet)."""
    st = FluidStatic(
        Grid((8, 10, 12), (0.1, 0.1, 0.1)), (WALLS, WALLS, ("inlet", "outlet")), inlet_profile=profile, jet_width=0.4
    )
    p = make_params(st, nu=1e-3, inlet_velocity=1.0, jet_velocity=3.0)
    from ibmdem_jax.fluid.boundaries import inlet_profile

    prof = np.asarray(inlet_profile(st, p, jnp.float32))
    assert prof.max() == pytest.approx(expected_peak, rel=0.05)  # peak sampled at cell centres
    if profile != "jet":
        assert prof.mean() == pytest.approx(1.0, rel=1e-6)
    state = simulate(make_fluid_step(st), init_state(st), p, 20, static=st)
    q_out = float(np.asarray(state.u[2, :, :, -1], np.float64).sum())
    assert q_out == pytest.approx(float(prof.sum()), rel=1e-5)
    assert float(jnp.abs(divergence_face_to_centre(state.u, st, p)).max()) * 0.1 < 1e-5


def test_fixed_dt_above_limit_is_refused_before_running():
    st = FluidStatic(Grid((16, 16), (1 / 16, 1 / 16)), (WALLS, WALLS), fixed_dt=True)
    lid = np.zeros((2, 2, 2))
    lid[1, 1, 0] = 1.0
    p = make_params(st, nu=0.01, wall_velocity=lid, dt=0.05)  # CFL = 0.05 * 32 = 1.6
    with pytest.raises(SimulationError, match="above the stable limit"):
        simulate(make_fluid_step(st), init_state(st), p, 10, static=st)
    ok = p._replace(dt=jnp.float32(0.005))
    state = simulate(make_fluid_step(st), init_state(st), ok, 10, static=st)
    assert int(state.error) == 0
    with pytest.raises(SimulationError, match="params.cfl"):
        st2 = FluidStatic(st.grid, st.bc)
        simulate(make_fluid_step(st2), init_state(st2), make_params(st2, nu=0.01, cfl=0.9), 1, static=st2)


def test_unstable_run_stops_naming_step_and_cause():
    """A step above the limit (host check bypassed) blows up; the flags name the first bad step."""
    st = FluidStatic(Grid((16, 16), (1 / 16, 1 / 16)), (WALLS, WALLS), fixed_dt=True)
    lid = np.zeros((2, 2, 2))
    lid[1, 1, 0] = 1.0
    p = make_params(st, nu=0.01, wall_velocity=lid, dt=0.2)
    with pytest.raises(SimulationError, match=r"step 1: .*CFL number above its limit"):
        simulate(make_fluid_step(st), init_state(st), p, 400)  # no static: no host pre-check
    u = np.zeros((2, 16, 16), np.float32)
    u[0, 3, 4] = np.nan
    state = jax.jit(make_fluid_step(FluidStatic(st.grid, st.bc)))(init_state(st, u), make_params(st, nu=0.01))
    assert int(state.error) & Flag.NON_FINITE and int(state.error_step) == 1
    with pytest.raises(SimulationError, match="step 1: non-finite"):
        check_state(state)


def test_force_hook_equals_gravity_and_stages_compose():
    st = FluidStatic(Grid((4, 12), (0.25, 1 / 12)), (PER, WALLS))
    step = jax.jit(make_fluid_step(st))
    pg = make_params(st, nu=0.1, gravity=(2.0, 0.0))
    pf = make_params(st, nu=0.1)
    force = jnp.zeros((2, 4, 12)).at[0].set(2.0)
    a, b = init_state(st), init_state(st)
    for _ in range(5):
        a, b = step(a, pg), step(b, pf, force)
    np.testing.assert_allclose(a.u, b.u, atol=1e-7)
    predict, correct = (jax.jit(f) for f in make_fluid_stages(st))
    c = init_state(st)
    for _ in range(5):
        u_star, R, dt = predict(c, pg)
        c = correct(c, u_star, R, dt, pg)
    np.testing.assert_allclose(a.u, c.u, atol=1e-7)


def test_x64_state_stays_float64():
    with jax.enable_x64(True):
        st = FluidStatic(Grid((8, 8), (0.1, 0.1)), (PER, WALLS))
        p = make_params(st, nu=0.01, gravity=(1.0, 0.0))
        s = jax.jit(make_fluid_step(st))(init_state(st), p)
        assert s.u.dtype == jnp.float64 and s.p.dtype == jnp.float64 and s.t.dtype == jnp.float64


def test_vmap_over_inlet_velocity_matches_loop_one_compile():
    st = FluidStatic(Grid((16, 8), (1 / 8, 1 / 8)), (("inlet", "outlet"), WALLS), fixed_dt=True)
    step = make_fluid_step(st)
    traces = []

    def run(p):
        traces.append(1)
        return jax.lax.fori_loop(0, 10, lambda i, s: step(s, p), init_state(st)).u

    p = make_params(st, nu=0.05, inlet_velocity=1.0, dt=0.01)
    sweep = jnp.array([0.5, 1.0, 1.5])
    batched = jax.jit(jax.vmap(lambda u_in: run(p._replace(inlet_velocity=u_in))))(sweep)
    assert len(traces) == 1
    single = jax.jit(run)
    for i, u_in in enumerate(sweep):
        np.testing.assert_allclose(batched[i], single(p._replace(inlet_velocity=u_in)), atol=1e-6)


def test_wall_layers_grow_from_uniform_inlet():
    """Displacement thickness grows from ~0 at the inlet, no-slip walls hold, wall shear is positive."""
    state, st, p = gas.inlet_channel(re=50.0, t_end=20.0)
    m = gas.inlet_channel_metrics(state, st, p)
    ds = m["delta_star"]
    nx = st.grid.shape[0]
    assert ds[0] < 0.08 and np.all(np.diff(ds[: nx // 4]) > 0)
    # fully developed plane Poiseuille, u/u_c = 4 s (1 - s): displacement thickness H/6 per wall
    assert ds[int(0.85 * nx)] == pytest.approx(1.0 / 6.0, rel=0.03)
    u = np.asarray(state.u[0])
    assert np.all(u[:, 0] > 0) and np.all(u[:, -1] > 0)  # positive shear at both walls


def test_slip_walls_keep_uniform_flow_uniform():
    st = FluidStatic(Grid((8, 16), (0.1, 0.1)), (("slip", "slip"), ("inlet", "outlet")))
    p = make_params(st, nu=1e-3, inlet_velocity=0.7)
    s = simulate(make_fluid_step(st), init_state(st), p, 50, static=st)
    np.testing.assert_allclose(np.asarray(s.u[1]), 0.7, rtol=2e-6)
    np.testing.assert_allclose(np.asarray(s.u[0]), 0.0, atol=1e-6)


def test_outlet_sponge_keeps_plane_means_and_damps_deviations():
    from ibmdem_jax.fluid.boundaries import apply_outlet_sponge

    st = FluidStatic(
        Grid((6, 5, 20), (0.1, 0.1, 0.1)), (WALLS, WALLS, ("inlet", "outlet")), outlet_sponge=0.5, sponge_rate=40.0
    )
    u = jnp.asarray(np.random.default_rng(0).normal(size=(3, 6, 5, 20)), jnp.float32)
    dt = 0.01
    out = np.asarray(apply_outlet_sponge(u, dt, st))
    u = np.asarray(u)
    np.testing.assert_allclose(out.mean(axis=(1, 2)), u.mean(axis=(1, 2)), atol=1e-6)  # plane means kept
    np.testing.assert_array_equal(out[..., :15], u[..., :15])  # below the layer
    dev = lambda a, k: a[:, :, :, k] - a[:, :, :, k].mean(axis=(1, 2), keepdims=True)
    # the top face of u_z is at s = 1: deviations shrink by exp(-sigma_max dt) there
    np.testing.assert_allclose(dev(out, 19)[2], np.exp(-0.4) * dev(u, 19)[2], rtol=1e-5, atol=1e-6)
    # u_x at the top cell centre, s = 0.9: factor exp(-0.81 * 0.4)
    np.testing.assert_allclose(dev(out, 19)[0], np.exp(-0.81 * 0.4) * dev(u, 19)[0], rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="outlet_sponge"):
        FluidStatic(Grid((6, 5, 20), (0.1, 0.1, 0.1)), (WALLS, WALLS, ("inlet", "outlet")), outlet_sponge=1.5)
    with pytest.raises(ValueError, match="outlet"):
        FluidStatic(Grid((6, 20), (0.1, 0.1)), (WALLS, WALLS), outlet_sponge=0.2)


def test_outlet_sponge_stops_backflow_of_a_jet():
    """A 2-D jet (Re 1000) reaching the open outlet sucks gas back in through it (inflow of half the
    jet speed); with the sponge over the top quarter the outlet face keeps flowing out everywhere."""
    worst = {}
    for sponge in (0.0, 0.5):
        st = FluidStatic(
            Grid((32, 64), (1 / 32, 1 / 32)),
            (WALLS, ("inlet", "outlet")),
            inlet_profile="jet",
            jet_width=0.25,
            outlet_sponge=sponge,
            sponge_rate=50.0 if sponge else 0.0,
        )
        p = make_params(st, nu=5e-4, inlet_velocity=0.1, jet_velocity=2.0)
        step, s, w_min = make_fluid_step(st), init_state(st), np.inf
        for _ in range(15):
            s = simulate(step, s, p, 400)
            w_min = min(w_min, float(np.asarray(s.u[1][:, -1]).min()))
        worst[sponge] = w_min
    assert worst[0.0] < -0.5  # backflow without the sponge (the test would be empty otherwise)
    assert worst[0.5] > 0.0


def test_sample_velocity_and_grid_positions():
    g = Grid.from_extent((2.0, 1.0), (8, 4))
    assert g.faces(0)[0] == pytest.approx(0.25) and g.centres(1)[0] == pytest.approx(0.125)
    st = FluidStatic(g, (PER, WALLS))
    u = sample_velocity(st, lambda x, y: (x + 0 * y, 10 * y + 0 * x))
    assert u[0, 0, 0] == pytest.approx(0.25) and u[1, 0, 0] == pytest.approx(2.5)


def test_cg_fallback_step_matches_fast_step():
    """The Krylov path gives the same flow as the exact fast path (bed layout, 20 steps)."""
    grid = Grid((8, 6, 12), (0.1, 0.1, 0.1))
    bc = (WALLS, WALLS, ("inlet", "outlet"))
    out = []
    for solver in ("fast", "cg"):
        st = FluidStatic(grid, bc, pressure_solver=solver, cg_tol=1e-7, inlet_profile="jet", jet_width=0.5)
        p = make_params(st, nu=2e-3, inlet_velocity=0.5, jet_velocity=2.0, gravity=(0, 0, -9.81))
        out.append(simulate(make_fluid_step(st), init_state(st), p, 20, static=st))
    np.testing.assert_allclose(out[1].u, out[0].u, atol=2e-5)
    np.testing.assert_allclose(out[1].p, out[0].p, rtol=1e-4, atol=1e-4 * float(jnp.abs(out[0].p).max()))


def test_gradients_wrt_lid_velocity_and_external_force():
    """Boundary values and the IBM force hook are differentiable: grad vs central differences (x64)."""
    with jax.enable_x64(True):
        st = FluidStatic(Grid((12, 12), (1 / 12, 1 / 12)), (WALLS, WALLS), fixed_dt=True)
        step = make_fluid_step(st)
        shape = (2, 12, 12)
        pattern = jnp.asarray(np.random.default_rng(3).standard_normal(shape))

        @jax.jit
        def ke(lid, amp):
            wv = jnp.zeros((2, 2, 2)).at[1, 1, 0].set(lid)
            p = make_params(st, nu=0.01, dt=0.004)._replace(wall_velocity=wv)
            s = jax.lax.fori_loop(0, 8, lambda i, s: step(s, p, amp * pattern), init_state(st))
            return jnp.sum(s.u**2)

        g_lid, g_amp = jax.grad(ke, argnums=(0, 1))(1.0, 0.5)
        eps = 1e-6
        fd_lid = (ke(1.0 + eps, 0.5) - ke(1.0 - eps, 0.5)) / (2 * eps)
        fd_amp = (ke(1.0, 0.5 + eps) - ke(1.0, 0.5 - eps)) / (2 * eps)
        assert float(g_lid) == pytest.approx(float(fd_lid), rel=1e-6)
        assert float(g_amp) == pytest.approx(float(fd_amp), rel=1e-6)
        assert abs(float(g_lid)) > 1e-3 and abs(float(g_amp)) > 1e-3
