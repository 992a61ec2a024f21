"""Builds the Rust library with cargo and ships it inside the package.

The build step runs `cargo build --release --lib` at the repository root, found from this
file's real path (bindings/python/../..), so a build from a temporary copy still finds it.
LAYERMESH_CARGO_TARGET_DIR, if set, is cargo's target directory (CI points it at the
`target/` already built, so nothing is recompiled). The library is a plain C shared object
loaded with ctypes: the wheel is tagged for this platform but for any CPython 3.
"""
import os
import pathlib
import shutil
import subprocess
import sys

from setuptools import setup
from setuptools.command.build_py import build_py

try:
    from wheel.bdist_wheel import bdist_wheel
except ImportError:  # pragma: no cover
    bdist_wheel = None

HERE = pathlib.Path(os.path.realpath(__file__)).parent
ROOT = HERE.parent.parent
LIBNAME = {"darwin": "liblayermesh.dylib", "win32": "layermesh.dll"}.get(sys.platform, "liblayermesh.so")


def build_library():
    if not (ROOT / "Cargo.toml").is_file():
        sys.exit(f"layermesh: {ROOT}/Cargo.toml not found; build from a layermesh checkout")
    cargo = os.environ.get("CARGO", "cargo")
    env = dict(os.environ)
    target = os.environ.get("LAYERMESH_CARGO_TARGET_DIR")
    cmd = [cargo, "build", "--release", "--lib"]
    if target:
        cmd += ["--target-dir", target]
    target_dir = pathlib.Path(target) if target else ROOT / "target"
    print("layermesh: " + " ".join(cmd) + f"  (in {ROOT})", flush=True)
    subprocess.run(cmd, cwd=ROOT, env=env, check=True)
    lib = target_dir / "release" / LIBNAME
    if not lib.is_file():
        sys.exit(f"layermesh: cargo did not produce {lib}")
    return lib


class BuildPy(build_py):
    def run(self):
        super().run()
        lib = build_library()
        dest = pathlib.Path(self.build_lib) / "layermesh" / LIBNAME
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(lib, dest)


cmdclass = {"build_py": BuildPy}

if bdist_wheel is not None:

    class BdistWheel(bdist_wheel):
        def finalize_options(self):
            super().finalize_options()
            self.root_is_pure = False  # it carries a native library

        def get_tag(self):
            _, _, plat = super().get_tag()
            return "py3", "none", plat

    cmdclass["bdist_wheel"] = BdistWheel

setup(cmdclass=cmdclass)
