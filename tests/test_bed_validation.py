"""The fluidized-bed validation cases that pass at CPU resolutions (``ibmdem validate bed-*``).

Run by ``make test``: bed-ergun-viscous at its quick size (0.5 s of gas, ≈ 22 s) and bed-resume (≈ 15 s),
the default tier. Marked ``long`` (``make test-long``): bed-ergun-viscous at full size, and the slow tier's
bed-weight-balance (≈ 8–15 min: a 2 s bed run). Not run
here (``ibmdem validate NAME``): bed-ergun-1ms and bed-umf (tier "contradicted": compared with the
body-fitted OpenFOAM reference of the same packing, Ergun / Wen–Yu printed as information),
bed-spectrum (slow, 40 min) and bed-fluid-torque (not met, 40 min).
"""

import pytest

from ibmdem_jax.validation import assert_passed, bed


@pytest.mark.slow
def test_frozen_packing_matches_ergun_in_the_viscous_regime_quick():
    assert_passed(bed._ergun_viscous_quick())


@pytest.mark.slow
@pytest.mark.long
def test_frozen_packing_matches_ergun_in_the_viscous_regime():
    assert_passed(bed._ergun_viscous())


@pytest.mark.slow
def test_bed_resume_is_exact():
    assert_passed(bed._resume())


@pytest.mark.slow
@pytest.mark.long
def test_fluidized_bed_carries_its_weight():
    assert_passed(bed._weight_balance())
