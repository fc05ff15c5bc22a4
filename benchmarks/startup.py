"""What pytest-marl costs a plain ``pytest`` run (no --marl-suite): start-up time with and without the plugin.

    python benchmarks/startup.py [--runs 30]

Runs ``pytest -q`` on a one-test project in fresh interpreters, alternating "plugin enabled" (it loads through
its pytest11 entry point, as in any project that has pytest-marl installed) and ``-p no:marl`` (the plugin blocked),
and prints the medians and their difference, plus the import time of ``pytest_marl.plugin`` itself and whether any
heavy module (torch, optuna, ...) was imported.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HEAVY = ("torch", "torchrl", "tensordict", "optuna", "pettingzoo", "gymnasium", "mcap")


def pytest_seconds(project: Path, extra: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *extra],
        cwd=project,
        check=True,
        capture_output=True,
    )
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        project = Path(tmp)
        (project / "test_one.py").write_text("def test_one():\n    assert True\n")
        (project / "conftest.py").write_text(
            "import sys\n"
            "def pytest_unconfigure(config):\n"
            f"    open('heavy.txt', 'w').write(','.join(m for m in {HEAVY!r} if m in sys.modules))\n"
        )
        enabled, blocked = [], []
        for _ in range(args.runs):  # alternate, so drift in machine load hits both sides alike
            enabled.append(pytest_seconds(project, []))
            blocked.append(pytest_seconds(project, ["-p", "no:marl"]))
        pytest_seconds(project, [])
        heavy = (project / "heavy.txt").read_text() or "none"
    with_plugin, without = statistics.median(enabled), statistics.median(blocked)
    print(f"plain pytest, one test, median of {args.runs} runs each:")
    print(f"  plugin enabled   {with_plugin * 1000:7.1f} ms")
    print(f"  plugin blocked   {without * 1000:7.1f} ms")
    print(f"  difference       {(with_plugin - without) * 1000:+7.1f} ms ({with_plugin / without:.3f}x)")
    imports = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", "import pytest, pytest_marl.plugin"], capture_output=True, text=True
    ).stderr.splitlines()
    own = sum(int(line.split("|")[0].split(":")[1]) for line in imports if "pytest_marl" in line)
    print(f"  import of pytest_marl itself: {own / 1000:.2f} ms; heavy modules imported: {heavy}")


if __name__ == "__main__":
    main()
