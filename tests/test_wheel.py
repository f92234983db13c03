"""The distribution: the sdist carries fmu_src/ and build_tools/, building the wheel builds the
FMUs and ships them as package data, and the installed wheel runs its verbs from a folder
outside the checkout without building anything (docs/installation.md).

The slow tests build an sdist of a copy of the checkout with the pinned setuptools of
``[build-system] requires``, then the wheel from that sdist with ``pip wheel`` in build
isolation (as ``pip install .`` does), and install it with ``--no-deps`` into a fresh venv
whose third-party packages come from this interpreter's site-packages through PYTHONPATH
(no ``.pth`` file there is read, so neither this checkout nor an editable install of it can
be imported by the installed package)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest

from pyfmu_wrapper import fmus

REPO = Path(__file__).resolve().parent.parent
# this interpreter's third-party packages (fmpy, numpy, ...), for PYTHONPATH
SITE = os.pathsep.join(dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib")))
PLATFORM_TAG = sysconfig.get_platform().replace("-", "_").replace(".", "_")
COPY_IGNORE = shutil.ignore_patterns(".git", "build", ".venv", "out", "__pycache__",
                                     "*.egg-info", ".pytest_cache", ".ruff_cache",
                                     "dask-worker-space", "*.fmu")


@dataclass
class Dist:
    """The built sdist and wheel, and a venv with the wheel installed."""

    sdist: Path
    wheel: Path
    venv: Path
    site: Path          # the venv's site-packages
    env: dict[str, str]  # environment for running the installed package


def _run(cmd: list[str], cwd: Path, env: dict[str, str] | None = None,
         timeout: float = 900) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, (f"{' '.join(cmd)} failed ({proc.returncode}):\n"
                                  f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYFMU_BUILD_DIR", "VIRTUAL_ENV")}
    env.update(extra)
    return env


@pytest.fixture(scope="module")
def dist(tmp_path_factory: pytest.TempPathFactory) -> Dist:
    root = tmp_path_factory.mktemp("dist")
    src = root / "src"
    shutil.copytree(REPO, src, ignore=COPY_IGNORE)
    out = root / "out"
    out.mkdir()

    # sdist with the pinned setuptools of [build-system] requires, in a venv of its own
    requires = tomllib.loads((REPO / "pyproject.toml").read_text())["build-system"]["requires"]
    setuptools_req = next(r for r in requires if r.startswith("setuptools"))
    backend = root / "backend"
    _run([sys.executable, "-m", "venv", "--without-pip", str(backend)], cwd=root)
    backend_site = next((backend / "lib").glob("python3*/site-packages"))
    env = _clean_env(PYTHONPATH=SITE)
    _run([str(backend / "bin" / "python"), "-m", "pip", "install", "-q", "--no-deps",
          "--target", str(backend_site), "--upgrade", setuptools_req], cwd=root, env=env)
    env_backend = _clean_env(PYTHONPATH=f"{backend_site}{os.pathsep}{SITE}")
    _run([str(backend / "bin" / "python"), "-c",
          "import sys; from setuptools import build_meta; build_meta.build_sdist(sys.argv[1])",
          str(out)], cwd=src, env=env_backend)
    sdist = next(out.glob("pyfmu_wrapper-*.tar.gz"))

    # the wheel from the sdist, with build isolation (the pinned build requirements)
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(out), str(sdist)],
         cwd=root, env=_clean_env())
    wheel = next(out.glob("pyfmu_wrapper-*.whl"))

    venv = root / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=root)
    site = next((venv / "lib").glob("python3*/site-packages"))
    run_env = _clean_env(PYTHONPATH=SITE, XDG_CACHE_HOME=str(root / "cache"),
                         MPLCONFIGDIR=str(root / "mpl"))
    _run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--no-deps",
          "--no-index", str(wheel)], cwd=root, env=run_env)
    return Dist(sdist, wheel, venv, site, run_env)


@pytest.mark.slow
def test_sdist_carries_the_model_sources_and_the_builder(dist: Dist) -> None:
    with tarfile.open(dist.sdist) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    models = [d.name for d in (REPO / "fmu_src").iterdir() if (d / "variables.toml").is_file()]
    assert len(models) >= 5
    for m in models:
        assert f"fmu_src/{m}/variables.toml" in names
        assert f"fmu_src/{m}/model.c" in names
    for f in (REPO / "build_tools").glob("*.py"):
        assert f"build_tools/{f.name}" in names
    assert {"setup.py", "pyproject.toml", "README.md"} <= names
    assert not [n for n in names if n.startswith("build/") or n.endswith((".so", ".fmu"))]


@pytest.mark.slow
def test_wheel_ships_the_fmus_and_nothing_at_its_root(dist: Dist) -> None:
    assert dist.wheel.name.endswith(f"-py3-none-{PLATFORM_TAG}.whl"), dist.wheel.name
    with zipfile.ZipFile(dist.wheel) as z:
        names = z.namelist()
        wheel_meta = z.read(next(n for n in names if n.endswith(".dist-info/WHEEL"))).decode()
        top_level = z.read(next(n for n in names if n.endswith("top_level.txt"))).decode()
        expected = [f"pyfmu_wrapper/_data/fmus/{i}.fmu" for i in fmus.FMU_IDS]
        expected += [f"pyfmu_wrapper/_data/fmus/fmi3/{i}.fmu" for i in fmus.FMU_IDS]
        for name in expected:
            assert name in names, f"{name} missing from {dist.wheel.name}"
            with zipfile.ZipFile(z.open(name)) as fmu:
                identifier = Path(name).stem
                libs = [n for n in fmu.namelist() if n.startswith("binaries/")
                        and Path(n).name == f"{identifier}.so"]
                assert libs, f"{name} has no binaries/<platform>/{identifier}.so"
                assert f'modelName="{identifier}"' in fmu.read("modelDescription.xml").decode()
    assert "Root-Is-Purelib: false" in wheel_meta
    assert top_level.split() == ["pyfmu_wrapper"]
    roots = {n.split("/", 1)[0] for n in names}
    assert roots == {"pyfmu_wrapper", dist.wheel.name.split("-py3")[0] + ".dist-info"}, roots
    libs = [n for n in names if n.endswith(".so")]
    assert libs == ["pyfmu_wrapper/_data/host/pyfmu_cosim_kernel.so"], \
        f"shared libraries outside an FMU other than the co-simulation loop: {libs}"
    assert not [n for n in names if n.startswith("pyfmu_wrapper/build")]
    assert "pyfmu_wrapper/_build/__main__.py" in names
    assert "pyfmu_wrapper/fmu_src/cvt_controller/ratio_table.json" in names


@pytest.mark.slow
def test_installed_wheel_runs_a_verb_outside_the_checkout(dist: Dist, tmp_path: Path) -> None:
    installed = sorted(p.name for p in dist.site.iterdir() if p.name != "__pycache__")
    assert installed == ["pyfmu_wrapper", "pyfmu_wrapper-0.1.0.dist-info"], installed
    probe = _run([str(dist.venv / "bin" / "python"), "-c",
                  "import importlib.util, json, pyfmu_wrapper.fmus as f, "
                  "pyfmu_wrapper.cosim_kernel as k; print(json.dumps("
                  "[f.__file__, str(f.build_dir()), f.build_tools().__name__, f.in_checkout(),"
                  " importlib.util.find_spec('build_tools') is None, str(k.library_path()),"
                  " k.unavailable_reason()]))"],
                 cwd=tmp_path, env=dist.env)
    module, where, builder, checkout, no_top_level, kernel, why = json.loads(probe.stdout)
    # the shipped native co-simulation loop is the one in use
    assert Path(kernel).parent == dist.site / "pyfmu_wrapper" / "_data" / "host"
    assert why is None, why
    assert Path(module).is_relative_to(dist.site)
    assert Path(where) == dist.site / "pyfmu_wrapper" / "_data"
    assert builder == "pyfmu_wrapper._build.__main__"
    assert checkout is False and no_top_level is True

    t_end = 2.0
    _run([str(dist.venv / "bin" / "pyfmu-wrapper"), "rig", "--t-end", str(t_end),
          "--out", "rig"], cwd=tmp_path, env=dist.env, timeout=300)
    summary = json.loads((tmp_path / "rig" / "rig.json").read_text())
    assert summary["speed_rpm"] == 220.0 and summary["inertance_kg"] == 7.2
    # the co-simulated pair against the monolithic CoupledRig FMU (docs/cosimulation.md)
    assert 0.0 < summary["max_abs_error_m"] < 1e-3
    rows = (tmp_path / "rig" / "rig.csv").read_text().splitlines()
    assert len(rows) > 100
    assert float(rows[-1].split(",")[0]) == pytest.approx(t_end, abs=0.01)
    assert (tmp_path / "rig" / "rig.png").stat().st_size > 1000
    cache = Path(dist.env["XDG_CACHE_HOME"]) / "pyfmu_wrapper"
    assert not cache.exists(), "the shipped FMUs were not used: something was built"

    help_text = _run([str(dist.venv / "bin" / "python"), "-m", "pyfmu_wrapper", "--help"],
                     cwd=tmp_path, env=dist.env).stdout
    assert "rig" in help_text and "paper" in help_text


@pytest.mark.slow
def test_installed_rebuild_goes_to_the_user_cache(dist: Dist, tmp_path: Path) -> None:
    before = sorted(p.relative_to(dist.site) for p in dist.site.rglob("*")
                    if "__pycache__" not in p.parts)
    env = {**dist.env, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    _run([str(dist.venv / "bin" / "pyfmu-wrapper"), "build", "--", "--only", "TMDCVT",
          "--no-fmi3"], cwd=tmp_path, env=env, timeout=300)
    built = tmp_path / "cache" / "pyfmu_wrapper" / "fmus" / "TMDCVT.fmu"
    assert built.is_file()
    shipped = dist.site / "pyfmu_wrapper" / "_data" / "fmus" / "TMDCVT.fmu"
    with zipfile.ZipFile(built) as a, zipfile.ZipFile(shipped) as b:
        # the same sources, generator and compiler give the same FMU
        assert a.read("modelDescription.xml") == b.read("modelDescription.xml")
    after = sorted(p.relative_to(dist.site) for p in dist.site.rglob("*")
                   if "__pycache__" not in p.parts)
    assert after == before, "the rebuild wrote into site-packages"


@pytest.mark.slow
def test_installed_missing_fmu_is_a_one_line_error(dist: Dist, tmp_path: Path) -> None:
    env = {**dist.env, "PYFMU_BUILD_DIR": str(tmp_path / "empty"), "CC": str(tmp_path / "no-cc")}
    proc = subprocess.run([str(dist.venv / "bin" / "pyfmu-wrapper"), "rig", "--t-end", "1",
                           "--out", "rig"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: cannot build the FMUs into")
    assert "C compiler" in lines[0] and "PYFMU_BUILD_DIR" in lines[0]


# -- the lookup order (fast: this checkout) ------------------------------------------------

def test_build_dir_lookup_order(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("PYFMU_BUILD_DIR", str(tmp_path / "mine"))
    assert fmus.build_dir() == tmp_path / "mine"
    monkeypatch.delenv("PYFMU_BUILD_DIR")
    assert fmus.in_checkout()
    assert fmus.build_dir() == REPO / "build"
    assert fmus.packaged_dir() is None
    assert fmus.build_tools().__name__ == "build_tools.__main__"
    assert fmus.FMU_SRC == REPO / "fmu_src"


def test_user_cache_dir_follows_xdg(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert fmus.user_cache_dir() == tmp_path / "xdg" / "pyfmu_wrapper"
    monkeypatch.setenv("XDG_CACHE_HOME", "")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert fmus.user_cache_dir() == tmp_path / "home" / ".cache" / "pyfmu_wrapper"


def test_missing_fmu_names_what_and_how(monkeypatch: pytest.MonkeyPatch,
                                         tmp_path: Path) -> None:
    monkeypatch.setenv("PYFMU_BUILD_DIR", str(tmp_path))
    for i in fmus.FMU_IDS:                       # FMI 2 set complete, no FMI 3 folder
        (tmp_path / "fmus").mkdir(exist_ok=True)
        (tmp_path / "fmus" / f"{i}.fmu").write_bytes(b"")
    with pytest.raises(fmus.FmuError) as err:
        fmus.fmu_path("TMDCVT", fmi_version=3)
    text = str(err.value)
    assert "\n" not in text
    assert "FMI 3 FMU TMDCVT" in text and str(tmp_path / "fmus" / "fmi3") in text
    assert "PYFMU_BUILD_DIR" in text and "pyfmu-wrapper build" in text
