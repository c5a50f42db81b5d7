"""Shared test settings: headless plotting; the library itself sets no global jax config.

Each test module's compiled XLA programs are released when the module ends (``jax.clear_caches``):
a whole ``make test`` process otherwise keeps every program it ever compiled — thousands, with
eager jnp ops — and each holds a few memory mappings (3.3 per small program, measured; the kernel
allows 65,530 per process). A fresh-clone run on 2026-12-15 died with SIGSEGV inside XLA's compiler
in its 122nd test, which passes alone; releasing the programs between modules is the mitigation
(module-scoped fixtures are unaffected: a module's programs live until it ends)."""

import gc
import os

os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    yield
    jax.clear_caches()
    gc.collect()


# IBMDEM_COMPILE_STATS=1: per test, the seconds spent tracing, lowering and compiling XLA programs
# (jax.monitoring's compile events), summed and printed at the end: what a test's time is made of.
if os.environ.get("IBMDEM_COMPILE_STATS"):
    import collections

    import jax.monitoring

    _COMPILE: collections.Counter = collections.Counter()
    _CURRENT = ["(collection)"]
    _EVENTS = (
        "/jax/core/compile/backend_compile_duration",
        "/jax/core/compile/jaxpr_to_mlir_module_duration",
        "/jax/core/compile/jaxpr_trace_duration",
    )

    _BY_EVENT: collections.Counter = collections.Counter()

    def _on_duration(event, duration, **_):
        if event in _EVENTS:
            _COMPILE[_CURRENT[0]] += duration
            _BY_EVENT[event.rsplit("/", 1)[-1]] += duration

    jax.monitoring.register_event_duration_secs_listener(_on_duration)

    @pytest.fixture(autouse=True)
    def _compile_clock(request):
        _CURRENT[0] = request.node.nodeid
        yield

    def pytest_terminal_summary(terminalreporter):
        total = sum(_COMPILE.values())
        parts = ", ".join(f"{k} {v:.0f} s" for k, v in _BY_EVENT.items())
        terminalreporter.write_line(f"compile (trace + lower + XLA): {total:.0f} s in all ({parts}); the 25 largest:")
        for k, v in _COMPILE.most_common(25):
            terminalreporter.write_line(f"{v:8.1f} s  {k}")
