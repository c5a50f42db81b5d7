"""The JSON envelope every benchmark prints (DESIGN §5): ``{"case", "device", "runtime_s", "metrics"}``."""

from __future__ import annotations

import os
import platform
import time

import jax


def device() -> str:
    """The JAX device the benchmark ran on, e.g. ``cpu:x86_64 x2`` or ``gpu:NVIDIA H100 ...``."""
    d = jax.devices()[0]
    kind = getattr(d, "device_kind", "") if d.platform != "cpu" else (platform.processor() or platform.machine())
    return f"{d.platform}:{kind} x{os.cpu_count()}" if d.platform == "cpu" else f"{d.platform}:{kind}"


def result(case: str, metrics: dict, t_start: float) -> dict:
    """The benchmark's result object; ``metrics`` maps name -> {"value", "unit"}."""
    return {"case": case, "device": device(), "runtime_s": round(time.perf_counter() - t_start, 2), "metrics": metrics}
