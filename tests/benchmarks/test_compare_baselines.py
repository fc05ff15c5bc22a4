"""``benchmarks/compare_baselines.py``: two baselines' (or case logs') training runs compared with the gate's one-sided
Welch test, pinned on a hand-computed case; a file that is neither is one sentence."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "compare_baselines.py"


def baseline(path: Path, case: str, lengths: list[float]) -> Path:
    path.write_text(
        json.dumps(
            {"case": case, "budget": "long", "final": {"lengths": lengths, "rewards": [70 - v for v in lengths]}}
        )
    )
    return path


def test_the_first_case_is_better_by_welchs_test(tmp_path: Path) -> None:
    """lengths 50, 52, 54 against 60, 61, 62: means 52 and 61, variances 4 and 1, SE^2 of the difference
    4/3 + 1/3 = 5/3, t = -9 / sqrt(5/3) = -6.97, Welch-Satterthwaite df = (5/3)^2 / ((4/3)^2/2 + (1/3)^2/2) = 2.94;
    one-sided p = P(T_2.94 < -6.97), about 0.0033."""
    from scipy import stats

    first = baseline(tmp_path / "a.json", "sar-v0-a-basha", [50.0, 52.0, 54.0])
    second = baseline(tmp_path / "b.json", "sar-v0-b-basha", [60.0, 61.0, 62.0])
    out = subprocess.run([sys.executable, str(SCRIPT), str(first), str(second)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    t, df = -9 / math.sqrt(5 / 3), (5 / 3) ** 2 / ((4 / 3) ** 2 / 2 + (1 / 3) ** 2 / 2)
    expected = stats.t.cdf(t, df)
    assert 0.002 < expected < 0.005
    line = out.stdout.splitlines()[0]
    assert line.startswith("mean episode length: sar-v0-a-basha@long 52.00 ± 1.15 (3 runs) against sar-v0-b-basha@long")
    assert "difference -9.00" in line and f"p = {expected:.2g} that the first is better" in line


def test_a_file_that_is_not_a_baseline_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "notes.txt"
    bad.write_text("hello")
    good = baseline(tmp_path / "b.json", "sar-v0-b-basha", [60.0, 61.0, 62.0])
    out = subprocess.run([sys.executable, str(SCRIPT), str(bad), str(good)], capture_output=True, text=True)
    assert out.returncode == 1
    assert "notes.txt: not a pytest-marl baseline or case log with re-trained seeds" in out.stderr


def test_case_logs_are_compared_on_their_gated_metric(tmp_path: Path) -> None:
    """Two case logs' summaries (a run that recorded no baseline): rewards -60, -61, -62 against -64, -65, -66, higher
    better; the same t as above with the signs turned (means -61 and -65, variances 1 and 1: SE^2 2/3, t = 4.90,
    df = 4), one-sided p = P(T_4 > 4.90)."""
    from scipy import stats

    from pytest_marl.core import topics
    from pytest_marl.logs import CaseLogWriter

    def log(name: str, values: list[float]) -> Path:
        path = tmp_path / f"{name}.mcap"
        with CaseLogWriter(path, {"case": {"id": name}}) as writer:
            runs = {"metric": "mean_episode_reward", "higher_is_better": True, "values": values, "reference": values}
            writer.write(topics.SUMMARY, {"case": name, "budget": "examples", "runs": runs})
        return path

    first, second = log("spread-a-defaults", [-60.0, -61.0, -62.0]), log("spread-b-defaults", [-64.0, -65.0, -66.0])
    out = subprocess.run([sys.executable, str(SCRIPT), str(first), str(second)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    (line,) = out.stdout.splitlines()  # the logs hold the reward alone: no length line
    expected = stats.t.sf(4 / math.sqrt(2 / 3), 4)
    assert line.startswith("mean episode reward: spread-a-defaults@examples -61.00 ± 0.58 (3 runs) against")
    assert "difference +4.00" in line and f"p = {expected:.2g} that the first is better" in line
