"""Every DEM validation case (``ibmdem validate``) must pass: each compares with an analytic or
published reference (shared/VALIDATION.md) at the tolerance it states."""

import pytest

from ibmdem_jax.validation import load_all, run_case

DEM_CASES = sorted(n for n, c in load_all().items() if c.group == "dem")
SLOW = {"dem-resting-bed", "dem-energy-box", "dem-gradients", "dem-integrator-order"}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in DEM_CASES])
def test_dem_case(name):
    res = run_case(name)
    failed = {k: m for k, m in res["metrics"].items() if not m["passed"]}
    assert not failed, f"{name}: {failed}"


def test_dem_cases_registered():
    expected = {
        "dem-normal-impact",
        "dem-cylinder-face-impact",
        "dem-oblique-impact",
        "dem-torque-free-cylinder",
        "dem-static-friction",
        "dem-gradients",
        "dem-energy-box",
        "dem-resting-bed",
        "dem-extreme",
        "dem-integrator-order",
        "dem-clipped-tension",
    }
    assert expected <= set(DEM_CASES)
