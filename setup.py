"""Builds the native CPU kernels (XLA FFI custom calls, ``ibmdem_jax/native/*.cc``) with the package.

The kernels are a plain shared library loaded with ctypes (no Python C API): the FFI headers come
from the jaxlib that pip puts into the build environment (``[build-system] requires``). Everything
else about the package is in pyproject.toml.
"""

import importlib.util
import os

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


def _jaxlib_include() -> str:
    spec = importlib.util.find_spec("jaxlib")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("building ibmdem-jax's native kernels needs jaxlib (its XLA FFI headers)")
    return os.path.join(list(spec.submodule_search_locations)[0], "include")


class BuildKernels(build_ext):
    def build_extensions(self):
        for ext in self.extensions:
            ext.include_dirs.append(_jaxlib_include())
        super().build_extensions()

    def get_export_symbols(self, ext):  # a plain library: no PyInit_ symbol to export
        return []


KERNELS = Extension(
    "ibmdem_jax.native._kernels",
    sources=["ibmdem_jax/native/dem_contact.cc", "ibmdem_jax/native/dem_neighbours.cc", "ibmdem_jax/native/ibm.cc"],
    depends=["ibmdem_jax/native/common.h"],
    language="c++",
    extra_compile_args=[
        "-std=c++17",
        "-O3",
        "-march=native",
        "-ffp-contract=fast",
        "-fno-math-errno",
        "-fno-trapping-math",
    ],
)

setup(ext_modules=[KERNELS], cmdclass={"build_ext": BuildKernels})
