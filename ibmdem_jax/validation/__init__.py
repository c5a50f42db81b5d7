"""Validation cases against published and analytic references (``ibmdem validate``)."""

from .registry import CASES, Case, Metric, assert_passed, bound, case, load_all, quick, run_case

__all__ = ["CASES", "Case", "Metric", "assert_passed", "bound", "case", "load_all", "quick", "run_case"]
