"""Case logs: round trip, atomic rename, and real interruptions (Ctrl-C and a killed process) in a subprocess."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from pytest_marl.__main__ import main
from pytest_marl.logs import CaseLogWriter, read_log, salvage

WRITER_SCRIPT = textwrap.dedent(
    """
    import sys, time
    from pytest_marl.logs import CaseLogWriter
    with CaseLogWriter(sys.argv[1], {"case": {"id": "sar-v0-sweep"}}) as log:
        for i in range(10**9):
            log.write("/evaluation/episode", {"episode": i, "length": 70, "reward": 0.25, "found": False})
            if i == 20000:
                print("ready", flush=True)
            if i > 20000:
                time.sleep(0.0005)
    """
)


def test_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "run" / "sar-v0-sweep.mcap"
    with CaseLogWriter(path, {"case": {"id": "sar-v0-sweep", "episodes": 3}}) as log:
        for i in range(3):
            log.write("/evaluation/episode", {"episode": i, "length": 10 + i, "reward": 1.5, "found": True})
        log.write("/case/summary", {"mean_episode_length": 11.0})
        log.attach("policy.pt", b"\x00weights", "application/x-torch")
    back = read_log(path)
    assert back.status == "complete"
    assert back.metadata["case"] == {"id": "sar-v0-sweep", "episodes": "3"}
    assert [m["length"] for m in back.messages["/evaluation/episode"]] == [10, 11, 12]
    assert back.messages["/case/summary"] == [{"mean_episode_length": 11.0}]
    assert back.attachments == {"policy.pt": b"\x00weights"}
    with open(path, "rb") as handle:  # a standard MCAP reader sees JSON-schema channels
        schemas = {s.name: s.encoding for s in make_reader(handle).get_summary().schemas.values()}
    assert schemas["pytest_marl.EvaluationEpisode"] == "jsonschema"


def test_only_a_finished_file_gets_the_final_name(tmp_path: Path) -> None:
    path = tmp_path / "case.mcap"
    log = CaseLogWriter(path)
    log.write("/case/summary", {"x": 1})
    assert not path.exists() and log.partial.exists()
    log.close()
    assert path.exists() and not log.partial.exists()


def test_an_exception_still_leaves_a_complete_file(tmp_path: Path) -> None:
    path = tmp_path / "case.mcap"
    with pytest.raises(RuntimeError), CaseLogWriter(path) as log:
        log.write("/case/summary", {"x": 1})
        raise RuntimeError("boom")
    assert read_log(path).status == "error"
    assert read_log(path).topic("/case/summary") == [{"x": 1}]


def test_bad_name_is_rejected(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"a case log must be named \*\.mcap"):
        CaseLogWriter(tmp_path / "case.json")


def _default_sigint() -> None:
    """Run in the child before it starts Python: a background job (``nohup bash .ci/run &``) starts its children with
    SIGINT ignored, and Python installs its KeyboardInterrupt handler only when SIGINT has its default handler."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_writer(path: Path) -> subprocess.Popen:
    command = [sys.executable, "-c", WRITER_SCRIPT, str(path)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, preexec_fn=_default_sigint)
    assert process.stdout.readline().strip() == "ready"
    time.sleep(0.2)
    return process


def test_ctrl_c_leaves_a_complete_or_salvageable_file(tmp_path: Path) -> None:
    path = tmp_path / "case.mcap"
    process = _start_writer(path)
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=30)
    finally:
        process.kill()  # a no-op once it has exited: never leave a writer running after a failure
    if path.exists():  # the usual case: the writer finished the file on its way out
        log = read_log(path)
        assert log.status == "interrupted"
        assert len(log.messages["/evaluation/episode"]) > 20000
    else:  # Ctrl-C landed inside the MCAP writer: the .part file must still give back its finished chunks
        log = salvage(path.with_name("case.mcap.part"))
        assert log.status == "salvaged" and len(log.messages["/evaluation/episode"]) > 10000


def test_a_killed_writer_leaves_a_salvageable_part_file(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "case.mcap"
    process = _start_writer(path)
    process.kill()
    process.wait(timeout=30)
    partial = path.with_name("case.mcap.part")
    assert not path.exists() and partial.exists()
    with pytest.raises(ValueError, match="python -m pytest_marl salvage"):
        read_log(partial)
    assert main(["salvage", str(partial)]) == 0
    assert "salvaged" in capsys.readouterr().out
    log = read_log(path)
    episodes = [m["episode"] for m in log.messages["/evaluation/episode"]]
    assert log.status == "salvaged"
    assert log.metadata["case"] == {"id": "sar-v0-sweep"}
    assert len(episodes) > 10000 and episodes == list(range(len(episodes)))  # a prefix, nothing invented


def test_salvage_refuses_to_overwrite_its_input(tmp_path: Path) -> None:
    path = tmp_path / "case.mcap"
    with CaseLogWriter(path) as log:
        log.write("/case/summary", {"x": 1})
    with pytest.raises(ValueError, match="give an output path other than"):
        salvage(path)


def test_a_run_reads_back_by_case_leaving_interrupted_files_out(tmp_path: Path) -> None:
    from pytest_marl.logs import log_files, read_run

    logs = tmp_path / "run" / "logs"
    for case in ("sar-v0-sweep", "sar-v0-random"):
        with CaseLogWriter(logs / f"{case}.mcap", metadata={"case": {"case": case}}) as log:
            log.write("/case/summary", {"case": case})
    (logs / "sar-v0-ppo-basha.mcap.part").write_bytes(b"")
    assert [p.name for p in log_files(tmp_path / "run")] == [
        "sar-v0-ppo-basha.mcap.part",
        "sar-v0-random.mcap",
        "sar-v0-sweep.mcap",
    ]
    run = read_run(tmp_path / "run")
    assert sorted(run) == ["sar-v0-random", "sar-v0-sweep"]
    assert run["sar-v0-sweep"].topic("/case/summary") == [{"case": "sar-v0-sweep"}]
    assert log_files(logs / "sar-v0-sweep.mcap") == [logs / "sar-v0-sweep.mcap"]
    with pytest.raises(FileNotFoundError, match="does not exist: give a run folder"):
        log_files(tmp_path / "nowhere")
