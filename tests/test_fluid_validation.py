"""The gas validation cases of ``ibmdem validate``, run as tests (every metric must pass)."""
import pytest

from ibmdem_jax.validation import gas


def _assert_passed(metrics):
    failed = {k: m.as_dict() for k, m in metrics.items() if not m.passed}
    assert not failed, failed


def test_projection_divergence_round_off_f32_and_x64():
    _assert_passed(gas.projection_case())


def test_periodic_momentum_conserved():
    _assert_passed(gas.periodic_momentum_case())


def test_hydrostatic_with_outlet():
    _assert_passed(gas.hydrostatic_case())


def test_inlet_outlet_channel():
    _assert_passed(gas.inlet_outlet_case())


@pytest.mark.slow
def test_poiseuille_channel_and_duct():
    _assert_passed(gas.poiseuille_case())


@pytest.mark.slow
def test_taylor_green_order():
    _assert_passed(gas.taylor_green_case())


@pytest.mark.slow
def test_cavity_re100_ghia():
    _assert_passed(gas.cavity_re100_case())


@pytest.mark.slow
def test_gradients_vs_finite_differences():
    _assert_passed(gas.gradients_case())
