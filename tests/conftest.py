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
