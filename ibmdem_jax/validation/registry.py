"""Registry of named validation cases run by ``ibmdem validate`` and by the test suite.

A case is a function returning ``{metric_name: Metric}``; each metric compares a measured value with
a published or analytic reference (see ``shared/VALIDATION.md``) at a stated tolerance. Tests call
the same functions, so the CLI and CI check the same numbers.
"""
from __future__ import annotations

import dataclasses
import importlib
import time
from typing import Callable

# modules that register cases; imported lazily so `ibmdem --help` stays fast
CASE_MODULES = ("ibmdem_jax.validation.dem", "ibmdem_jax.validation.gas", "ibmdem_jax.validation.ibm",
                "ibmdem_jax.validation.bed", "ibmdem_jax.validation.meso")


@dataclasses.dataclass(frozen=True)
class Metric:
    value: float
    reference: float
    tolerance: float
    relative: bool = True

    @property
    def error(self) -> float:
        err = abs(self.value - self.reference)
        return err / abs(self.reference) if self.relative and self.reference != 0 else err

    @property
    def passed(self) -> bool:
        return bool(self.error <= self.tolerance)

    def as_dict(self) -> dict:
        return {"value": float(self.value), "reference": float(self.reference),
                "tolerance": float(self.tolerance),
                "tolerance_kind": "relative" if self.relative else "absolute",
                "passed": self.passed}


def assert_passed(metrics: dict) -> None:
    """Raise AssertionError naming every failed metric (what the tests call on a case's result)."""
    failed = {k: m.as_dict() for k, m in metrics.items() if not m.passed}
    assert not failed, failed


def bound(value: float, upper: float) -> Metric:
    """A metric that passes when ``value <= upper`` (reference 0, absolute tolerance ``upper``)."""
    return Metric(float(value), 0.0, float(upper), relative=False)


@dataclasses.dataclass(frozen=True)
class Case:
    name: str
    group: str
    description: str
    fn: Callable[[], dict[str, Metric]]


CASES: dict[str, Case] = {}


def case(name: str, group: str, description: str):
    """Decorator registering a validation case under ``name``."""
    def deco(fn):
        if name in CASES:
            raise ValueError(f"validation case {name!r} registered twice")
        CASES[name] = Case(name, group, description, fn)
        return fn
    return deco


def load_all() -> dict[str, Case]:
    for mod in CASE_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:  # a group not built yet
            if exc.name != mod:
                raise
    return CASES


def run_case(name: str) -> dict:
    """Run one case; returns the JSON object of DESIGN §5."""
    cases = load_all()
    if name not in cases:
        raise KeyError(f"unknown validation case {name!r}; known: {', '.join(sorted(cases))}")
    t0 = time.perf_counter()
    metrics = cases[name].fn()
    runtime = time.perf_counter() - t0
    out = {k: m.as_dict() for k, m in metrics.items()}
    return {"case": name, "passed": all(m["passed"] for m in out.values()),
            "runtime_s": round(runtime, 3), "metrics": out}
