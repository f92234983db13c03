"""The build's compile cache (build_tools/compile_cache.py): a hit gives the bytes a compile
gives, any change of a source, a header of an include folder, a flag or the output kind is a
miss, a damaged entry is compiled again, a failed compile stores nothing, and
PYFMU_COMPILE_CACHE=0 turns it off. A real compiler on a two-file library."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from build_tools import compile_cache
from build_tools.package import BuildError


def _tree(root: Path, value: int = 2) -> tuple[Path, Path]:
    inc = root / "inc"
    inc.mkdir(parents=True, exist_ok=True)
    (inc / "k.h").write_text(f"#define K {value}\n")
    src = root / "lib.c"
    src.write_text('#include "k.h"\nint times_k(int x) { return K * x; }\n')
    return src, inc


def _build(cmd: list[str], out: Path) -> bool:
    def run() -> None:
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise BuildError(proc.stderr)

    return compile_cache.compile_cached(cmd, out, run)


def _cmd(src: Path, inc: Path, out: Path, *flags: str) -> list[str]:
    return ["gcc", "-std=c99", "-O2", "-fPIC", *flags, "-shared", f"-I{inc}", str(src),
            "-o", str(out)]


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    root = tmp_path / "cache"
    monkeypatch.setenv(compile_cache.ENV, str(root))
    return root


def test_a_hit_in_another_folder_gives_the_compiled_bytes(tmp_path: Path, cache: Path) -> None:
    src_a, inc_a = _tree(tmp_path / "a")
    src_b, inc_b = _tree(tmp_path / "b")          # the same contents at other paths
    out_a, out_b = tmp_path / "a" / "lib.so", tmp_path / "b" / "lib.so"
    assert not _build(_cmd(src_a, inc_a, out_a), out_a)
    assert _build(_cmd(src_b, inc_b, out_b), out_b)
    assert out_a.read_bytes() == out_b.read_bytes()
    # what the hit gave is what a compile without the cache gives
    ref = tmp_path / "ref.so"
    subprocess.run(_cmd(src_b, inc_b, ref), check=True)
    assert ref.read_bytes() == out_b.read_bytes()


@pytest.mark.parametrize("change", ["header", "source", "flag", "suffix"])
def test_every_input_change_is_a_miss(tmp_path: Path, cache: Path, change: str) -> None:
    src, inc = _tree(tmp_path / "a")
    out = tmp_path / "a" / "lib.so"
    assert not _build(_cmd(src, inc, out), out)
    flags: tuple[str, ...] = ()
    if change == "header":
        _tree(tmp_path / "a", value=3)
    elif change == "source":
        src.write_text(src.read_text() + "int one(void) { return 1; }\n")
    elif change == "flag":
        flags = ("-DEXTRA=1",)
    else:
        out = tmp_path / "a" / "lib.dylib"
    assert not _build(_cmd(src, inc, out, *flags), out)
    assert _build(_cmd(src, inc, out, *flags), out)


def test_a_damaged_entry_is_compiled_again(tmp_path: Path, cache: Path) -> None:
    src, inc = _tree(tmp_path / "a")
    out = tmp_path / "a" / "lib.so"
    _build(_cmd(src, inc, out), out)
    good = out.read_bytes()
    (entry,) = cache.rglob("*.so")
    entry.write_bytes(good[: len(good) // 2])
    out.unlink()
    assert not _build(_cmd(src, inc, out), out)
    assert out.read_bytes() == good and entry.read_bytes() == good


def test_a_failed_compile_stores_nothing(tmp_path: Path, cache: Path) -> None:
    src, inc = _tree(tmp_path / "a")
    src.write_text("this is not C\n")
    out = tmp_path / "a" / "lib.so"
    with pytest.raises(BuildError):
        _build(_cmd(src, inc, out), out)
    assert not [p for p in cache.rglob("*") if p.is_file()]


def test_off_switch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(compile_cache.ENV, "0")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    src, inc = _tree(tmp_path / "a")
    out = tmp_path / "a" / "lib.so"
    assert compile_cache.cache_dir() is None
    assert not _build(_cmd(src, inc, out), out)
    assert not _build(_cmd(src, inc, out), out)
    assert out.is_file() and not (tmp_path / "xdg").exists()
