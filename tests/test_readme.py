"""Every command of README.md's fenced ```bash blocks runs as written and shows or writes
something; the main job's log is short and clean; scripts/setup.sh skips what is up to date.

The commands are read from README.md, so the README and this test cannot drift apart. They
run from the checkout with bash; paths under ``out/`` are redirected to a temporary folder (the
README's outputs all go there), so a run leaves the checkout's own ``out/`` alone. Commands
that build (``build_tools``) write build/ and the generated tables as the README says.
Exempt, with the reason printed: the test command itself and the setup of this checkout.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from pyfmu_wrapper import cli

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

# command prefix -> why it is not run here
EXEMPT: dict[str, str] = {
    "bash scripts/test.sh": "the test command itself: it is what runs this test",
    "bash scripts/setup.sh": "the setup of this checkout, already done before the tests run "
                             "(its skip logic is tested below with a stand-in interpreter)",
}
# commands that take well under 5 s on 2 cores; every other command is a slow test
QUICK = ("--help", ".venv/bin/fmpy simulate", "mkdir ")
# lines of a log that are not this project's (pip on a machine with a local package mirror)
FOREIGN_LOG_LINES = (re.compile(r"^WARNING: Location 'file:///.*' is ignored"),)
MAIN_JOB = "bash scripts/main_job.sh out"
MAX_MAIN_JOB_LOG_LINES = 100


def _strip_comment(line: str) -> str:
    """``line`` without a trailing ``# comment`` (a # outside quotes after a blank)."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip()
    return line.rstrip()


def bash_commands(markdown: str) -> list[str]:
    """The commands of the fenced ```bash blocks, one per logical line (continuation lines
    joined, comments and blank lines dropped), in README order."""
    commands: list[str] = []
    for block in re.findall(r"^```bash\n(.*?)^```", markdown, re.S | re.M):
        pending = ""
        for raw in block.splitlines():
            line = _strip_comment(raw)
            if line.endswith("\\"):
                pending += line[:-1].rstrip() + " "
                continue
            line = (pending + line.strip()).strip()
            pending = ""
            if line:
                commands.append(" ".join(line.split()))
    return commands


def exemption(command: str) -> str | None:
    return next((why for prefix, why in EXEMPT.items() if command.startswith(prefix)), None)


COMMANDS = bash_commands(README.read_text(encoding="utf-8"))
RUN = [c for c in COMMANDS if exemption(c) is None]


def with_output_dir(command: str, tmp: Path) -> str:
    """``command`` with every path under ``out`` moved to ``tmp/out``."""
    return re.sub(r"(?<![\w/.-])out(?=/|\s|'|\"|$)", str(tmp / "out"), command)


@dataclass
class Ran:
    command: str
    returncode: int
    log: str          # stdout + stderr, as a non-terminal log gets them
    stdout: str
    written: list[Path]
    seconds: float


def _files_since(t0: float, *roots: Path) -> list[Path]:
    found = []
    for root in roots:
        if root.is_dir():
            found += [p for p in root.rglob("*") if p.is_file() and p.stat().st_mtime >= t0]
    return found


def run(command: str, tmp: Path, timeout: float = 3600) -> Ran:
    (tmp / "out").mkdir(parents=True, exist_ok=True)
    cmd = with_output_dir(command, tmp)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(ROOT)
    t0 = time.time() - 1.0  # file times have 1 s resolution on some file systems
    start = time.perf_counter()
    r = subprocess.run(["bash", "-c", cmd], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=timeout, stdin=subprocess.DEVNULL)
    seconds = time.perf_counter() - start
    written = _files_since(t0, tmp, ROOT / "build", ROOT / "docs")
    return Ran(cmd, r.returncode, r.stdout + r.stderr, r.stdout, written, seconds)


def test_commands_are_found_and_exemptions_explained(capsys) -> None:
    assert MAIN_JOB in COMMANDS
    assert len(COMMANDS) >= 15, COMMANDS
    for verb in cli.VERBS:   # the README shows every verb at work
        assert any(re.search(rf"pyfmu_wrapper {verb}\b", c) for c in RUN), verb
    assert any(c.startswith(".venv/bin/pyfmu-wrapper") for c in RUN)
    exempt = [c for c in COMMANDS if exemption(c)]
    for prefix in EXEMPT:   # no stale exemption
        assert any(c.startswith(prefix) for c in exempt), prefix
    with capsys.disabled():
        for c in exempt:
            print(f"\nnot run: {c!r}: {exemption(c)}")


