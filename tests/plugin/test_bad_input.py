"""Bad input as users met it (the tracker's issue 12): each ends in one sentence that names the option, file or
parameter, what was wrong and what is valid, before any case runs where that can be known before; the full
traceback only under ``--tb=long`` / ``-vv``; and nothing already written is lost.
"""

from __future__ import annotations

import errno
import json
import os
import re
import stat
from pathlib import Path

import pytest

from pytest_marl import logs
from pytest_marl.__main__ import main
from pytest_marl.core.shell import PYTHON
from pytest_marl.evidence import baselines
from pytest_marl.logs import read_log, salvage

SWEEP = [
    "--marl-suite",
    "--marl-budget=smoke",
    "--marl-algorithms",
    "sweep",
    "--marl-eval-episodes",
    "20",
    "--marl-replay-episodes",
    "0",
]
"""One fast case: the scripted sweep on 20 episodes (about a second)."""

LEARNERS = """
import os
from pytest_marl.spec import AlgorithmSpec, ScenarioSpec
from pytest_marl_algorithms.random_policy import RandomAlgorithm


class Boom(RandomAlgorithm):
    @staticmethod
    def suggest(trial):
        return {"x": trial.suggest_float("x", 0.0, 1.0)}

    def train(self, run):
        my_helper()


def my_helper():
    raise RuntimeError("my learner blew up")


class Killed(Boom):
    def train(self, run):
        os.kill(os.getpid(), 9)


class Calm(Boom):
    def train(self, run):
        pass


def pytest_marl_register_algorithms(config):
    return [
        AlgorithmSpec(name="boom", factory="conftest:Boom", description="raises in train"),
        AlgorithmSpec(name="killed", factory="conftest:Killed", description="killed by the OS in train"),
        AlgorithmSpec(name="calm", factory="conftest:Calm", description="a learner that learns nothing"),
    ]


def pytest_marl_register_scenarios(config):
    return ScenarioSpec(
        id="typo-v0",
        parallel_env="pytest_marl_scenarios.sar.parallel_env:make_parallel_env",
        batched_env="pytest_marl_scenarios.sar.torchrl_env:make_batched_env",
        params={"grid_width": "twenty"},
    )
"""


def usage_error(result: pytest.RunResult) -> str:
    """The usage error's text, after checking that it is all the session said (a few lines, no traceback)."""
    assert result.ret == pytest.ExitCode.USAGE_ERROR, result.stdout.str() + result.stderr.str()
    lines = [line for line in result.stderr.lines if line.strip()]
    assert 0 < len(lines) < 15, lines
    assert not any("Traceback" in line or "INTERNALERROR" in line for line in lines), lines
    (error,) = [line for line in lines if line.startswith("ERROR: ")]
    return error


def failure_report(result: pytest.RunResult) -> list[str]:
    """The lines of the FAILURES section, without its heading and the case's title line."""
    lines = result.outlines
    start = next(i for i, line in enumerate(lines) if "= FAILURES =" in line)
    end = next(i for i in range(start + 1, len(lines)) if lines[i].startswith("=="))
    return [line for line in lines[start + 2 : end] if line.strip()]


@pytest.mark.parametrize("value", ["0", "-3"])
def test_torch_threads_must_be_positive(pytester: pytest.Pytester, value: str) -> None:
    error = usage_error(pytester.runpytest(*SWEEP, "--marl-torch-threads", value))
    assert error == (
        f"ERROR: --marl-torch-threads must be a positive integer, the torch threads of each pytest process "
        f"(got {value}); the default is 1"
    )
    assert not (pytester.path / "marl-runs").exists()  # refused before anything ran


@pytest.mark.parametrize("value", ["-1", "nan"])
def test_the_storage_outage_wait_must_be_seconds_of_zero_or_more(pytester: pytest.Pytester, value: str) -> None:
    error = usage_error(pytester.runpytest(*SWEEP, "--marl-storage-outage", value))
    assert error == (
        f"ERROR: --marl-storage-outage must be a number of seconds >= 0, how long a case waits for a database that "
        f"stopped answering (got {float(value)}); the default is 40"
    )
    assert not (pytester.path / "marl-runs").exists()


@pytest.mark.parametrize(("value", "shown"), [("0", "0"), ("-5", "-5"), ("100000000", "100,000,000")])
def test_eval_episodes_must_be_between_1_and_the_maximum(pytester: pytest.Pytester, value: str, shown: str) -> None:
    error = usage_error(pytester.runpytest("--marl-suite", "--marl-algorithms", "sweep", "--marl-eval-episodes", value))
    assert (
        error == f"ERROR: --marl-eval-episodes must be between 1 and 100,000 evaluation episodes per case (got {shown})"
    )


