"""Case logs in MCAP: one file per case, JSON messages on JSON-schema channels, written atomically.

A log is written to ``<name>.mcap.part`` and renamed to ``<name>.mcap`` only after the MCAP writer has finished
(its summary and index written), so a reader never sees a half-written ``.mcap``. ``flush()`` puts the chunk in
progress on disk (the suite calls it after each HPO trial and each evaluation). An exception inside the writer's
``with`` block (Ctrl-C included) still finishes and renames the file, with ``status = interrupted`` in its
``pytest_marl`` metadata. A process killed outright leaves the ``.part`` file, which the indexed reader cannot open
(MCAP needs its footer); ``salvage`` recovers every record before the chunk that was being written, through mcap's
``StreamReader``, into a complete file.

A write that fails (a full disk) raises ``LogWriteError``: one sentence naming the ``.part`` file, which keeps
every chunk written before (``salvage`` recovers them), so nothing already recorded is lost.

Messages are JSON (schema encoding ``jsonschema``), which Foxglove shows in its raw-message and plot panels.
Nothing here unpickles: reading a log only parses JSON.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from . import __version__
from .core import shell
from .core.topics import CASE_METADATA, STATUS_METADATA, WEIGHTS_ATTACHMENT, schema_of

PART_SUFFIX = ".part"


class LogWriteError(OSError):
    """A case log could not be written (a full disk, say): one sentence naming the file; what was written before
    stays in the ``.part`` file."""

    sentence = True
    """Shown alone as a case's failure (``pytest_marl.plugin.items``)."""

    def __init__(self, partial: Path, error: OSError) -> None:
        reason = "no space left on device" if error.errno in (errno.ENOSPC, errno.EDQUOT) else error.strerror or error
        super().__init__(
            error.errno,
            f"cannot write the case log {partial} ({reason}): everything written to it before is intact, recover it "
            f"with `{shell.PYTHON} -m pytest_marl salvage {partial}`; the run's other files are not affected",
        )
        self.filename = str(partial)

    def __str__(self) -> str:
        return str(self.strerror)


class _DirectFile:
    """A write-only file without a user-space buffer: once the MCAP writer has written a chunk, a killed process
    cannot lose it (a buffered file could keep the chunk's tail in memory until the next chunk)."""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._position = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view) :]
        self._position += len(data)
        return len(data)

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        pass

    def fileno(self) -> int:
        return self._fd

    def close(self) -> None:
        if self._fd >= 0:  # once: the descriptor's number may be reused by another file afterwards
            fd, self._fd = self._fd, -1
            os.close(fd)


def _text(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, sort_keys=True, default=str)


