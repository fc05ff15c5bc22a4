"""Progress lines of long cases (trials done, best so far, time left) that never garble pytest's output.

Run serially, a case writes its lines straight to the terminal with capture suspended, between pytest's own
lines. Under pytest-xdist a worker has no terminal: it appends its lines to ``progress.log`` in the run's folder
(one short ``write`` per line, so lines from several workers never interleave), and the controller tails that file
from a background thread and prints each line whole.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

PROGRESS_FILE = "progress.log"


def terminal_writer(config: Any) -> Callable[[str], None] | None:
    capture = config.pluginmanager.getplugin("capturemanager")
    reporter = config.pluginmanager.getplugin("terminalreporter")
    if reporter is None:
        return None

    def show(line: str) -> None:
        # Start on a fresh line even when pytest (or xdist) left a row of dots open.
        if getattr(getattr(reporter, "_tw", None), "width_of_current_line", 0):
            reporter.write("\n")
        reporter.write_line(line)

    def write(line: str) -> None:
        if capture is None:
            show(line)
            return
        with capture.global_and_fixture_disabled():
            show(line)

    return write


def file_writer(path: Path) -> Callable[[str], None]:
    def write(line: str) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a", encoding="utf-8") as handle:
            handle.write(line.replace("\n", " ") + "\n")

    return write


class ProgressTail(threading.Thread):
    """The controller's side: prints every new line of a workers' progress file."""

    def __init__(self, path: Path, emit: Callable[[str], None], interval: float = 1.0) -> None:
        super().__init__(name="pytest-marl-progress", daemon=True)
        self.path, self.emit, self.interval = path, emit, interval
        self.stopped = threading.Event()
        self.offset = 0

    def run(self) -> None:
        while not self.stopped.wait(self.interval):
            self.drain()

    def drain(self) -> None:
        if not self.path.exists():
            return
        with open(self.path, encoding="utf-8") as handle:
            handle.seek(self.offset)
            text = handle.read()
        complete = text[: text.rfind("\n") + 1]  # a line still being written waits for the next poll
        self.offset += len(complete.encode("utf-8"))
        for line in complete.splitlines():
            self.emit(line)

    def stop(self) -> None:
        self.stopped.set()
        self.join(timeout=5)
        self.drain()
