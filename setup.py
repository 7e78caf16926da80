"""The one compiled part of ModalCat: fmu_catenary_kernel, the arithmetic of a catenary step
(fmu_catenary/kernel.c). Optional: without a C compiler ``pip install .`` goes on without it
and the numpy code, the kernel's reference, steps instead (docs/performance.md). Everything
else is in pyproject.toml."""
import hashlib
import sys
from pathlib import Path

from setuptools import Extension, setup

SOURCE = "fmu_catenary/kernel.c"
# the module carries its source's digest: fmu_catenary/kernel.py takes it only beside that source
digest = hashlib.sha256(Path(__file__).with_name("fmu_catenary").joinpath("kernel.c").read_bytes()).hexdigest()
flags = [] if sys.platform == "win32" else ["-O3"]
setup(ext_modules=[Extension("fmu_catenary_kernel", [SOURCE], optional=True, extra_compile_args=flags,
                             define_macros=[("KERNEL_SOURCE_SHA256", f'"{digest}"')])])
