"""Build script: maps the repo folders onto the import packages and compiles the Cython kernels.

`framework/` installs as `sparsectl` and `plugins/` as `sparsectl.plugins` (import names that
differ from the folder names, so that the repo root never shadows the installed, compiled package).
"""

from __future__ import annotations

import os

from setuptools import find_packages, setup
from setuptools.command.build_ext import build_ext

HERE = os.path.dirname(os.path.abspath(__file__))


def _packages() -> tuple[list[str], dict[str, str]]:
    packages = ["sparsectl", "sparsectl.plugins"]
    packages += ["sparsectl." + p for p in find_packages("framework")]
    packages += ["sparsectl.plugins." + p for p in find_packages("plugins")]
    return packages, {"sparsectl": "framework", "sparsectl.plugins": "plugins"}


class OptionalOpenMPBuildExt(build_ext):
    """Compile with OpenMP where the compiler supports it, and serially where it does not."""

    def build_extension(self, ext):  # type: ignore[no-untyped-def]
        try:
            super().build_extension(ext)
        except Exception as exc:  # compiler without OpenMP: rebuild the same source serially
            if "-fopenmp" not in ext.extra_compile_args:
                raise
            print(f"warning: OpenMP build of {ext.name} failed ({exc}); building serially")
            ext.extra_compile_args = [a for a in ext.extra_compile_args if a != "-fopenmp"]
            ext.extra_link_args = [a for a in ext.extra_link_args if a != "-fopenmp"]
            ext.define_macros = [m for m in ext.define_macros if m[0] != "SPARSECTL_OPENMP"]
            super().build_extension(ext)


def _extensions() -> list:
    """Every `.pyx` under plugins/ becomes an extension module (OpenMP when available)."""
    pyx = []
    for root, _dirs, files in os.walk(os.path.join(HERE, "plugins")):
        pyx += [os.path.join(root, f) for f in files if f.endswith(".pyx")]
    if not pyx:
        return []
    import numpy
    from Cython.Build import cythonize
    from setuptools import Extension

    exts = []
    for path in sorted(pyx):
        rel = os.path.relpath(path, HERE)
        module = "sparsectl." + os.path.splitext(rel)[0].replace(os.sep, ".")
        exts.append(
            Extension(
                module,
                [rel],
                include_dirs=[numpy.get_include()],
                # no FMA contraction (the default where the ISA has FMA, as on aarch64): the
                # kernels give the same bits on every machine
                extra_compile_args=["-O3", "-ffp-contract=off", "-fopenmp"],
                extra_link_args=["-fopenmp"],
                define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
            )
        )
    return cythonize(exts, language_level=3, quiet=True)


packages, package_dir = _packages()
setup(
    packages=packages,
    package_dir=package_dir,
    ext_modules=_extensions(),
    cmdclass={"build_ext": OptionalOpenMPBuildExt},
)
