"""The suite's options checked before any case runs: each bad value is one ``pytest.UsageError`` sentence naming
the option and what is valid (a run name, the heartbeat, threads, episodes, replays, ``--marl-save-baselines`` with
``--marl-strict-baselines``, ``--marl-output DIR`` written with a space where pytest took DIR for a test path, a
folder this run cannot write, a ``--marl-storage`` URL that is no usable database).

Called by the session's constructor (``session.MarlSession``); nothing here keeps state.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import pytest

from ..core import options, shell

RUN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")


def check_options(config: pytest.Config) -> None:
    """Every option value on its own (no registry, no folder touched)."""
    named = config.getoption(options.RUN_OPTION)
    if named is not None and not RUN_NAME.fullmatch(named):
        raise pytest.UsageError(
            f"{options.RUN_OPTION} {named!r} is not a run name; use letters, digits, '.', '_' and '-' "
            "(up to 64, starting with a letter or digit), for example --marl-run=paper-protocol-1"
        )
    if config.getoption(options.HEARTBEAT_OPTION) < 1:
        raise pytest.UsageError(
            f"{options.HEARTBEAT_OPTION} must be a whole number of seconds >= 1 "
            f"(got {config.getoption(options.HEARTBEAT_OPTION)})"
        )
    if not config.getoption(options.OUTAGE_OPTION) >= 0:
        raise pytest.UsageError(
            f"{options.OUTAGE_OPTION} must be a number of seconds >= 0, how long a case waits for a database that "
            f"stopped answering (got {config.getoption(options.OUTAGE_OPTION)}); the default is "
            f"{options.OUTAGE_SECONDS:.0f}"
        )
    if config.getoption(options.LOGGER_OPTION):
        from ..run.loggers import check_loggers, parse_loggers

        try:
            check_loggers(parse_loggers(config.getoption(options.LOGGER_OPTION)), options.LOGGER_OPTION)
        except ValueError as exc:
            raise pytest.UsageError(str(exc)) from None
    if config.getoption(options.SAVE_BASELINES_OPTION) and config.getoption(options.STRICT_BASELINES_OPTION):
        raise pytest.UsageError(
            f"{options.SAVE_BASELINES_OPTION} writes the baselines and {options.STRICT_BASELINES_OPTION} compares "
            "against them: give one or the other"
        )
    if config.getoption(options.REPLAY_OPTION) < 0:
        raise pytest.UsageError(f"{options.REPLAY_OPTION} must be >= 0 (got {config.getoption(options.REPLAY_OPTION)})")
    threads = config.getoption(options.THREADS_OPTION)
    if threads < 1:
        raise pytest.UsageError(
            f"{options.THREADS_OPTION} must be a positive integer, the torch threads of each pytest process "
            f"(got {threads}); the default is 1"
        )
    episodes = config.getoption(options.EPISODES_OPTION)
    if episodes is not None and not 1 <= episodes <= options.MAX_EVAL_EPISODES:
        raise pytest.UsageError(
            f"{options.EPISODES_OPTION} must be between 1 and {options.MAX_EVAL_EPISODES:,} evaluation episodes "
            f"per case (got {episodes:,})"
        )
    if config.getoption(options.SUITE_OPTION):
        misread = value_taken_as_path(config)
        if misread is not None:
            option, value = misread
            raise pytest.UsageError(
                f"{option} {value}: pytest took the existing folder {value} for a test path when it picked its "
                f"rootdir, so the project's [tool.pytest_marl] settings and baselines/ may be missed; write "
                f"{option}={value} (with '=')"
            )


def check_folders(config: pytest.Config, folders: list[tuple[str, Path]]) -> None:
    """Every ``(option, folder)`` this run will write can be created and written, or one sentence naming it (before
    any case runs, so no case fails halfway for it)."""
    for option, folder in folders:
        problem = unwritable(folder)
        if problem is None:
            continue
        given = config.getoption(option)
        what = f"{option} {given}" if given else f"the default of {option}"
        raise pytest.UsageError(
            f"{what}: the folder {folder} {problem}; give a folder this user can create and write, as {option}=DIR"
        )


def storage_schema(url: str) -> str:
    """Create the ``--marl-storage`` schema once, before any worker starts (workers then only add studies); the URL
    as Optuna is given it (a ``postgresql://`` URL names its driver)."""
    from ..run.hpo.storage import create_schema

    try:
        return create_schema(url)
    except Exception as exc:
        raise pytest.UsageError(
            f"{options.STORAGE_OPTION} {shell.redacted(url)}: cannot use it as an Optuna storage "
            f"({shell.first_line(exc)}); give the URL of a database this user can reach, such as "
            "postgresql://user:password@host/database (pip install 'pytest-marl[postgres]') or "
            "sqlite:///file.db"
        ) from None


def unwritable(folder: Path) -> str | None:
    """Why ``folder`` cannot be created or written to, or None when a file can be written in it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"cannot be created ({exc.strerror or exc})"
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        return f"cannot be written ({exc.strerror or exc})"
    return None


def value_taken_as_path(config: pytest.Config) -> tuple[str, str] | None:
    """``(option, DIR)`` when ``--opt DIR`` (a space, not ``=``) made pytest pick another rootdir or config file.

    pytest picks its rootdir from the command line's paths before it knows the plugins' options, so an existing DIR
    after ``--marl-output`` counts as a test path there; the project's pyproject.toml and baselines/ may then be
    missed. Decided by picking the rootdir again without DIR (pytest's own ``determine_setup``)."""
    args = [str(arg) for arg in config.invocation_params.args]
    for index, arg in enumerate(args[:-1]):
        value = args[index + 1]
        if arg not in options.PATH_OPTIONS or value.startswith("-"):
            continue
        if not (config.invocation_params.dir / value).exists():
            continue  # pytest ignores a path that does not exist when it picks the rootdir
        try:
            from _pytest.config.findpaths import determine_setup

            given = config.args if config.args_source == pytest.Config.ArgsSource.ARGS else []
            rootpath, inipath, *_ = determine_setup(
                inifile=config.option.inifilename,
                override_ini=config.option.override_ini,
                args=[str(a) for a in given],
                rootdir_cmd_arg=config.option.rootdir or None,
                invocation_dir=config.invocation_params.dir,
            )
            changed = (rootpath, inipath) != (config.rootpath, config.inipath)
        except Exception:  # another pytest's signature: DIR outside the rootdir is what can mislead
            changed = not (config.invocation_params.dir / value).resolve().is_relative_to(config.rootpath)
        if changed:
            return arg, value
    return None
