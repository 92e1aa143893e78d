"""Build of the optional compiled core ``ik_toolkit._core`` (C++17, nanobind; src/core/).

Everything else about the package is in pyproject.toml. The core compiles against the headers
and libraries that the wheels in the build environment ship under the cmeel prefix (Pinocchio
from ``libpinocchio``, Boost.Python from ``cmeel-boost``, ProxQP from ``proxsuite``, Eigen from
``cmeel-eigen``) with Pinocchio's own compile definitions, and links to the same shared
libraries as the ``pin`` wheel at run time. Where no C++ compiler is found or the build fails,
the installation goes on without it and the package runs on its pure-Python path (it says so
in one line at first use). ``IKT_NO_COMPILE=1`` skips the build.
"""

from __future__ import annotations

import os
import shlex
import shutil
import sys
import sysconfig
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent
SOURCES = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "src" / "core").glob("*.cpp"))  # every part of the core

# Pinocchio's compile definitions (lib/cmake/pinocchio/pinocchioTargets.cmake: pinocchio_headers and
# pinocchio_default); PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION takes the algorithms from
# libpinocchio_default.so instead of instantiating them here.
PINOCCHIO_DEFINITIONS = [
    ("BOOST_MPL_LIMIT_LIST_SIZE", "30"),
    ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
    ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None),
    ("BOOST_FUSION_INVOKE_MAX_ARITY", "12"),
    ("PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION", None),
    ("NDEBUG", None),
]


def _say(message: str) -> None:
    print(f"ik_toolkit: {message}", file=sys.stderr, flush=True)


def _cmeel_prefix() -> Path:
    import cmeel

    for path in cmeel.__path__:
        prefix = Path(path).parent / "cmeel.prefix"
        if (prefix / "include" / "pinocchio").is_dir():
            return prefix
    raise RuntimeError("no cmeel prefix with Pinocchio's headers in the build environment")


def _runtime_prefix_lib() -> str:
    """The lib folder of the cmeel prefix of the environment the package is installed into (the
    `pin` wheel's libraries at run time; the build environment's prefix is temporary)."""
    return str(Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "lib")


class OptionalBuildExt(build_ext):
    """Builds the core if it can; never fails the installation."""

    def run(self):
        if os.environ.get("IKT_NO_COMPILE", "") not in ("", "0"):
            _say("IKT_NO_COMPILE is set: the compiled core is not built; the pure-Python path will be used")
            return
        try:
            super().run()
        except Exception as exc:  # (a missing compiler surfaces here on some setuptools versions)
            _say(f"the compiled core was not built ({exc}); the pure-Python path will be used")

    def build_extension(self, ext):
        try:
            self._build(ext)
        except Exception as exc:
            _say(f"the compiled core was not built ({type(exc).__name__}: {exc}); the pure-Python path will be used")

    def _build(self, ext) -> None:
        cxx = shlex.split(os.environ.get("CXX") or sysconfig.get_config_var("CXX") or "c++")
        if not cxx or shutil.which(cxx[0]) is None:
            raise RuntimeError(f"no C++ compiler ({' '.join(cxx) or 'CXX'} not found)")
        import nanobind
        import numpy

        prefix = _cmeel_prefix()
        nb_root = Path(nanobind.source_dir()).parent
        includes = [prefix / "include", prefix / "include" / "eigen3", Path(nanobind.include_dir()),
                    nb_root / "ext" / "robin_map" / "include", Path(numpy.get_include()), Path(sysconfig.get_paths()["include"])]
        defines = [f"-D{k}" if v is None else f"-D{k}={v}" for k, v in PINOCCHIO_DEFINITIONS]
        flags = ["-std=c++17", "-O2", "-fPIC", "-fvisibility=hidden", "-fno-strict-aliasing", "-w"] + defines + [f"-I{p}" for p in includes]
        sources = [ROOT / s for s in SOURCES] + [Path(nanobind.source_dir()) / "nb_combined.cpp"]
        build = Path(self.build_temp) / "ik_toolkit_core"
        build.mkdir(parents=True, exist_ok=True)
        started = time.perf_counter()
        _say(f"compiling the compiled core ({len(sources)} C++ files, about a minute) with {' '.join(cxx)}")

        # An object newer than its source and every header of the core is reused: a developer's
        # `python setup.py build_ext --inplace` recompiles only what changed (pip builds afresh).
        headers = max((h.stat().st_mtime for h in (ROOT / "src" / "core").glob("*.hpp")), default=0.0)

        def compile_one(source: Path) -> Path:
            obj = build / (source.stem + ".o")
            if not obj.exists() or obj.stat().st_mtime < max(source.stat().st_mtime, headers, Path(__file__).stat().st_mtime):
                self.spawn(cxx + flags + ["-c", str(source), "-o", str(obj)])
            return obj

        # Two at a time: a Pinocchio translation unit takes about 1.5 GB and most of a core.
        with ThreadPoolExecutor(max_workers=2) as pool:
            objects = list(pool.map(compile_one, sources))
        target = Path(self.get_ext_fullpath(ext.name))
        target.parent.mkdir(parents=True, exist_ok=True)
        runtime_lib = _runtime_prefix_lib()
        self.spawn(cxx + ["-shared", "-o", str(target)] + [str(o) for o in objects] +
                   [f"-L{prefix / 'lib'}", "-lpinocchio_default", "-lpinocchio_collision", "-lcoal", f"-lboost_python{sys.version_info[0]}{sys.version_info[1]}",
                    f"-Wl,-rpath,{runtime_lib}"])
        _say(f"compiled core built in {time.perf_counter() - started:.0f} s: {target.name}")


setup(ext_modules=[Extension("ik_toolkit._core", sources=[])], cmdclass={"build_ext": OptionalBuildExt})