class CaseLogWriter:
    """Writes one case's log; use as a context manager, or call ``close()``."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: Mapping[str, Mapping[str, Any]] | None = None,
        *,
        listeners: Sequence[Callable[[str, Mapping[str, Any]], None]] = (),
    ) -> None:
        self.path = Path(path)
        self.listeners = tuple(listeners)
        """Called with every message after it is written (``--marl-logger``'s ``CaseLoggers.record``)."""
        if self.path.suffix != ".mcap":
            raise ValueError(f"a case log must be named *.mcap (got {self.path.name!r})")
        self.partial = self.path.with_name(self.path.name + PART_SUFFIX)
        self._channels: dict[str, int] = {}
        self._closed = False
        with self._writing():
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = _DirectFile(self.partial)
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        with self._writing():
            self._writer.start(profile="", library=f"pytest-marl {__version__}")
        for name, values in (metadata or {}).items():
            self.metadata(name, values)

    @contextlib.contextmanager
    def _writing(self) -> Iterator[None]:
        """An OSError while writing (ENOSPC: the disk is full) becomes one sentence naming the file."""
        try:
            yield
        except LogWriteError:
            raise
        except OSError as exc:
            raise LogWriteError(self.partial, exc) from exc

    def _channel(self, topic: str, schema: Mapping[str, Any] | None = None) -> int:
        if topic not in self._channels:
            schema = schema or schema_of(topic)
            schema_id = self._writer.register_schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id
            )
        return self._channels[topic]

    def write(
        self,
        topic: str,
        message: Mapping[str, Any],
        time_ns: int | None = None,
        schema: Mapping[str, Any] | None = None,
    ) -> None:
        """One JSON message. ``schema`` (a JSON schema whose ``title`` names it, e.g. ``foxglove.Grid``) is used
        when the topic is first written; by default a topic gets its schema from ``pytest_marl.core.topics``."""
        stamp = time.time_ns() if time_ns is None else time_ns
        data = json.dumps(message, sort_keys=True, default=str).encode()
        with self._writing():
            self._writer.add_message(self._channel(topic, schema), log_time=stamp, data=data, publish_time=stamp)
        for listener in self.listeners:
            listener(topic, message)

    def metadata(self, name: str, values: Mapping[str, Any]) -> None:
        """A metadata record; values that are not strings are stored as JSON text."""
        with self._writing():
            self._writer.add_metadata(name, {str(k): _text(v) for k, v in values.items()})

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        stamp = time.time_ns()
        with self._writing():
            self._writer.add_attachment(create_time=stamp, log_time=stamp, name=name, media_type=media_type, data=data)

    def flush(self) -> None:
        """Write the chunk in progress to disk now: a process killed later cannot lose what was written so far
        (``salvage`` gets it back). Called after each HPO trial and evaluation, not per message."""
        with self._writing():
            self._writer.flush()

    def close(self, status: str = "complete") -> Path:
        if self._closed:
            return self.path
        self._closed = True
        try:
            self.metadata(STATUS_METADATA, {"status": status})
            with self._writing():
                self._writer.finish()
                os.fsync(self._file.fileno())
        finally:
            self._file.close()  # on an error too: the .part file keeps what was written, for ``salvage``
        with self._writing():
            os.replace(self.partial, self.path)
        return self.path

    def __enter__(self) -> CaseLogWriter:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, traceback: Any) -> None:
        if kind is None:
            self.close("complete")
            return
        try:
            # Ctrl-C or a stop request is an interruption; any other exception is the case's own error.
            self.close("error" if issubclass(kind, Exception) else "interrupted")
        except Exception:
            # The interruption hit the writer in the middle of a record: keep the .part file for ``salvage``
            # rather than hide the original error behind this one.
            self._file.close()


@dataclass
class CaseLog:
    """A log read back as plain Python objects."""

    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    messages: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)

    @property
    def status(self) -> str:
        return self.metadata.get(STATUS_METADATA, {}).get("status", "unknown")

    def info(self, name: str = CASE_METADATA) -> dict[str, Any]:
        """A metadata record with its JSON values decoded (``log.info()["seed"]`` is an int, ``["hpo"]`` None)."""
        return {key: _decode(value) for key, value in self.metadata.get(name, {}).items()}

    def topic(self, name: str) -> list[dict[str, Any]]:
        """The messages of one topic in log-time order (empty when the topic was never written)."""
        return self.messages.get(name, [])


def load_weights(log: CaseLog, name: str = WEIGHTS_ATTACHMENT) -> dict[str, Any]:
    """The policy weights attached to a log, loaded with ``torch.load(weights_only=True)``: tensors only, never
    arbitrary pickled objects."""
    import io

    import torch

    if name not in log.attachments:
        raise KeyError(f"{log.path} has no attachment {name!r} (it has: {', '.join(log.attachments) or 'none'})")
    return torch.load(io.BytesIO(log.attachments[name]), weights_only=True)


def _decode(value: str) -> Any:
    try:
        return json.loads(value)
    except ValueError:
        return value  # a plain string was stored as itself


