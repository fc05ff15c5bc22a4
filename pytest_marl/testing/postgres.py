"""A throw-away PostgreSQL server from the distribution's own binaries, for tests and benchmarks of shared runs.

``local_server()`` makes a cluster in a temporary folder (``initdb``), starts it on a free port of 127.0.0.1
(``pg_ctl``), creates a database, yields its SQLAlchemy URL and removes everything on exit. As root it runs the
server as the ``postgres`` user (``initdb`` refuses root). ``find_binaries()`` says where ``initdb`` and ``pg_ctl``
are, or why not; ``pip install 'pytest-marl[postgres]'`` brings the Python driver (psycopg 3; psycopg2 works too).
The URL is the form the docs give a user, ``postgresql://`` without a driver (``--marl-storage`` picks the installed
one, ``pytest_marl.run.hpo.slots.storage_url``)::

    from pytest_marl.testing.postgres import local_server

    with local_server() as url:  # postgresql://marl@127.0.0.1:PORT/marl
        ...  # pytest --marl-suite --marl-storage <url> --marl-run NAME, in as many processes as you like
"""

from __future__ import annotations

import contextlib
import glob
import os
import shlex
import shutil
import socket
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

USER = "marl"
DATABASE = "marl"
_RUNNING: dict[str, tuple[Path, str]] = {}
"""URL -> (data folder, server settings) of the servers this process started (for ``stop`` and ``start``)."""


def _as_postgres() -> bool:
    """As root, the server runs as the ``postgres`` user (``initdb`` and ``postgres`` refuse root)."""
    return hasattr(os, "geteuid") and os.geteuid() == 0


def find_binaries() -> tuple[Path, Path]:
    """``(initdb, pg_ctl)`` from PATH or ``/usr/lib/postgresql/<version>/bin``; FileNotFoundError with what to
    install when they are missing."""
    folders = [None, *sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True)]
    for folder in folders:
        initdb, pg_ctl = shutil.which("initdb", path=folder), shutil.which("pg_ctl", path=folder)
        if initdb and pg_ctl:
            return Path(initdb), Path(pg_ctl)
    raise FileNotFoundError(
        "no PostgreSQL server binaries (initdb and pg_ctl on PATH or in /usr/lib/postgresql/*/bin); install them "
        "with `apt-get install postgresql` (or your system's package)"
    )


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _run(args: list[str], as_postgres: bool) -> None:
    command = ["su", "postgres", "-s", "/bin/sh", "-c", shlex.join(args)] if as_postgres else args
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{shlex.join(args)} failed ({done.returncode}): {(done.stderr or done.stdout).strip()}")


@contextlib.contextmanager
def local_server(password: str | None = None) -> Iterator[str]:
    """A running server with database ``marl`` owned by user ``marl``; with ``password``, the server asks for it
    (``scram-sha-256``), else it trusts local connections. Yields the URL (with the password, when given)."""
    initdb, pg_ctl = find_binaries()
    as_postgres = _as_postgres()
    root = Path(tempfile.mkdtemp(prefix="pytest-marl-pg-"))
    data = root / "data"
    port = free_port()
    try:
        args = [str(initdb), "-D", str(data), "-U", USER, "-E", "UTF8", "--no-sync"]
        if password is None:
            args += ["--auth=trust"]
        else:
            (root / "password").write_text(password + "\n")
            args += ["--auth=scram-sha-256", f"--pwfile={root / 'password'}"]
        if as_postgres:
            import pwd

            entry = pwd.getpwnam("postgres")
            for path in (root, *root.iterdir()):
                os.chown(path, entry.pw_uid, entry.pw_gid)
        _run(args, as_postgres)
        settings = f"-p {port} -c listen_addresses=127.0.0.1 -c unix_socket_directories={data} -c fsync=off"
        _run([str(pg_ctl), "-D", str(data), "-o", settings, "-l", str(root / "server.log"), "-w", "start"], as_postgres)
        try:
            _create_database(port, password)
            secret = f":{password}" if password is not None else ""
            url = f"postgresql://{USER}{secret}@127.0.0.1:{port}/{DATABASE}"
            _RUNNING[url] = (data, settings)
            try:
                yield url
            finally:
                _RUNNING.pop(url, None)
        finally:
            with contextlib.suppress(RuntimeError):
                _run([str(pg_ctl), "-D", str(data), "-m", "immediate", "-w", "stop"], as_postgres)
    finally:
        shutil.rmtree(root, ignore_errors=True)


def _create_database(port: int, password: str | None) -> None:
    """``CREATE DATABASE marl`` through whichever driver is installed (psycopg 3, else psycopg2)."""
    try:
        import psycopg as driver
    except ImportError:
        import psycopg2 as driver
    connection = driver.connect(host="127.0.0.1", port=port, user=USER, password=password, dbname="postgres")
    connection.autocommit = True
    with connection.cursor() as cursor:
        cursor.execute(f"CREATE DATABASE {DATABASE} OWNER {USER}")
    connection.close()


def stop(url: str) -> None:
    """Stop the server behind ``url`` now (to test a database that goes away mid-run); ``url`` is one that
    ``local_server()`` yielded in this process."""
    data, _ = _server(url)
    _run([str(find_binaries()[1]), "-D", str(data), "-m", "immediate", "-w", "stop"], _as_postgres())


def start(url: str) -> None:
    """Start again a server that ``stop`` stopped, on the same port and data (the database comes back)."""
    data, settings = _server(url)
    log = data.parent / "server.log"
    _run([str(find_binaries()[1]), "-D", str(data), "-o", settings, "-l", str(log), "-w", "start"], _as_postgres())


def _server(url: str) -> tuple[Path, str]:
    if url not in _RUNNING:
        raise KeyError(f"{url} is not a server local_server() started in this process")
    return _RUNNING[url]
