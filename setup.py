"""Build steps of the wheel (the metadata is in pyproject.toml).

* ``build_py`` also builds the FMUs: it runs ``python -m build_tools --out <build_temp>/fmu``
  (the project's normal build, whatever FMUs and platforms it produces) and copies every
  ``fmus/**/*.fmu``, ``*.ssp`` and ``host/`` (the co-simulation master's native loop) into
  the package as ``pyfmu_wrapper/_data/``, plus
  ``fmu_src/`` as ``pyfmu_wrapper/fmu_src/`` (so an installed package can rebuild, e.g. the
  ASan+UBSan variants, into the per-user cache folder).
* ``build_tools`` is installed as the subpackage ``pyfmu_wrapper._build`` (no generic
  top-level package beside pyfmu_wrapper). An editable install (``pip install -e .``, what
  scripts/setup.sh does) is a checkout: it maps ``pyfmu_wrapper`` and ``build_tools`` as
  they are, and the FMUs are built into the checkout's ``build/`` on first use.
* setuptools builds in ``build/setuptools/``, apart from the FMU build folders ``build/lib``,
  ``build/fmus`` ... of ``python -m build_tools``.
* ``bdist_wheel`` tags the wheel ``py3-none-<platform of the build machine>``: the Python code
  is pure and the FMU binaries are loaded through ctypes (no Python ABI), but the wheel carries
  compiled binaries for (at least) the build machine.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import warnings
from pathlib import Path

from setuptools import Distribution, find_packages, setup
from setuptools.command.bdist_wheel import bdist_wheel
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
DATA = Path("pyfmu_wrapper") / "_data"
SOURCES = Path("pyfmu_wrapper") / "fmu_src"


class BuildPyWithFmus(build_py):
    """build_py that also builds the FMUs and adds them, and fmu_src/, as package data."""

    def run(self) -> None:
        super().run()
        if self.editable_mode:       # an editable install is a checkout: FMUs go to build/
            return
        out = Path(self.get_finalized_command("build").build_temp).resolve() / "fmu"
        shutil.rmtree(out, ignore_errors=True)
        subprocess.run([sys.executable, "-m", "build_tools", "--out", str(out)], cwd=HERE,
                       check=True)
        data = Path(self.build_lib) / DATA
        shutil.rmtree(data, ignore_errors=True)
        fmus = sorted((out / "fmus").rglob("*.fmu"))
        if not fmus:
            raise SystemExit(f"setup.py: python -m build_tools built no FMU into {out}")
        # the co-simulation master's native loop (build_tools/host.py), beside the FMUs
        for fmu in [*fmus, *sorted(out.glob("*.ssp")), *sorted((out / "host").glob("*"))]:
            dest = data / fmu.relative_to(out)
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(fmu, dest)
        sources = Path(self.build_lib) / SOURCES
        shutil.rmtree(sources, ignore_errors=True)
        shutil.copytree(HERE / "fmu_src", sources,
                        ignore=shutil.ignore_patterns("__pycache__", "*.o", "*.so"))


class BinaryDistribution(Distribution):
    """Carries platform binaries (inside the FMUs): installed to platlib, wheel not pure."""

    def has_ext_modules(self) -> bool:
        return True


class PlatformWheel(bdist_wheel):
    """A wheel tagged py3-none-<build platform>: pure Python plus platform binaries in FMUs."""

    def get_tag(self) -> tuple[str, str, str]:
        _, _, plat = super().get_tag()
        return "py3", "none", plat


EDITABLE = "editable_wheel" in sys.argv     # setuptools.build_meta.build_editable's command
if EDITABLE:
    # setuptools' InformationOnly notice for every editable install of a flat layout ("be
    # careful with folders in your working directory with the same name as your package"):
    # the checkout's folders are those packages, so it would only repeat on each setup.sh run
    warnings.filterwarnings("ignore", message=r"\s*Editable installation\.", category=UserWarning)
    LAYOUT: dict = {"packages": find_packages(include=["pyfmu_wrapper", "pyfmu_wrapper.*",
                                                       "build_tools"])}
else:
    LAYOUT = {"packages": [*find_packages(include=["pyfmu_wrapper", "pyfmu_wrapper.*"]),
                           "pyfmu_wrapper._build"],
              "package_dir": {"pyfmu_wrapper._build": "build_tools"}}

setup(
    **LAYOUT,
    distclass=BinaryDistribution,
    cmdclass={"build_py": BuildPyWithFmus, "bdist_wheel": PlatformWheel},
    options={"build": {"build_base": str(Path("build") / "setuptools")}},
)
