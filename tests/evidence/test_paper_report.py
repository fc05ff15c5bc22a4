"""The paper report (Table 3, Figures 7-8) from synthetic case logs with hand-computed values; the suite never runs."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from pytest_marl.__main__ import main
from pytest_marl.evidence.paper_report import (
    LENGTH_COLUMN,
    REWARD_COLUMN,
    ReportError,
    build_figure,
    build_report,
    row_name,
    top_indices,
)
from pytest_marl.logs import CaseLogWriter

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# (algorithm, hpo) -> per-trial (mean episode length, mean reward, state)
TRIALS = {
    ("ppo", "basha"): [(60.0, 1.0, "complete"), (70.0, 2.0, "pruned"), (80.0, 3.0, "complete")],
    ("ppo", "random"): [(90.0, 0.5, "complete"), (100.0, 1.5, "complete")],
    ("dqn", "basha"): [
        (50.0, 0.0, "complete"),
        (54.0, 0.2, "complete"),
        (58.0, 0.4, "complete"),
        (62.0, 0.6, "pruned"),
    ],
    ("dqn", "random"): [(100.0, -1.0, "complete"), (110.0, 0.0, "complete")],
}
REFERENCE_EPISODES = [(40, 0.2), (45, 0.2), (50, 0.2), (55, 0.2), (60, 0.2)]
# By hand: mean, sample std / sqrt(n), at 2 decimals.
EXPECTED = {
    "BASHA DQN": ("56.00 ± 2.58", "0.30 ± 0.13", "4 trials (1 pruned)"),
    "Random DQN": ("105.00 ± 5.00", "-0.50 ± 0.50", "2 trials"),
    "BASHA PPO": ("70.00 ± 5.77", "2.00 ± 0.58", "3 trials (1 pruned)"),
    "Random PPO": ("95.00 ± 5.00", "1.00 ± 0.50", "2 trials"),
    "sweep (reference)": ("50.00 ± 3.54", "0.20 ± 0.00", "5 episodes"),
}
ORDER = list(EXPECTED)


def case_info(case: str, algorithm: str, hpo: str | None, scenario: str = "sar-v0", budget: str = "smoke") -> dict:
    return {
        "case": case,
        "scenario": scenario,
        "scenario_params": {},
        "algorithm": algorithm,
        "hpo": hpo,
        "learns": hpo is not None,
        "budget": budget,
        "seed": 0,
        "eval_episodes": len(REFERENCE_EPISODES),
    }


def write_learner(logs: Path, algorithm: str, hpo: str, trials: list, scenario: str = "sar-v0") -> Path:
    case = f"{scenario}-{algorithm}-{hpo}"
    with CaseLogWriter(logs / f"{case}.mcap", {"case": case_info(case, algorithm, hpo, scenario)}) as log:
        for number, (length, reward, state) in enumerate(trials):
            summary = {
                "episodes": 4,
                "mean_episode_length": length,
                "mean_episode_length_se": 1.0,
                "mean_episode_reward": reward,
                "mean_episode_reward_se": 0.1,
                "success_rate": 0.5,
                "success_rate_se": 0.1,
            }
            log.write(
                "/hpo/trial",
                {
                    "number": number,
                    "state": state,
                    "params": {"lr": 0.001},
                    "hyperparameters": {"lr": 0.001},
                    "value": -length,
                    "intermediate": {},
                    "episodes_trained": 10,
                    "seconds": 1.0,
                    "summary": summary,
                },
            )
        # The re-trained best trial's evaluation: must NOT be what Table 3 reports for a learner.
        for episode in range(3):
            log.write(
                "/evaluation/episode",
                {"episode": episode, "retrain": 0, "length": 1, "reward": 99.0, "found": True, "agents": {}},
            )
        log.write("/case/summary", {"mean_episode_length": 1.0, "mean_episode_reward": 99.0, "verdict": "passed"})
    return logs / f"{case}.mcap"


def write_reference(logs: Path, scenario: str = "sar-v0") -> Path:
    case = f"{scenario}-sweep"
    with CaseLogWriter(logs / f"{case}.mcap", {"case": case_info(case, "sweep", None, scenario)}) as log:
        for episode, (length, reward) in enumerate(REFERENCE_EPISODES):
            log.write(
                "/evaluation/episode",
                {"episode": episode, "retrain": 0, "length": length, "reward": reward, "found": True, "agents": {}},
            )
        log.write("/case/summary", {"mean_episode_length": 50.0, "mean_episode_reward": 0.2, "verdict": "passed"})
    return logs / f"{case}.mcap"


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    run = tmp_path / "run"
    for (algorithm, hpo), trials in TRIALS.items():
        write_learner(run / "logs", algorithm, hpo, trials)
    write_reference(run / "logs")
    return run


def markdown_rows(text: str) -> dict[str, list[str]]:
    """Body rows of the Markdown file's Table 3 (the tables after it are the training-runs view), by first cell."""
    rows, inside = {}, False
    for line in text.splitlines():
        if line.startswith(f"| Algorithm | {LENGTH_COLUMN}"):
            inside = True
        elif inside and line.startswith("| "):
            cells = [c.strip() for c in line.strip("|").split(" | ")]
            rows[cells[0]] = cells[1:]
        elif inside and not line.startswith("|"):
            inside = False
    return rows


