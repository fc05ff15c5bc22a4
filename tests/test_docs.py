"""Every example in the README and in docs/ works: each ``python`` block runs (in a project folder where a small
suite run has just finished, as a reader would have one), each ``toml`` block parses and, where it is a
``[tool.pytest_marl]`` table, passes the suite's own shape check, each ``pytest`` command of a ``bash`` block is
collected with the options it gives, and each ``python benchmarks/...`` or ``python -m pytest_marl ...`` command
names a script or subcommand that exists and whose ``--help`` lists every option it gives (running them would take
hours: they are the benchmarks). ``docs/reference/`` is what ``python -m pytest_marl docs`` generates."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
BLOCK = re.compile(r"^```(\w*)\n(.*?)^```$", re.S | re.M)


def blocks(language: str) -> list:
    found = []
    for page in PAGES:
        for match in BLOCK.finditer(page.read_text(encoding="utf-8")):
            if match.group(1) == language:
                line = page.read_text(encoding="utf-8")[: match.start()].count("\n") + 1
                found.append(pytest.param(match.group(2), id=f"{page.relative_to(ROOT)}:{line}"))
    return found


@pytest.fixture(scope="module")
def project(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder where a small suite run (random and ppo under random search, at a tiny budget) has finished."""
    folder = tmp_path_factory.mktemp("project")
    (folder / "pyproject.toml").write_text(
        "[tool.pytest_marl.budgets.docs]\ntrials = 1\nsteps_per_trial = 8192\ntrial_eval_episodes = 4\n"
        "checkpoint_eval_episodes = 2\neval_episodes = 10\ncheckpoints = 1\n"
        '[tool.pytest_marl.thresholds]\n"sar-v0-*" = { success_rate = "off", mean_episode_reward = "off" }\n'
    )
    command = [sys.executable, "-m", "pytest", "--marl-suite", "--marl-budget=docs", "--marl-scenarios=sar-v0"]
    command += ["--marl-algorithms=random,ppo", "--marl-hpo=random", "-p", "no:xdist", "-p", "no:cacheprovider"]
    done = subprocess.run(command, cwd=folder, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:]
    return folder


@pytest.mark.slow
@pytest.mark.parametrize("code", blocks("python"))
def test_a_python_example_runs(code: str, project: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(project)
    namespace: dict = {"__name__": "docs_example"}
    exec(compile(code, "<docs example>", "exec"), namespace)
    for name, value in list(namespace.items()):
        if name.startswith("test_") and callable(value):
            value()  # an example that defines a test: it must pass


@pytest.mark.parametrize("code", blocks("toml"))
def test_a_toml_example_parses_and_its_pytest_marl_table_is_valid(code: str, tmp_path: Path) -> None:
    from pytest_marl.core.budgets import project_budgets
    from pytest_marl.evidence.gate import gate_settings
    from pytest_marl.plugin.config import _check_shape

    data = tomllib.loads(code)
    settings = data.get("tool", {}).get("pytest_marl")
    if settings is not None:
        _check_shape(settings, tmp_path / "pyproject.toml")
        project_budgets(settings.get("budgets", {}))
        gate_settings(settings.get("gate", {}))


def pytest_commands() -> list:
    commands = []
    for param in blocks("bash"):
        for line in param.values[0].replace("\\\n", " ").splitlines():
            line = line.split("  #")[0].strip()
            words = shlex.split(line, comments=True) if line else []
            if words and words[0].endswith("pytest") and "<" not in line:
                commands.append(pytest.param(words[1:], id=f"{param.id}: {line[:60]}"))
    return commands


@pytest.mark.slow
@pytest.mark.parametrize("args", pytest_commands())
def test_a_pytest_command_of_the_docs_is_collected(args: list[str]) -> None:
    args = [a for a in args if a != "--run-slow"]  # ours: tests, not the suite's options
    done = subprocess.run(
        [sys.executable, "-m", "pytest", *args, "--collect-only", "-q", "-p", "no:cacheprovider"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]


def test_the_reference_pages_are_what_the_code_generates() -> None:
    from pytest_marl.cli.docs import write

    stale = write(ROOT / "docs" / "reference", check=True)
    assert not stale, f"regenerate them: python -m pytest_marl docs ({', '.join(map(str, stale))} are stale)"


def python_commands() -> list:
    """``python benchmarks/X.py ...`` and ``python -m pytest_marl SUB ...`` lines of the bash blocks: (script or
    subcommand, the ``--options`` they give)."""
    commands = []
    for param in blocks("bash"):
        for line in param.values[0].replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            while words and not words[0].endswith("python"):
                words = words[1:]  # "x && python ..." or "VAR=1 python ..."
            if len(words) < 2 or "&&" in words:
                continue
            if words[1].startswith("benchmarks/") and words[1].endswith(".py"):
                # a first word that is no option may be a subcommand (gate_false_alarms.py ci ...), whose --help lists
                # its options; a script that takes positional words prints its one --help with it as well
                target = words[1:3] if len(words) > 2 and not words[2].startswith("-") else [words[1]]
            elif words[1:3] == ["-m", "pytest_marl"] and len(words) > 3:
                target = ["-m", "pytest_marl", words[3]]
            else:
                continue
            flags = sorted({w.split("=")[0] for w in words if w.startswith("--")})
            commands.append(pytest.param(target, flags, id=f"{param.id}: {' '.join(words[1:])[:60]}"))
    return commands


@pytest.mark.slow
@pytest.mark.parametrize(("target", "flags"), python_commands())
def test_a_python_command_of_the_docs_exists_with_its_options(target: list[str], flags: list[str]) -> None:
    done = subprocess.run([sys.executable, *target, "--help"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    unknown = [flag for flag in flags if flag not in done.stdout]
    assert not unknown, f"{' '.join(target)} has no option {', '.join(unknown)}; its --help:\n{done.stdout}"
