"""Progress lines: workers append whole lines to a file, the controller prints each line once and whole."""

from __future__ import annotations

from pathlib import Path

from pytest_marl.plugin.progress import ProgressTail, file_writer


def test_lines_from_several_writers_arrive_whole_and_once(tmp_path: Path) -> None:
    path = tmp_path / "run" / "progress.log"
    seen: list[str] = []
    tail = ProgressTail(path, seen.append, interval=0.01)
    first, second = file_writer(path), file_writer(path)
    first("gw0: trial 1/4")
    second("gw1: trial 1/4\nwith a newline inside")
    tail.drain()
    first("gw0: trial 2/4")
    tail.drain()
    tail.drain()
    assert seen == ["gw0: trial 1/4", "gw1: trial 1/4 with a newline inside", "gw0: trial 2/4"]


def test_a_partly_written_line_waits(tmp_path: Path) -> None:
    path = tmp_path / "progress.log"
    path.write_text("done\nhalf")
    seen: list[str] = []
    tail = ProgressTail(path, seen.append)
    tail.drain()
    assert seen == ["done"]
    with open(path, "a") as handle:
        handle.write(" written\n")
    tail.drain()
    assert seen == ["done", "half written"]


def test_the_thread_stops_and_drains(tmp_path: Path) -> None:
    path = tmp_path / "progress.log"
    seen: list[str] = []
    tail = ProgressTail(path, seen.append, interval=0.01)
    tail.start()
    file_writer(path)("last words")
    tail.stop()
    assert seen == ["last words"]
    assert not tail.is_alive()
