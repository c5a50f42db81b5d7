"""Immersed boundary: unit checks and the ``ibmdem validate ibm-*`` cases (every metric must pass)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ibmdem_jax.fluid.grid import Grid
from ibmdem_jax.ibm import Geometry, IbmStatic
from ibmdem_jax.studies.fixed_particle import Channel, initial_states, run_history
from ibmdem_jax.validation import assert_passed, ibm


def test_cylinder_signed_distance_exact_at_known_points():
    g = Geometry("cylinder", 1.0, 2.0)  # R = 0.5, half length 1
    pts = np.array([[0, 0, 0], [0.5, 0, 0], [0, 0, 1.0], [1.5, 0, 0], [0, 0, 3.0], [1.5, 0, 2.0], [0.2, 0, 0.1]])
    ref = np.array([-0.5, 0.0, 0.0, 1.0, 2.0, np.hypot(1.0, 1.0), -0.3])
    d = g.signed_distance(*jnp.asarray(pts.T, jnp.float32))
    np.testing.assert_allclose(np.asarray(d), ref, atol=1e-6)
    # the gradient is finite on the axis and on the rim
    grad = jax.grad(lambda p: g.signed_distance(p[0], p[1], p[2]))
    for p in ([0.0, 0.0, 0.3], [0.5, 0.0, 1.0]):
        assert np.all(np.isfinite(np.asarray(grad(jnp.asarray(p)))))


def test_bad_ibm_settings_name_the_setting():
    grid = Grid((8, 8, 8), (0.1,) * 3)
    with pytest.raises(ValueError, match="ramp"):
        IbmStatic(grid, (False,) * 3, Geometry("sphere", 0.5), 1, ramp=10.0)
    with pytest.raises(ValueError, match="uniform spacing"):
        IbmStatic(Grid((8, 8, 8), (0.1, 0.1, 0.2)), (False,) * 3, Geometry("sphere", 0.5), 1)
    with pytest.raises(ValueError, match="shape"):
        Geometry("cube", 1.0)
    with pytest.raises(ValueError, match="sharpness"):
        IbmStatic(grid, (False,) * 3, Geometry("sphere", 0.5), 1, sharpness=2.5)
    with pytest.raises(ValueError, match="retraction"):
        IbmStatic(grid, (False,) * 3, Geometry("sphere", 0.5), 1, retraction=-0.1)
    from ibmdem_jax.scene import schema

    with pytest.raises(
        schema.SceneError, match="fluid.ibm: 'bogus' is not allowed; one of 'kajishima', 'sharpened', 'adaptive'"
    ):
        schema.check_value("fluid.ibm", schema.SCHEMA["fluid"]["ibm"], "bogus")


def test_no_fluid_torque_switch_drops_torque_statically():
    ch = Channel(5, 20.0, "cylinder", width=3.0, length=4.0, upstream=2.0)
    static, params = ch.build()
    q = np.array([np.cos(0.3), np.sin(0.3), 0.0, 0.0])
    s0 = initial_states(ch, static, params, [(0.1, 0.2, 0.3)], orientation=q)
    _, _, _, torque, _, _ = run_history(static, params, s0, 0.5)
    assert np.abs(torque).max() > 1e-3  # an inclined cylinder feels a torque
    off = dataclasses.replace(static, ibm=dataclasses.replace(static.ibm, fluid_torque=False))
    _, _, _, torque0, _, _ = run_history(off, params, s0, 0.5)
    assert np.abs(torque0).max() == 0.0


def test_volume_conservation_and_smoothness():
    assert_passed(ibm._volume())


def test_momentum_balance():
    assert_passed(ibm._momentum_balance())


def test_gradients_match_finite_differences():
    assert_passed(ibm._gradients())


@pytest.mark.slow
@pytest.mark.long
def test_sphere_drag_re20():
    assert_passed(ibm._drag20())


@pytest.mark.slow
@pytest.mark.long
def test_sphere_drag_re100():
    assert_passed(ibm._drag100())


@pytest.mark.slow
def test_sphere_drag_re300_quick():
    assert_passed(ibm._drag300_quick())


@pytest.mark.slow
@pytest.mark.long
def test_sphere_drag_re300():
    assert_passed(ibm._drag300())


@pytest.mark.slow
@pytest.mark.long
def test_sphere_packing_re10():
    assert_passed(ibm._packing10())


@pytest.mark.slow
def test_rotating_sphere_torque_quick():
    assert_passed(ibm._rotating_quick())


@pytest.mark.slow
@pytest.mark.long
def test_rotating_sphere_torque():
    assert_passed(ibm._rotating())


@pytest.mark.slow
def test_settling_heavy_quick():
    assert_passed(ibm._settle_heavy_quick())


@pytest.mark.slow
@pytest.mark.long
def test_settling_heavy():
    assert_passed(ibm._settle_heavy())


@pytest.mark.slow
def test_settling_liquid():
    assert_passed(ibm._settle_liquid())


def test_time_consistent_forcing_reduces_to_kajishima_at_the_reference_step():
    from ibmdem_jax.ibm.forcing import share_factor

    grid = Grid((8, 8, 8), (0.1,) * 3)
    classic = IbmStatic(grid, (False,) * 3, Geometry("sphere", 0.5), 2)
    relax = dataclasses.replace(classic, relax_dt=1e-3)
    A = jnp.asarray([0.0, 0.2, 0.5, 0.9, 1.0, 1.4])
    np.testing.assert_allclose(
        np.asarray(share_factor(relax, A, 1e-3) * A), np.asarray(share_factor(classic, A, 1e-3) * A), atol=1e-5
    )
    # a 4x smaller step relaxes each partial cell by 1 - (1 - α)^(1/4) < α; solid cells stay solid
    beta = np.asarray(share_factor(relax, A, 2.5e-4) * A)
    np.testing.assert_allclose(beta[1:4], 1 - (1 - np.asarray(A[1:4])) ** 0.25, rtol=1e-5)
    np.testing.assert_allclose(beta[4:], 1.0, rtol=1e-6)


def test_stokes_arrays_adaptive_forcing():
    assert_passed(ibm._stokes_arrays())


def test_adaptive_forcing_keeps_the_dense_packing():
    assert_passed(ibm._adaptive_frozen_packing())
