"""The gas validation cases of ``ibmdem validate``, run as tests (every metric must pass)."""

import pytest

from ibmdem_jax.validation import assert_passed, gas


def test_projection_divergence_round_off_f32_and_x64():
    assert_passed(gas.projection_case())


def test_periodic_momentum_conserved():
    assert_passed(gas.periodic_momentum_case())


def test_hydrostatic_with_outlet():
    assert_passed(gas.hydrostatic_case())


def test_inlet_outlet_channel():
    assert_passed(gas.inlet_outlet_case())


@pytest.mark.slow
def test_poiseuille_channel_and_duct():
    assert_passed(gas.poiseuille_case())


@pytest.mark.slow
def test_taylor_green_order():
    assert_passed(gas.taylor_green_case())


@pytest.mark.slow
def test_cavity_re100_ghia():
    assert_passed(gas.cavity_re100_case())


@pytest.mark.slow
def test_gradients_vs_finite_differences():
    assert_passed(gas.gradients_case())