def test_row_names() -> None:
    assert row_name("ppo", "basha", True) == "BASHA PPO"
    assert row_name("dqn", "random", True) == "Random DQN"
    assert row_name("sweep", None, False) == "sweep (reference)"


def test_table_values_order_and_bold(run_dir: Path) -> None:
    report = build_report(run_dir)
    assert len(report.tables) == 1
    table = report.tables[0]
    assert [row.name for row in table.rows] == ORDER
    assert table.top == 1  # 5 rows: only the best is bold
    text = (run_dir / "report" / "table3.md").read_text()
    assert f"| Algorithm | {LENGTH_COLUMN} | {REWARD_COLUMN} | n |" in text
    rows = markdown_rows(text)
    assert list(rows) == ORDER
    plain = {name: [cell.strip("*") for cell in cells] for name, cells in rows.items()}
    assert plain == {name: list(values) for name, values in EXPECTED.items()}
    bold = {(name, i) for name, cells in rows.items() for i, cell in enumerate(cells) if cell.startswith("**")}
    # Marks rank the learners: lowest length BASHA DQN (56.00; the reference sweep's 50.00 is context, not ranked),
    # highest reward BASHA PPO (2.00).
    assert bold == {("BASHA DQN", 0), ("BASHA PPO", 1)}
    assert rows["sweep (reference)"][0] == "50.00 ± 3.54"
    assert "sar-v0" in text and "smoke" in text and "Bold" in text


def test_reference_row_is_from_episodes(run_dir: Path) -> None:
    report = build_report(run_dir)
    reference = report.tables[0].references[0]
    assert reference.lengths == [40.0, 45.0, 50.0, 55.0, 60.0]
    mean, se = reference.length
    assert mean == 50.0 and se == pytest.approx(math.sqrt(62.5) / math.sqrt(5))
    # A learner's row is over its trials, not its re-trained evaluation episodes (reward 99 in the fixture).
    assert all(99.0 not in row.rewards for row in report.tables[0].learners)


def test_top_n_and_ties_at_two_decimals(run_dir: Path) -> None:
    assert top_indices([1.004, 1.001, 2.0, math.nan], 1, lower_is_better=True) == {0, 1}
    assert top_indices([1.0, 3.0, 2.996, 2.0], 1, lower_is_better=False) == {1, 2}
    assert top_indices([3.0, 1.0, 2.0], 2, lower_is_better=True) == {1, 2}
    assert top_indices([1.0], 0, lower_is_better=True) == set()
    table = build_report(run_dir, top=2).tables[0]
    names = [row.name for row in table.rows]
    assert {names[i] for i in table.best_length} == {"BASHA DQN", "BASHA PPO"}
    assert {names[i] for i in table.best_reward} == {"BASHA PPO", "Random PPO"}


def test_default_top_is_five_with_ten_rows(tmp_path: Path) -> None:
    logs = tmp_path / "run" / "logs"
    for i in range(10):
        write_learner(logs, f"algo{i:02d}", "random", [(float(100 - i), float(i), "complete")] * 2)
    table = build_report(tmp_path / "run").tables[0]
    assert table.top == 5
    assert {table.rows[i].name for i in table.best_length} == {f"Random ALGO{i:02d}" for i in range(5, 10)}


def test_figures_are_pngs_with_one_box_per_learner(run_dir: Path) -> None:
    from matplotlib.image import imread

    report = build_report(run_dir)
    out = run_dir / "report"
    for name in ("figure7_episode_length.png", "figure8_reward.png"):
        path = out / name
        assert path in report.files
        assert path.read_bytes()[:8] == PNG_MAGIC
        pixels = imread(path)
        assert pixels.shape[0] > 100 and pixels.shape[1] > 100
    assert not list(out.glob("*.tmp"))
    table = report.tables[0]
    for metric, better in (("length", "lower is better"), ("reward", "higher is better")):
        figure = build_figure(table, metric)
        axes = figure.axes[0]
        assert len([line for line in axes.lines if line.get_gid() == "box"]) == 4
        assert [label.get_text() for label in axes.get_xticklabels()] == ORDER[:4]
        references = [line for line in axes.lines if line.get_gid() == "reference"]
        assert len(references) == 1
        assert references[0].get_linestyle() == "--"
        assert references[0].get_ydata()[0] == (50.0 if metric == "length" else 0.2)
        assert better in figure.get_suptitle() and better in axes.get_ylabel()
        assert "sar-v0" in axes.get_title() and "smoke" in axes.get_title()
        legend = [text.get_text() for text in axes.get_legend().get_texts()]
        assert any("sweep (reference)" in text for text in legend)


