"""Commands the suite prints for a user to paste (salvage a log, build the report, reproduce a variation): they
start with the interpreter that is running, so they work whether or not the user's virtual environment is
activated."""

from __future__ import annotations

import shlex
import sys

PYTHON = shlex.quote(sys.executable or "python")
"""This interpreter, quoted for a POSIX shell (``/path/to/.venv/bin/python``)."""


def command(*words: str) -> str:
    """``python -m ...`` with this interpreter: ``command("-m", "pytest_marl", "report", path)``."""
    return " ".join([PYTHON, *words])
