"""Commands the suite prints for a user to paste (salvage a log, build the report, reproduce a variation): they
start with the interpreter that is running, so they work whether or not the user's virtual environment is
activated. Also how a database URL and a driver's error are shown in one line (no password, no traceback)."""

from __future__ import annotations

import shlex
import sys
from collections.abc import Iterator

PYTHON = shlex.quote(sys.executable or "python")
"""This interpreter, quoted for a POSIX shell (``/path/to/.venv/bin/python``)."""


def command(*words: str) -> str:
    """``python -m ...`` with this interpreter: ``command("-m", "pytest_marl", "report", path)``."""
    return " ".join([PYTHON, *words])


def redacted(url: str | None) -> str:
    """A storage URL as it may be printed: ``postgresql://user:***@host/db`` (no password)."""
    if not url:
        return "(the journal file)"
    scheme, sep, rest = url.partition("://")
    if not sep or "@" not in rest:
        return url
    credentials, _, host = rest.rpartition("@")
    user = credentials.split(":", 1)[0]
    return f"{scheme}://{user}{':***' if ':' in credentials else ''}@{host}"


def causes(error: BaseException | None) -> Iterator[BaseException]:
    """``error`` and every exception that led to it (``__cause__``, else ``__context__``), each once."""
    seen = set()
    while error is not None and id(error) not in seen:
        yield error
        seen.add(id(error))
        error = error.__cause__ or error.__context__


def first_line(error: BaseException) -> str:
    """An exception's first meaningful line, without SQLAlchemy's "(Background on this error ...)" tail or the
    driver's class-name prefix: ``connection to server at "127.0.0.1", port 5432 failed: Connection refused``."""
    text = str(getattr(error, "orig", None) or error)
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("(Background on this error"):
            if line.startswith("(") and ")" in line:
                line = line.split(")", 1)[1].strip()
            return line.replace("FATAL:  ", "")
    return type(error).__name__