def test_accepts_logs_folder_and_single_log(run_dir: Path) -> None:
    from_logs = build_report(run_dir / "logs")
    assert from_logs.run_dir == run_dir and from_logs.out_dir == run_dir / "report"
    assert [row.name for row in from_logs.tables[0].rows] == ORDER
    single = build_report(run_dir / "logs" / "sar-v0-ppo-basha.mcap", run_dir / "one")
    assert [row.name for row in single.tables[0].rows] == ["BASHA PPO"]
    assert (run_dir / "one" / "table3.md").exists()


def test_one_table_per_scenario_and_budget(run_dir: Path) -> None:
    write_learner(run_dir / "logs", "ppo", "basha", TRIALS[("ppo", "basha")], scenario="sar-v1")
    report = build_report(run_dir)
    assert [(t.scenario, t.budget) for t in report.tables] == [("sar-v0", "smoke"), ("sar-v1", "smoke")]
    assert [row.name for row in report.tables[1].rows] == ["BASHA PPO"]
    # Figures 7 and 8 of each table, and the probability-of-improvement map of the one with two learners or more
    figures = sorted(p.name.split("-")[0] for p in report.files if p.suffix == ".png")
    assert figures == ["figure7_episode_length"] * 2 + ["figure8_reward"] * 2 + ["probability_of_improvement"]
    assert report.text().count("Table 3:") == 2


def test_cli_report(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(run_dir)]) == 0
    out = capsys.readouterr().out
    for name in ("table3.md", "figure7_episode_length.png", "figure8_reward.png"):
        assert (run_dir / "report" / name).is_file()
        assert f"wrote {run_dir / 'report' / name}" in out
    assert LENGTH_COLUMN in out and REWARD_COLUMN in out
    assert "**" not in out
    lines = {line.split("  ")[0]: line for line in out.splitlines()}
    assert "50.00 ± 3.54*" not in lines["sweep (reference)"] and "56.00 ± 2.58*" in lines["BASHA DQN"]
    assert "2.00 ± 0.58*" in lines["BASHA PPO"] and "70.00 ± 5.77 " in lines["BASHA PPO"]
    assert out.index("Random PPO") < out.index("reference policies") < out.index("sweep (reference)")


def test_cli_output_folder_and_top(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_dir = run_dir / "elsewhere"
    assert main(["report", str(run_dir), "-o", str(out_dir), "--top", "2"]) == 0
    rows = markdown_rows((out_dir / "table3.md").read_text())
    assert rows["BASHA DQN"][0].startswith("**") and rows["Random PPO"][1].startswith("**")
    assert not (run_dir / "report").exists()


def test_cli_missing_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(tmp_path / "nope")]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert len(captured.err.strip().splitlines()) == 1
    assert "nope" in captured.err and "does not exist" in captured.err