def test_the_episode_maximum_is_in_the_help(pytester: pytest.Pytester) -> None:
    text = " ".join(pytester.runpytest("--help").stdout.str().split())
    assert "evaluation episodes per case, 1 to 100,000" in text
    assert "write --marl-output=DIR (with '=':" in text


@pytest.mark.parametrize(
    ("toml", "expected"),
    [
        (
            "[tool.pytest_marl]\nthresholds = 5\n",
            "[tool.pytest_marl] thresholds in * must be a table, *(got thresholds = 5)",
        ),
        (
            "[tool.pytest_marl]\nrobustness = 5\n",
            "[tool.pytest_marl] robustness in * must be a table, *(got robustness = 5)",
        ),
        ("[tool.pytest_marl]\ngate = 5\n", "[tool.pytest_marl] gate in * must be a table, *(got gate = 5)"),
        (
            "[tool.pytest_marl.gate]\nmin_effect = 5\n",
            "[tool.pytest_marl.gate] min_effect in * must be a table of metric = number, *(got min_effect = 5)",
        ),
    ],
)
def test_a_setting_that_must_be_a_table_is_one_usage_error(pytester: pytest.Pytester, toml: str, expected: str) -> None:
    pytester.makepyprojecttoml(toml)
    error = usage_error(pytester.runpytest(*SWEEP))
    assert re.fullmatch(".*".join(map(re.escape, f"ERROR: {expected}".split("*"))), error), error
    assert str(pytester.path / "pyproject.toml") in error


def test_a_threshold_key_that_matches_no_case_is_warned_once(pytester: pytest.Pytester) -> None:
    pytester.makepyprojecttoml(
        "[tool.pytest_marl.thresholds]\n"
        '"nomatch-*" = { success_rate = ">= 0" }\n'
        '"sar-v0-ppo-*@long" = { mean_episode_length = "<= 67.5" }\n'  # another algorithm and budget: no warning
    )
    result = pytester.runpytest(*SWEEP, "--collect-only", "-q")
    warned = [line for line in result.outlines if "matches no case" in line]
    assert len(warned) == 1, result.stdout.str()
    assert "[tool.pytest_marl.thresholds] key 'nomatch-*' matches no case" in warned[0]
    assert "sar-v0-ppo" not in result.stdout.str()


# --- baselines -------------------------------------------------------------------------------------------------------