def test_comment_and_continuation_handling() -> None:
    md = ("```bash\n# a comment\nfoo --x 1 \\\n    --y 'a # b'   # trailing\n\nbar\n```\n"
          "```text\nnot a command\n```\n")
    assert bash_commands(md) == ["foo --x 1 --y 'a # b'", "bar"]
    assert with_output_dir("x --out out/frc 'out/a.csv' out", Path("/t")) == \
        "x --out /t/out/frc '/t/out/a.csv' /t/out"


def _params() -> list:
    marks = []
    for c in RUN:
        quick = any(q in c for q in QUICK)
        marks.append(pytest.param(c, id=c[:80], marks=() if quick else pytest.mark.slow))
    return marks


#: README commands that ran successfully in this pytest process, and the folder they ran in
_RAN: dict[str, Path] = {}


def _folder_for(command: str, tmp_path: Path) -> Path:
    """Where ``command`` runs: the folder of the earlier commands that feed it if they all
    ran there already (their outputs are in its out/), else tmp_path after running them."""
    feeders = [e for e in RUN[:RUN.index(command)] if _feeds(e, command)]
    folders = {_RAN.get(e) for e in feeders}
    if feeders and len(folders) == 1 and None not in folders:
        return folders.pop()
    for earlier in feeders:
        assert run(earlier, tmp_path).returncode == 0, earlier
    return tmp_path


@pytest.mark.parametrize("command", _params())
def test_readme_command_runs(command: str, tmp_path: Path) -> None:
    # the README's commands run in order; a later one may read what an earlier one wrote
    where = _folder_for(command, tmp_path)
    r = run(command, where)
    assert r.returncode == 0, f"{r.command}\n{r.log[-3000:]}"
    _RAN[command] = where
    assert r.stdout.strip() or r.written, f"{r.command}: printed and wrote nothing"
    if command == MAIN_JOB:
        check_main_job_log(r)


def _feeds(earlier: str, command: str) -> bool:
    """Whether ``command`` reads a path under out/ that ``earlier`` writes (the same path or
    one inside it; ``command``'s own ``--out`` folder does not count)."""
    def paths(c: str) -> set[str]:
        return set(re.findall(r"out/[\w.-]+(?:/[\w.-]+)*", c))

    own = set(re.findall(r"--out\s+(out/[\w./-]+)", command))
    return any(r == w or r.startswith(w + "/") for r in paths(command) - own
               for w in paths(earlier))


def check_main_job_log(r: Ran) -> None:
    lines = r.log.splitlines()
    print(f"\nmain job: {len(lines)} log lines, {r.seconds:.0f} s")
    ours = [ln for ln in lines if not any(p.search(ln) for p in FOREIGN_LOG_LINES)]
    assert len(lines) < MAX_MAIN_JOB_LOG_LINES, f"{len(lines)} log lines:\n{r.log[-3000:]}"
    bad = [ln for ln in ours if re.search(r"Traceback|Warning|WARNING|Error|ERROR", ln)]
    assert not bad, "main job log:\n" + "\n".join(bad[:20])
    assert "\r" not in r.log, "progress bars in a non-terminal log"
    for name in ("fig4_no_tmd.png", "fig6_envelope.png", "summary.json"):
        assert any(p.name == name for p in r.written), name
    # a second setup right after is a no-op of a few seconds
    t0 = time.perf_counter()
    s = subprocess.run(["bash", "scripts/setup.sh"], cwd=ROOT, capture_output=True, text=True)
    assert s.returncode == 0 and time.perf_counter() - t0 < 10.0, s.stdout + s.stderr
    assert "no install" in s.stdout and "no build" in s.stdout


# ---- scripts/setup.sh: what it redoes, in a copy with a stand-in interpreter ----------------

FAKE_PYTHON = """#!/usr/bin/env bash
# stands in for .venv/bin/python: records each call; "-m build_tools" creates the outputs
echo "$*" >> "$SETUP_CALLS"
if [ "$1 $2" = "-m build_tools" ]; then
  for f in $SETUP_BUILT; do mkdir -p "$(dirname "$f")"; echo fmu > "$f"; done
fi
"""