def test_cli_no_logs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "logs").mkdir()
    assert main(["report", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "no .mcap case logs" in err


def test_cli_skips_part_file(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    part = run_dir / "logs" / "sar-v0-ppo-random.mcap.part"
    part.write_bytes(b"\x89MCAP0\r\n half a log")
    assert main(["report", str(run_dir)]) == 0
    captured = capsys.readouterr()
    warnings = [line for line in captured.err.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1
    assert str(part) in warnings[0] and f"python -m pytest_marl salvage {part}" in warnings[0]
    assert "Random PPO" in captured.out


def test_cli_only_part_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "x.mcap.part").write_bytes(b"\x89MCAP0\r\n")
    assert main(["report", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].startswith("warning:") and "only interrupted" in err[1] and len(err) == 2


@pytest.mark.parametrize("content", [b"not an mcap file at all", b"", b"\x89MCAP0\r\ntruncated"])
def test_cli_corrupt_log(run_dir: Path, capsys: pytest.CaptureFixture[str], content: bytes) -> None:
    bad = run_dir / "logs" / "sar-v0-zzz-random.mcap"
    bad.write_bytes(content)
    assert main(["report", str(run_dir)]) == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "Traceback" not in captured.err
    assert not (run_dir / "report" / "table3.md").exists()


def test_corrupt_log_raises_report_error(tmp_path: Path) -> None:
    (tmp_path / "bad.mcap").write_bytes(b"junk")
    with pytest.raises(ReportError, match=r"bad\.mcap"):
        build_report(tmp_path / "bad.mcap")


def test_salvage_still_works(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["salvage", str(tmp_path / "missing.mcap.part")]) == 1
    assert "cannot salvage" in capsys.readouterr().err


def test_import_is_light() -> None:
    code = "import sys, pytest_marl.evidence.paper_report; print('matplotlib' in sys.modules, 'torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.split() == ["False", "False"]


def test_training_runs_view_iqm_and_probability_of_improvement(run_dir: Path) -> None:
    """Each learner's trials as training runs: IQM with a bootstrap interval that contains it, and a probability
    of improvement matrix whose mirrored cells add up to 1."""
    from pytest_marl.core.stats import bootstrap_ci, interquartile_mean
    from pytest_marl.evidence.paper_report import improvement_matrix

    report = build_report(run_dir)
    text = (run_dir / "report" / "table3.md").read_text()
    assert "### Training runs: interquartile mean and probability of improvement" in text
    learners = [row for row in report.tables[0].learners]
    for row in learners:
        iqm, (low, high) = interquartile_mean(row.lengths), bootstrap_ci(row.lengths)
        assert low <= iqm <= high
        assert f"| {row.name} | {iqm:.2f} [{low:.2f}, {high:.2f}] |" in text
    matrix = improvement_matrix(learners)
    for i in range(len(learners)):
        for j in range(len(learners)):
            assert matrix[i][j] + matrix[j][i] == pytest.approx(1.0)
    assert (run_dir / "report" / "probability_of_improvement.png").is_file()


def test_the_report_reads_what_each_scenario_declares_better(tmp_path: Path) -> None:
    """A scenario on which longer episodes are better (cartpole's declaration, recorded in each case log's
    ``metrics``) marks the longest, says so under its title, and compares training runs the same way round; one
    that does not gate its length (a team return instead) marks no length and compares on reward."""
    from pytest_marl.evidence.paper_report import load_rows, make_table

    logs = tmp_path / "run" / "logs"
    for algorithm, lengths in (("long", [400.0, 420.0]), ("short", [20.0, 22.0])):
        case = f"pole-v1-{algorithm}-random"
        info = case_info(case, algorithm, "random", "pole-v1") | {"metrics": {"mean_episode_length": "higher"}}
        with CaseLogWriter(logs / f"{case}.mcap", {"case": info}) as log:
            for number, length in enumerate(lengths):
                summary = {"mean_episode_length": length, "mean_episode_reward": length, "mean_episode_reward_se": 0}
                log.write("/hpo/trial", {"number": number, "state": "complete", "summary": summary})
    report = build_report(tmp_path / "run", top=1)
    table = report.tables[0]
    assert [table.rows[i].name for i in table.best_length] == ["Random LONG"]
    text = (tmp_path / "run" / "report" / "table3.md").read_text()
    assert "Higher length is better, higher reward is better." in text
    assert "a run of the row's algorithm lasts longer on average than a run of the column's" in text
    assert "| Random LONG | – | 1.00 |" in text  # P(long beats short) = 1 on length, higher is better

    rows = load_rows(sorted(logs.glob("*.mcap")), warn=lambda _: None)
    ((key, group),) = rows.items()
    teams = make_table(key, group, top=1, directions={"return_prey": "higher"})
    assert teams.best_length == set() and teams.compared_on == "reward"


def test_the_report_ranks_the_learners_over_their_re_trained_runs(tmp_path: Path) -> None:
    logs = tmp_path / "run" / "logs"
    for algorithm, values, reference in (("ppo", [60.0, 61.0, 62.0], [66.0, 67.0, 66.5]), ("dqn", [64.0, 65.0], [])):
        case = f"sar-v0-{algorithm}-basha"
        with CaseLogWriter(logs / f"{case}.mcap", {"case": case_info(case, algorithm, "basha", "sar-v0")}) as log:
            runs = {"metric": "mean_episode_length", "higher_is_better": False, "values": values}
            summary = {"case": case, "scenario": "sar-v0", "budget": "long", "reference": "random"}
            log.write("/case/summary", {**summary, "runs": {**runs, "reference": reference}, "verdict": "passed"})
    report = build_report(tmp_path / "run")
    text = (tmp_path / "run" / "report" / "table3.md").read_text()
    assert "## Which learner is best: the re-trained runs" in text
    assert "sar-v0 at long: mean_episode_length (lower is better)" in text
    assert "best: sar-v0-ppo-basha" in text and "random (reference)" in text
    assert "best: sar-v0-ppo-basha" in report.text()


def test_a_run_without_re_trained_runs_has_no_ranking(run_dir: Path) -> None:
    report = build_report(run_dir)
    assert report.ranking == []
    assert "Which learner is best" not in (run_dir / "report" / "table3.md").read_text()
