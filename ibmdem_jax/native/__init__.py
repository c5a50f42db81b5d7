"""The native CPU kernels: XLA FFI custom calls compiled from ``*.cc`` here by the package's install.

The library is built by ``setup.py`` (``pip install -e .``, which ``make`` runs) and loaded here with
ctypes; its handlers are registered with XLA once, on first use. :func:`available` says whether the
fast CPU path can run; when the library is missing (a platform without a C++ compiler, a source tree
that was never installed) every kernel falls back to its pure-JAX reference, with one warning.
The pure-JAX code stays the reference and the GPU path (:mod:`ibmdem_jax.dem.native_kernels`, :mod:`ibmdem_jax.ibm.native_forcing`).
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os
import warnings

import jax

HERE = os.path.dirname(os.path.abspath(__file__))
TARGETS = {  # FFI target name -> exported handler symbol
    "ibmdem_dem_contact_fwd": "IbmdemDemContactFwd",
    "ibmdem_dem_contact_bwd": "IbmdemDemContactBwd",
    "ibmdem_dem_neighbours_fwd": "IbmdemDemNeighboursFwd",
    "ibmdem_dem_neighbours_bwd": "IbmdemDemNeighboursBwd",
    "ibmdem_ibm_forcing_fwd": "IbmdemIbmForcingFwd",
}


def library_path() -> str | None:
    found = sorted(glob.glob(os.path.join(HERE, "_kernels*.so")))
    return found[0] if found else None


@functools.lru_cache(maxsize=1)
def _load() -> bool:
    path = library_path()
    if path is None:
        warnings.warn(
            "ibmdem-jax's native CPU kernels are not built (no ibmdem_jax/native/_kernels*.so; "
            "`make install` or `pip install -e .` builds them): using the pure-JAX kernels",
            RuntimeWarning,
            stacklevel=3,
        )
        return False
    lib = ctypes.cdll.LoadLibrary(path)
    for name, symbol in TARGETS.items():
        jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(getattr(lib, symbol)), platform="cpu")
    return True


def available() -> bool:
    """True when the native kernels are built and registered (the fast CPU path can run)."""
    return _load()


def chosen(kernels: str) -> bool:
    """Whether a static's ``kernels`` choice ("auto" | "native" | "reference") runs the native
    kernels: "auto" when they are built; "native" raises in one line when they are not."""
    if kernels == "reference":
        return False
    if kernels == "native" and not available():
        raise RuntimeError("kernels = 'native' but the native kernels are not built (`pip install -e .`)")
    return available()


def require() -> None:
    """Register the kernels, or say in one line why they cannot run (called by every wrapper)."""
    if not _load():
        raise RuntimeError(
            "the native kernels are not built (`pip install -e .` builds them); use kernels = 'reference'"
        )