@pytest.fixture
def setup_copy(tmp_path: Path) -> tuple[Path, dict]:
    repo = tmp_path / "repo"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for d in ("scripts", "fmu_src", "build_tools"):
        shutil.copytree(ROOT / d, repo / d, ignore=ignore)
    shutil.copy(ROOT / "pyproject.toml", repo / "pyproject.toml")
    py = repo / ".venv" / "bin" / "python"
    py.parent.mkdir(parents=True)
    py.write_text(FAKE_PYTHON)
    py.chmod(0o755)
    # the copy asks for no Debian packages, so it never calls apt here
    setup = repo / "scripts" / "setup.sh"
    script, n = re.subn(r"^DEBIAN_PACKAGES=\(.*?^\)", "DEBIAN_PACKAGES=()", setup.read_text(),
                        flags=re.S | re.M)
    assert n == 1
    setup.write_text(script)
    built = re.search(r"^BUILT=\((.*?)\)", script, re.S | re.M).group(1).split()
    env = dict(os.environ, SETUP_CALLS=str(tmp_path / "calls.log"), SETUP_BUILT=" ".join(built))
    return repo, env


def _setup(repo: Path, env: dict, *args: str) -> tuple[subprocess.CompletedProcess, list[str]]:
    calls = Path(env["SETUP_CALLS"])
    calls.unlink(missing_ok=True)
    r = subprocess.run(["bash", "scripts/setup.sh", *args], cwd=repo, env=env,
                       capture_output=True, text=True)
    return r, calls.read_text().splitlines() if calls.exists() else []


def test_setup_redoes_only_what_changed(setup_copy) -> None:
    repo, env = setup_copy
    r, calls = _setup(repo, env)
    assert r.returncode == 0, r.stderr
    assert any("pip install" in c and "-e .[test]" in c for c in calls), calls
    assert "-m build_tools" in calls
    assert _setup(repo, env, "--check")[0].returncode == 0

    r, calls = _setup(repo, env)                         # nothing changed
    assert r.returncode == 0 and calls == [], calls
    assert "no install" in r.stdout and "no build" in r.stdout

    src = next((repo / "fmu_src" / "blocks").glob("*.c"))
    src.write_text(src.read_text() + "\n/* changed */\n")
    chk, _ = _setup(repo, env, "--check")
    assert chk.returncode == 1 and "FMUs need a build" in chk.stdout
    assert ".venv up to date" in chk.stdout
    r, calls = _setup(repo, env)                         # a source changed: build only
    assert calls == ["-m build_tools"], calls

    (repo / "build_tools" / "extra.py").write_text("X = 1\n")
    assert _setup(repo, env)[1] == ["-m build_tools"]    # a new build_tools file

    (repo / "build" / "fmus" / "TMDCVT.fmu").unlink()
    assert _setup(repo, env)[1] == ["-m build_tools"]    # an FMU is missing

    with (repo / "pyproject.toml").open("a") as f:
        f.write("\n# changed\n")
    r, calls = _setup(repo, env)                         # pyproject changed: install only
    assert calls and all("pip" in c for c in calls), calls


def test_setup_rejects_unknown_options(setup_copy) -> None:
    repo, env = setup_copy
    r, calls = _setup(repo, env, "--bogus")
    assert r.returncode == 2 and "--bogus" in r.stderr and calls == []


def benchmark_rows(markdown: str) -> list[tuple[str, list[str]]]:
    """(module, options) of each row of README.md's benchmark table: the code spans of the
    first column, ``benchmarks.<name> [--option ...]`` and ``(`--option`: ...)``."""
    rows = []
    for line in markdown.splitlines():
        m = re.match(r"^\| `(benchmarks\.\w+)([^`]*)`(.*?)\|", line)
        if m:
            options = re.findall(r"(--[\w-]+)", m.group(2) + m.group(3))
            rows.append((m.group(1), options))
    return rows


def test_benchmark_table_names_real_modules_and_options() -> None:
    rows = benchmark_rows(README.read_text())
    assert len(rows) >= 5, rows
    present = {p.stem for p in (ROOT / "benchmarks").glob("*.py")}
    for module, options in rows:
        assert module.split(".", 1)[1] in present, f"{module}: no such benchmark"
        proc = subprocess.run([str(ROOT / ".venv" / "bin" / "python"), "-m", module, "--help"],
                              cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, f"{module} --help: {proc.stderr[-500:]}"
        for opt in options:
            assert opt in proc.stdout, f"{module}: README names {opt}, --help has no such option"