def read_log(path: str | os.PathLike[str]) -> CaseLog:
    """Read a finished ``.mcap`` log; a ``.part`` file needs ``salvage`` first."""
    path = Path(path)
    log = CaseLog(path)
    with open(path, "rb") as handle:
        try:
            reader = make_reader(handle)
            for _, channel, message in reader.iter_messages(log_time_order=True):
                log.messages.setdefault(channel.topic, []).append(json.loads(message.data))
            log.metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
            log.attachments = {record.name: record.data for record in reader.iter_attachments()}
        except (McapError, EOFError, ValueError, KeyError) as exc:
            raise ValueError(
                f"{path} is not a complete MCAP log ({type(exc).__name__}: {exc}); recover what it holds with "
                f"`{shell.PYTHON} -m pytest_marl salvage {path}`"
            ) from None
    return log


def log_files(path: str | os.PathLike[str]) -> list[Path]:
    """The case logs of a run: ``path`` is a run folder, its ``logs/`` folder or one ``.mcap`` file. Interrupted
    ``.mcap.part`` files are listed too (sorted by name); ``read_run`` leaves them out."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist: give a run folder, its logs/ folder or a .mcap case log")
    if path.is_file():
        return [path]
    folder = path / "logs" if (path / "logs").is_dir() else path
    return sorted(p for p in folder.iterdir() if p.name.endswith((".mcap", ".mcap" + PART_SUFFIX)))


def read_run(path: str | os.PathLike[str]) -> dict[str, CaseLog]:
    """Every finished case log of a run, by case id (interrupted ``.part`` files need ``salvage`` first)."""
    logs = [read_log(p) for p in log_files(path) if p.suffix == ".mcap"]
    return {log.info().get("case", log.path.stem): log for log in logs}


def _records(path: Path) -> Iterator[Any]:
    """Every record that can be decoded, stopping quietly at the first damaged or missing byte."""
    with open(path, "rb") as handle:
        try:
            yield from StreamReader(handle).records
        except (McapError, EOFError, ValueError, KeyError):
            return


def _salvaged_schema(record: Schema) -> dict[str, Any]:
    """The schema a salvaged message was written with (a replay's ``foxglove.Grid`` stays a ``foxglove.Grid``)."""
    try:
        schema = json.loads(record.data)
    except ValueError:
        schema = {}
    return {**(schema if isinstance(schema, dict) else {}), "title": record.name}


def salvage(path: str | os.PathLike[str], output: str | os.PathLike[str] | None = None) -> CaseLog:
    """Recover what an interrupted log holds into a complete ``.mcap`` (default: the name without ``.part``)."""
    path = Path(path)
    target = Path(output) if output else path.with_name(path.name.removesuffix(PART_SUFFIX))
    if target.suffix != ".mcap":
        target = target.with_suffix(".mcap")
    if target.resolve() == path.resolve():
        raise ValueError(f"salvage writes a new file: give an output path other than {path}")
    # Read everything first: the new file's own ".part" may be the very file being salvaged.
    records = list(_records(path))
    if not any(isinstance(record, (Message, Metadata, Attachment)) for record in records):
        what = "is empty" if path.stat().st_size == 0 else "holds no MCAP record that can be read"
        raise ValueError(
            f"{path} {what}: nothing to recover, and no log was written; salvage takes the .mcap.part file that an "
            "interrupted case left in its run's logs/ folder"
        )
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    writer = CaseLogWriter(target)
    try:
        for record in records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message) and record.channel_id in channels:
                channel = channels[record.channel_id]
                schema = schemas.get(channel.schema_id)
                writer.write(
                    channel.topic,
                    json.loads(record.data),
                    time_ns=record.log_time,
                    schema=_salvaged_schema(schema) if schema is not None else None,
                )
            elif isinstance(record, Metadata) and record.name != STATUS_METADATA:
                writer.metadata(record.name, dict(record.metadata))
            elif isinstance(record, Attachment):
                writer.attach(record.name, record.data, record.media_type)
        writer.metadata("salvaged_from", {"path": str(path)})
    except BaseException:
        writer.close("interrupted")
        raise
    writer.close("salvaged")
    return read_log(target)