def _baseline(**changes: object) -> dict:
    data = {
        "format": baselines.FORMAT,
        "case": "sar-v0-sweep",
        "scenario": "sar-v0",
        "algorithm": "sweep",
        "hpo": None,
        "budget": "smoke",
        "unit": "episode",
        "samples": {"rewards": [1.0, 2.0, 3.0], "lengths": [50, 60, 70], "successes": [1, 1, 0]},
        "summary": {},
        "provenance": {},
        "scenario_params": {},
        "variations": [
            {"overrides": {"grid_width": 15}, "rewards": [1.0, 2.0], "lengths": [5, 6], "successes": [0, 1]}
        ],
    }
    data.update(changes)
    return data


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (json.dumps(_baseline(samples=[])), "samples must be an object with rewards, lengths, successes (got [])"),
        (json.dumps(_baseline(variations="x")), "variations must be a list of objects (got 'x')"),
        (
            json.dumps(_baseline()).replace("[1.0, 2.0, 3.0]", "[1.0, NaN, 3.0]"),
            "samples['rewards'][1] must be a finite number (got nan)",
        ),
        (
            json.dumps(_baseline()).replace("[1.0, 2.0, 3.0]", "[1.0, Infinity, 3.0]"),
            "samples['rewards'][1] must be a finite number (got inf)",
        ),
        (
            json.dumps(_baseline()).replace("[1.0, 2.0, 3.0]", "[1.0, true, 3.0]"),
            "samples['rewards'][1] must be a number (got True)",
        ),
        (
            json.dumps(_baseline(variations=[{"overrides": {}, "rewards": "x", "lengths": [], "successes": []}])),
            "variations[0].rewards must be a list of numbers (got 'x')",
        ),
        (json.dumps(_baseline(variations=[{"rewards": [1.0]}])), "variations[0].overrides must be an object"),
        (
            json.dumps(_baseline()).replace("[1, 1, 0]", "[1, 1]"),
            "samples must hold one value per episode or trial in each of rewards, lengths, successes",
        ),
    ],
)
def test_a_malformed_baseline_is_one_value_error_naming_file_and_field(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "sar-v0-sweep@smoke.json"
    path.write_text(text)
    with pytest.raises(ValueError) as raised:
        baselines.load(path)
    assert str(raised.value).startswith(f"baseline {path}: "), raised.value
    assert message in str(raised.value)
    assert "\n" not in str(raised.value)


def test_a_baseline_that_is_not_utf8_is_named(tmp_path: Path) -> None:
    path = tmp_path / "sar-v0-sweep@smoke.json"
    path.write_bytes(b'{"format": 1, "case": "\xff\xfe"}')
    with pytest.raises(ValueError, match=r"^baseline .*sar-v0-sweep@smoke\.json is not UTF-8 text \(byte 23"):
        baselines.load(path)


def test_a_well_formed_baseline_still_loads(tmp_path: Path) -> None:
    path = tmp_path / "sar-v0-sweep@smoke.json"
    path.write_text(json.dumps(_baseline()))
    assert baselines.load(path).variations[0]["overrides"] == {"grid_width": 15}


def test_a_malformed_baseline_fails_its_case_with_one_line(pytester: pytest.Pytester) -> None:
    (pytester.path / "baselines").mkdir()
    path = pytester.path / "baselines" / "sar-v0-sweep@smoke.json"
    path.write_text(json.dumps(_baseline(samples=[])))
    result = pytester.runpytest(*SWEEP)
    result.assert_outcomes(failed=1)
    assert failure_report(result) == [
        f"sar-v0-sweep: baseline {path}: samples must be an object with rewards, lengths, successes (got []); "
        "re-record it with --marl-save-baselines"
    ]


# --- a case's own failure --------------------------------------------------------------------------------------------


def test_a_scenario_registered_with_a_wrong_parameter_fails_with_its_sentence(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(LEARNERS)
    result = pytester.runpytest("--marl-suite", "--marl-algorithms", "random", "--marl-scenarios", "typo-v0")
    result.assert_outcomes(failed=1)
    assert failure_report(result) == [
        "typo-v0-random: scenario typo-v0 is registered with parameters it rejects ({'grid_width': 'twenty'}): "
        "grid_width must be an integer in 1..1024 (got 'twenty'); fix the parameters of its ScenarioSpec"
    ]
    long = pytester.runpytest("--marl-suite", "--marl-algorithms", "random", "--marl-scenarios", "typo-v0", "--tb=long")
    assert len(failure_report(long)) > 20  # the whole traceback when asked for


def test_an_algorithm_that_raises_shows_its_own_frames_only(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(LEARNERS)
    args = ["--marl-suite", "--marl-algorithms", "boom", "--marl-hpo", "random", "--marl-scenarios", "sar-v0"]
    args += ["--marl-budget=smoke"]  # a study: its frames (pytest_marl/run/hpo/) are what --tb=long adds
    result = pytester.runpytest(*args)
    result.assert_outcomes(failed=1)
    report = failure_report(result)
    text = "\n".join(report)
    assert len(report) < 15, text
    assert "conftest.py:" in text and "my_helper()" in text and "E   RuntimeError: my learner blew up" in text
    for hidden in ("pytest_marl/", "optuna/", "_pytest/", "pluggy/"):
        assert hidden not in text, text
    assert len(result.outlines) < 40, result.stdout.str()
    line = pytester.runpytest(*args, "--tb=line")
    assert len(line.outlines) < 25, line.stdout.str()
    assert any("my learner blew up" in out for out in line.outlines)
    full = failure_report(pytester.runpytest(*args, "--tb=long"))
    assert len(full) > 100 and any("pytest_marl/run/hpo/study.py" in out for out in full)


def _fill_the_disk_after(limit: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """The case log's file takes ``limit`` bytes, then every write fails as on a full disk."""
    write = logs._DirectFile.write

    def full(self: logs._DirectFile, data: bytes) -> int:
        if self._position + len(data) > limit:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return write(self, data)

    monkeypatch.setattr(logs._DirectFile, "write", full)


def test_a_full_disk_names_the_log_and_keeps_what_was_written(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    _fill_the_disk_after(4096, monkeypatch)
    result = pytester.runpytest(*SWEEP, "--marl-log-dir=logs")
    result.assert_outcomes(failed=1)
    part = pytester.path / "logs" / "sar-v0-sweep.mcap.part"
    assert failure_report(result) == [
        f"sar-v0-sweep: cannot write the case log {part} (no space left on device): everything written to it "
        f"before is intact, recover it with `{PYTHON} -m pytest_marl salvage {part}`; the run's other files are not "
        "affected"
    ]
    monkeypatch.undo()
    recovered = salvage(part)
    assert recovered.info()["case"] == "sar-v0-sweep"  # what was written before the disk filled


def test_a_full_disk_while_writing_the_journal_names_it_and_rolls_the_write_back(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    import optuna

    pytester.makeconftest(LEARNERS)
    fsync = os.fsync
    journal = pytester.path / "runs" / "full" / "optuna.journal"
    state = {"writes": 0}

    def full(fd: int) -> None:  # the journal's 10th write (in the first trial) is torn by a full disk
        if os.path.realpath(f"/proc/self/fd/{fd}") == str(journal):
            state["writes"] += 1
            if state["writes"] == 10:
                os.ftruncate(fd, os.fstat(fd).st_size - 5)
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        fsync(fd)

    monkeypatch.setattr(os, "fsync", full)
    args = ["--marl-suite", "--marl-algorithms", "calm", "--marl-hpo", "random", "--marl-scenarios", "sar-v0"]
    args += ["--marl-budget=smoke"]  # trials write the journal; ci's no-study case writes only its seeds
    result = pytester.runpytest(*args, "--marl-output=runs", "--marl-run", "full", "--marl-replay-episodes", "0")
    monkeypatch.setattr(os, "fsync", fsync)  # (not undo(): that would undo pytester's chdir too)
    result.assert_outcomes(failed=1)
    (line,) = failure_report(result)
    assert line.startswith(f"sar-v0-calm-random: no space left on device while writing the Optuna journal {journal}: ")
    assert line.endswith("free some space and run the same command with --marl-run full to resume"), line
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(journal)))
    assert optuna.get_all_study_names(storage) == ["full/sar-v0-calm-random"]  # readable: the torn write is gone
    resumed = pytester.runpytest(*args, "--marl-output=runs", "--marl-run", "full", "--marl-replay-episodes", "0")
    assert resumed.parseoutcomes().get("passed") == 1, resumed.stdout.str()[-3000:]


def test_a_full_disk_while_saving_a_baseline_names_it_and_keeps_the_log(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    def full(path: object, data: bytes) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(baselines, "write_bytes_atomically", full)
    result = pytester.runpytest(*SWEEP, "--marl-log-dir=logs", "--marl-save-baselines")
    result.assert_outcomes(failed=1)
    (line,) = failure_report(result)
    target, log = pytester.path / "baselines" / "sar-v0-sweep@smoke.json", pytester.path / "logs" / "sar-v0-sweep.mcap"
    assert line == (
        f"sar-v0-sweep: cannot write the baseline {target} (No space left on device): any baseline already there is "
        f"unchanged and the case's log {log} is complete; free some space, then write the baseline from the log with "
        f"`{PYTHON} -m pytest_marl baselines {log} --to {pytester.path / 'baselines'}`"
    )
    assert read_log(log).status == "complete"


# --- usage errors known before any case runs -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("variation", "reason"),
    [
        ('{"grid_width": "abc"}', "grid_width must be an integer in 1..1024 (got 'abc')"),
        ('{"nope": 1}', "nope"),
    ],
)
def test_an_explicit_variation_that_cannot_be_built_is_a_usage_error(
    pytester: pytest.Pytester, variation: str, reason: str
) -> None:
    error = usage_error(pytester.runpytest(*SWEEP, "--marl-variation", variation))
    assert error.startswith(f"ERROR: --marl-variation '{variation}': scenario sar-v0 cannot be built with it ("), error
    assert reason in error and error.endswith("give only parameters it accepts, with valid values"), error


def test_an_output_folder_that_cannot_be_created_is_a_usage_error(pytester: pytest.Pytester) -> None:
    (pytester.path / "a-file").write_text("")
    error = usage_error(pytester.runpytest(*SWEEP, "--marl-output=a-file/runs"))
    folder = pytester.path / "a-file" / "runs"
    assert error == (
        f"ERROR: --marl-output a-file/runs: the folder {folder} cannot be created (Not a directory); give a folder "
        "this user can create and write, as --marl-output=DIR"
    )
    error = usage_error(pytester.runpytest(*SWEEP, "--marl-log-dir=a-file/logs"))
    assert error.startswith("ERROR: --marl-log-dir a-file/logs: the folder "), error


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_output_folder_is_a_usage_error(pytester: pytest.Pytester) -> None:
    folder = pytester.mkdir("read-only")
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        error = usage_error(pytester.runpytest(*SWEEP, "--marl-output=read-only"))
    finally:
        folder.chmod(stat.S_IRWXU)
    assert error.startswith(f"ERROR: --marl-output read-only: the folder {folder} cannot be written ("), error


def test_output_dir_after_a_space_that_moves_the_rootdir_is_a_usage_error(
    pytester: pytest.Pytester, tmp_path_factory: pytest.TempPathFactory
) -> None:
    pytester.makepyprojecttoml('[tool.pytest_marl.thresholds]\n"sar-v0-sweep" = { success_rate = ">= 0" }\n')
    outside = tmp_path_factory.mktemp("outside")
    error = usage_error(pytester.runpytest(*SWEEP, "--collect-only", "--marl-output", str(outside)))
    assert error == (
        f"ERROR: --marl-output {outside}: pytest took the existing folder {outside} for a test path when it picked "
        "its rootdir, so the project's [tool.pytest_marl] settings and baselines/ may be missed; write "
        f"--marl-output={outside} (with '=')"
    )
    pytester.runpytest(*SWEEP, "--collect-only", f"--marl-output={outside}").assert_outcomes()
    inside = pytester.mkdir("runs")  # inside the project: the rootdir is the same, so the space is harmless
    assert pytester.runpytest(*SWEEP, "--collect-only", "--marl-output", str(inside)).ret == pytest.ExitCode.OK


# --- logs and the command line ---------------------------------------------------------------------------------------


def test_bad_logs_are_reported_and_the_good_ones_still_become_baselines(
    pytester: pytest.Pytester, capsys: pytest.CaptureFixture[str]
) -> None:
    pytester.runpytest(*SWEEP, "--marl-log-dir=logs").assert_outcomes(passed=1)
    bad = pytester.path / "logs" / "aaa-bad.mcap"  # sorted first: it must not stop the good one
    bad.write_bytes(os.urandom(300))
    with pytest.raises(ValueError, match=r"aaa-bad\.mcap is not a complete MCAP log \(InvalidMagic"):
        read_log(bad)
    capsys.readouterr()
    assert main(["baselines", str(pytester.path / "logs"), "--to", str(pytester.path / "baselines")]) == 1
    out, err = capsys.readouterr()
    assert out.splitlines() == [f"wrote {pytester.path / 'baselines' / 'sar-v0-sweep@smoke.json'}"]
    assert len(err.splitlines()) == 1 and err.startswith(f"skipped {bad}: {bad} is not a complete MCAP log"), err


@pytest.mark.parametrize("content", [b"", os.urandom(500)], ids=["empty", "random"])
def test_salvage_refuses_a_file_with_nothing_to_recover(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes
) -> None:
    part = tmp_path / "case.mcap.part"
    part.write_bytes(content)
    with pytest.raises(ValueError, match="nothing to recover, and no log was written"):
        salvage(part)
    assert main(["salvage", str(part)]) == 1
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith(f"cannot salvage {part}: {part} "), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["case.mcap.part"]  # no empty log written


@pytest.mark.slow
def test_a_case_whose_worker_was_killed_has_a_crashed_row(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(LEARNERS)
    result = pytester.runpytest_subprocess(
        "-n", "1", "--marl-suite", "--marl-algorithms", "killed,sweep", "--marl-hpo", "random", "--marl-budget=smoke",
        "--marl-scenarios", "sar-v0", "--marl-eval-episodes", "20", "--marl-log-dir=logs",
    )  # fmt: skip
    result.assert_outcomes(passed=1, failed=1)
    part = pytester.path / "logs" / "sar-v0-killed-random.mcap.part"
    rows = [line for line in result.outlines if line.startswith("sar-v0-killed-random ")]
    assert len(rows) == 1 and rows[0].split()[-1] == "crashed", result.stdout.str()
    assert (
        f"sar-v0-killed-random: crashed (its worker process died); the log it had written so far is {part}: "
        f"recover it with `{PYTHON} -m pytest_marl salvage {part}`"
    ) in result.outlines
    assert read_log(pytester.path / "logs" / "sar-v0-sweep.mcap").status == "complete"  # the other case's log
