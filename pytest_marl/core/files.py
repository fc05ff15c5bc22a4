"""Writing files so that nothing is ever half-written (a reader sees the old file or the whole new one), and
turning results into plain JSON types."""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

JOURNAL_NAME = "optuna.journal"
"""The run's Optuna journal file, in its folder (``hpo.make_storage``); its writes are rolled back when they fail."""


def write_json_atomically(path: str | os.PathLike[str], data: Any) -> Path:
    """Write ``data`` as JSON to a temporary file beside ``path``, then rename it over ``path``."""
    return write_bytes_atomically(path, (json.dumps(data, indent=2, sort_keys=True) + "\n").encode())


def write_bytes_atomically(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename it over ``path``."""
    target = Path(path).resolve()
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, temporary = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(temporary, 0o644)  # mkstemp creates 0600; results are meant to be shared and committed
        os.replace(temporary, target)
    except BaseException:
        os.unlink(temporary)
        raise
    return target


def write_between_markers(path: str | os.PathLike[str], begin: str, end: str, lines: list[str]) -> Path:
    """Replace the lines between the markers ``begin`` and ``end`` of a text file (a generated table in a doc page),
    atomically; SystemExit naming both when the page lacks them."""
    path = Path(path)
    text = path.read_text()
    if begin not in text or end not in text:
        raise SystemExit(f"{path} has no {begin} ... {end} block to write the table into")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    body = "\n".join(lines)
    return write_bytes_atomically(path, f"{head}{begin}\n{body}\n{end}{tail}".encode())


def jsonable(value: Any) -> Any:
    """Plain JSON types: tuples to lists, keys to strings, non-finite floats to None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if value is None or isinstance(value, (str, int, bool)):
        return value
    return str(value)
