"""The build step of the dsnet wheel: builds libdsnet with cargo and puts it inside the package.

Everything declarative is in pyproject.toml; this file adds two commands:

- ``build_py`` also builds the C library (``cargo build --release --lib --features allocator-hook``
  in the repository two levels up, into ``$CARGO_TARGET_DIR`` or the repository's ``target/``) and
  copies ``libdsnet.so`` next to the package's modules, where :mod:`dsnet._library` looks first.
  ``DSNET_WHEEL_LIBRARY=/path/to/libdsnet.so`` bundles that file instead of building. An editable
  install (``pip install -e``) bundles nothing: the binding then finds the repository's build.
- ``bdist_wheel`` tags the wheel ``py3-none-<platform>``: the library is native code, but it does
  not use the Python C API (the binding is ctypes), so one wheel serves every Python 3.

Build from the repository checkout (``pip install bindings/python``, ``pip wheel bindings/python``):
an sdist has no Rust sources to build from.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from setuptools import Distribution, setup
from setuptools.command.build_py import build_py

try:
    from setuptools.command.bdist_wheel import bdist_wheel
except ImportError:  # setuptools < 70.1
    from wheel.bdist_wheel import bdist_wheel

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent


def library_file_name() -> str:
    if sys.platform == "darwin":
        return "libdsnet.dylib"
    if sys.platform == "win32":
        return "dsnet.dll"
    return "libdsnet.so"


def build_library() -> Path:
    """The library file to bundle: ``$DSNET_WHEEL_LIBRARY``, else a fresh cargo release build."""
    given = os.environ.get("DSNET_WHEEL_LIBRARY")
    if given:
        path = Path(given)
        if not path.is_file():
            raise SystemExit(f"DSNET_WHEEL_LIBRARY={given} is not a file")
        return path
    manifest = REPO / "Cargo.toml"
    if not manifest.is_file():
        raise SystemExit(
            f"{manifest} not found: build the dsnet wheel from the libdsnet repository "
            "(pip install bindings/python), or set DSNET_WHEEL_LIBRARY to a built libdsnet"
        )
    cargo = os.environ.get("CARGO", "cargo")
    if shutil.which(cargo) is None:
        raise SystemExit("cargo not found: the dsnet wheel builds libdsnet from source (install a Rust toolchain)")
    cmd = [cargo, "build", "--release", "--lib", "--features", "allocator-hook", "--manifest-path", str(manifest)]
    print("building libdsnet:", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)
    target = Path(os.environ.get("CARGO_TARGET_DIR") or REPO / "target")
    if not target.is_absolute():
        target = REPO / target
    path = target / "release" / library_file_name()
    if not path.is_file():
        raise SystemExit(f"cargo build finished but {path} does not exist")
    return path


class build_py_with_library(build_py):
    """build_py, plus the bundled library (not for editable installs)."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        library = build_library()
        dest = Path(self.build_lib) / "dsnet" / library_file_name()
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(library, dest)
        os.chmod(dest, 0o755)


class BinaryDistribution(Distribution):
    """Native content: the wheel's files go to platlib (where auditwheel and installers expect a
    shared library), not purelib."""

    def has_ext_modules(self):
        return True


class bdist_wheel_platform(bdist_wheel):
    """A platform wheel for any Python 3: ``py3-none-<platform>``."""

    def finalize_options(self):
        super().finalize_options()
        self.root_is_pure = False

    def get_tag(self):
        _, _, platform = super().get_tag()
        return "py3", "none", platform


setup(distclass=BinaryDistribution, cmdclass={"build_py": build_py_with_library, "bdist_wheel": bdist_wheel_platform})
