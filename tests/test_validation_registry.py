"""The validation registry's tiers: what `ibmdem validate` runs with no arguments is the default tier,
every other case says why it is not in it, and every default case is exercised by a test here."""

import pathlib
import re

import pytest

from ibmdem_jax.validation.registry import TIERS, Metric, case, load_all, quick

TESTS = pathlib.Path(__file__).parent


def test_every_non_default_case_gives_its_reason_and_a_known_tier():
    cases = load_all()
    assert {c.tier for c in cases.values()} <= set(TIERS)
    for c in cases.values():
        assert (c.tier == "default") == (c.reason == ""), c.name
    # the ones the README names as not passing are not in the default set
    for name in ("bed-ergun-1ms", "bed-umf", "meso-umf", "bed-fluid-torque", "bed-spectrum"):
        assert cases[name].tier != "default", name


def test_every_default_case_is_run_by_the_test_suite():
    """A default case is called by a test: by its function (``bed._resume()``), by its quoted name, or as
    one of a group that a test parametrises wholesale (``c.group == "dem"``)."""
    text = "\n".join(p.read_text() for p in TESTS.rglob("test_*.py") if p.name != pathlib.Path(__file__).name)
    names = set(re.findall(r"[\"']([a-z]+(?:-[a-z0-9]+)+)[\"']", text))
    groups = set(re.findall(r"c\.group == [\"'](\w+)[\"']", text))

    def called(c):  # ``meso._ergun(``: the case module's name and the function (or its quick version's)
        fns = [c.fn] + ([c.quick] if c.quick is not None else [])
        return any(f"{f.__module__.rsplit('.', 1)[-1]}.{f.__name__}(" in text for f in fns)

    missing = [
        n
        for n, c in load_all().items()
        if c.tier == "default" and not called(c) and n not in names and c.group not in groups
    ]
    assert not missing, missing


def test_info_metrics_never_fail_and_tiers_need_reasons():
    m = Metric(133.0, 78.7, 0.15, info=True)
    assert m.passed and m.as_dict()["within_tolerance"] is False and m.as_dict()["info"] is True
    with pytest.raises(ValueError, match="needs a reason"):
        case("x-no-reason", "x", "d", tier="slow")
    with pytest.raises(ValueError, match="tier"):
        case("x-bad-tier", "x", "d", tier="sometimes", reason="r")
    with pytest.raises(ValueError, match="no such case"):
        quick("x-not-registered", "d")(lambda: {})


def test_every_quick_version_is_run_by_the_suite_and_its_case_by_the_long_tier():
    """A case with a quick-size version: the quick one runs in ``make test``; the full one stays in a
    test (marked long where it is the slow part)."""
    text = "\n".join(p.read_text() for p in TESTS.rglob("test_*.py") if p.name != pathlib.Path(__file__).name)
    for c in load_all().values():
        if c.quick is not None:
            mod = c.fn.__module__.rsplit(".", 1)[-1]
            assert f"{mod}.{c.quick.__name__}(" in text, c.name
            assert f"{mod}.{c.fn.__name__}(" in text, c.name
            assert c.quick_description, c.name


def test_validate_by_name_prints_each_metric_and_the_wall_time(capsys):
    from ibmdem_jax import cli

    assert cli.main(["validate", "dem-normal-impact"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("PASS dem-normal-impact") and "1 case(s) in" in out and "all passed" in out
