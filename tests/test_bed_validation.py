"""The fluidized-bed validation cases that pass at CPU resolutions (``ibmdem validate bed-*``).

Run here: bed-ergun-viscous (≈ 1 min), bed-resume (≈ 1 min), bed-weight-balance (≈ 9 min: a 2 s bed run). Not run
here (reported by ``ibmdem validate`` and in the README): bed-ergun-1ms and bed-umf (not met: the
frozen packing's inertial resistance converges to ≈ 2× Ergun's, as a body-fitted solution of the
same packing does), bed-spectrum and bed-fluid-torque
(40 min each on 2 cores).
"""
import pytest

from ibmdem_jax.validation import assert_passed, bed


@pytest.mark.slow
def test_frozen_packing_matches_ergun_in_the_viscous_regime():
    assert_passed(bed._ergun_viscous())


@pytest.mark.slow
def test_bed_resume_is_exact():
    assert_passed(bed._resume())


@pytest.mark.slow
def test_fluidized_bed_carries_its_weight():
    assert_passed(bed._weight_balance())
