"""The pytest items of the suite: one ``MarlCase`` per case, one ``RegistrationFailure`` per broken plugin, under
the ``MarlSuite`` node (``pytest-marl::case[sar-v0-sweep]``).

A case's result travels to the controller on ``report.user_properties`` (``RESULT_KEY``), never through globals, so
the summary works under ``pytest -n``. Importing this module stays light (no torch): ``MarlCase.runtest`` imports
the runner only when a case runs. The items reach the session's state (folders, storage, progress, the gate) through
the ``CaseSession`` they are given; they never import the session module.

A case's failure is short: a missed threshold or a regression is one line per miss (``CaseFailed``); an error that
one sentence says in full (``CaseError``, a case log that cannot be written) is that sentence; any other error
shows the algorithm's own frames and the cause, without the suite's, Optuna's, pytest's and pluggy's frames.
``--tb=long``, ``-vv`` or ``--full-trace`` show the full traceback.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import pytest

from ..core import options, shell, topics
from ..core.case import Case, case_metadata
from ..core.files import JOURNAL_NAME
from ..core.metrics import lead
from ..evidence.ranking import RUNS_KEY, runs_of

if TYPE_CHECKING:
    from ..evidence.gate import BaselineCheck, GateSettings
    from ..run.runner import CaseOutcome, RunContext

RESULT_KEY = "marl"
"""Key of the case summary in ``report.user_properties``."""

SUITE_NODE = "pytest-marl"
"""Node id of the parent of every case: cases read ``pytest-marl::case[sar-v0-sweep]``."""


class CaseSession(Protocol):
    """What a case item reads of its session (``session.MarlSession`` is one): typed here, so the items never import
    the session module (which imports them)."""

    config: pytest.Config
    run_id: str
    gate_settings: GateSettings
    scenario_checks: dict[str, str | None]
    """Scenario id -> why it rejects its registered parameters (None: it accepts them), checked once."""
    loggers: tuple[str, ...]
    """``--marl-logger``'s names: the torchrl loggers each case also writes through."""
    shared_run: bool
    process_tag: str

    def run_dir(self) -> Path: ...

    def case_log(self, case_id: str, final: bool = False) -> Path: ...
    def baselines_dir(self) -> Path: ...
    def run_context(self) -> RunContext: ...
    def progress_writer(self, case_id: str) -> Callable[[str], None]: ...
    def check_baseline(self, case: Case, outcome: CaseOutcome) -> BaselineCheck: ...


class CaseFailed(Exception):
    """A case ran but missed a threshold or regressed against its baseline; ``reasons`` are one line each."""

    def __init__(self, reasons: list[str]) -> None:
        super().__init__("; ".join(reasons))
        self.reasons = reasons


class CaseError(Exception):
    """A case could not run, for a reason this one sentence says in full (what was wrong, what is valid)."""

    sentence = True
    """Shown alone as the case's failure (the traceback only under ``--tb=long`` or ``-vv``)."""


_HIDDEN_PACKAGES = ("pytest_marl", "optuna", "_pytest", "pluggy")
"""Packages whose frames a case's failure leaves out: the suite's machinery, not the algorithm's code."""


def _hidden_dirs() -> tuple[str, ...]:
    import importlib.util

    dirs = []
    for name in _HIDDEN_PACKAGES:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.submodule_search_locations:
            dirs += [os.path.join(os.path.realpath(d), "") for d in spec.submodule_search_locations]
    return tuple(dirs)


class _NoOptunaTraceback(logging.Filter):
    """Optuna logs a failed trial's whole traceback; the case's failure shows the error already, so the log keeps
    the one-line warning only (the traceback stays under ``--tb=long`` / ``-vv``)."""

    def filter(self, record: logging.LogRecord) -> bool:
        record.exc_info = None
        record.exc_text = None
        return True


class MarlCase(pytest.Item):
    """One evaluation case; its outcome is its thresholds and its baseline, its summary row travels on the report."""

    def __init__(self, *, case: Case, marl_session: CaseSession, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.case = case
        self.marl_session = marl_session
        """The suite session's state (pytest's own ``self.session`` is the pytest session)."""
        self.collision: str | None = None
        """Set by the session where a name the case uses was registered by two entry points: the case fails so."""
        self.add_marker("marl")
        self.extra_keyword_matches.update({case.scenario.id, case.algorithm.name, *([case.hpo] if case.hpo else [])})

    def runtest(self) -> None:
        case, session = self.case, self.marl_session
        if self.collision is not None:
            pytest.fail(self.collision, pytrace=False)
        _check_scenario_params(case, session)
        log_path = session.case_log(case.id)
        optuna_log = logging.getLogger("optuna.study._optimize")
        quiet = _NoOptunaTraceback()
        if not _full_traceback(session.config):
            optuna_log.addFilter(quiet)
        try:
            self._run(log_path)
        finally:
            optuna_log.removeFilter(quiet)

    def _run(self, log_path: Path) -> None:
        from ..evidence.baselines import provenance
        from ..evidence.gate import verdict
        from ..logs import CaseLogWriter
        from ..run.loggers import CaseLoggers
        from ..run.runner import run_case  # torch, optuna and the algorithm are imported only now

        case, session = self.case, self.marl_session
        metadata = {
            topics.CASE_METADATA: case_metadata(case),
            topics.PROVENANCE_METADATA: provenance(case.seed, session.config.rootpath),
        }
        started = time.monotonic()
        process = session.process_tag if session.shared_run else None  # a named run: each process its own folder
        loggers = CaseLoggers(session.loggers, session.run_dir(), case.id, process=process)  # --marl-logger's runs
        with contextlib.closing(loggers), CaseLogWriter(log_path, metadata=metadata, listeners=[loggers.record]) as log:
            loggers.describe(metadata[topics.CASE_METADATA])
            try:
                outcome = run_case(case, session.run_context(), progress=session.progress_writer(case.id), log=log)
                if outcome.ran_retraining:  # in a shared run, the complete log takes the case's own name
                    log.path = log_path = session.case_log(case.id, final=True)
                result = outcome.summary
                check = session.check_baseline(case, outcome)
                judged = verdict(case, outcome, baseline=check, settings=session.gate_settings)
            except Exception as exc:
                if _interrupted_by_ctrl_c(exc):
                    # Optuna 5.1 turns a Ctrl-C that lands while it stores a trial into an UnboundLocalError of
                    # its own; give pytest back the interruption, so the session stops and the log says so.
                    log.write(topics.SUMMARY, {"case": case.id, "verdict": "interrupted"})
                    raise KeyboardInterrupt from exc
                if getattr(exc, "sentence", False) and isinstance(exc, OSError):
                    raise  # the log itself cannot be written: nothing more can go into it
                sentence = _error_sentence(
                    exc,
                    storage=session.config.getoption(options.STORAGE_OPTION),
                    run_id=session.run_id,
                    partial=log.partial,
                )
                if sentence is not None:
                    raise CaseError(sentence) from exc
                log.write(
                    topics.SUMMARY, {"case": case.id, "verdict": "error", "error": f"{type(exc).__name__}: {exc}"}
                )
                raise
            row = {
                "case": case.id,
                "scenario": case.scenario.id,
                "algorithm": case.algorithm.name,
                "hpo": case.hpo,
                "budget": case.budget.name,
                "seed": case.seed,
                "thresholds": [str(t) for t in case.thresholds],
                "misses": judged.reasons["threshold"],
                "baseline": check.row(),
                "robustness": _without_samples(outcome.robustness),
                "log": str(log_path),
                "seconds": round(time.monotonic() - started, 1),
                **result,
            }
            runs = runs_of(outcome.final, result, lead(case.scenario))
            if runs is not None:  # the ranking's input (pytest_marl.evidence.ranking): one value per training run
                row[RUNS_KEY] = runs
            failures = judged.failures
            row["failed_checks"] = judged.failed_checks
            row["reference_gate"] = judged.reference_gate
            log.write(topics.SUMMARY, {**row, "verdict": "failed" if failures else "passed", "failures": failures})
        if check.status == "saved":
            from ..evidence import baselines
            from ..logs import read_log

            target = baselines.baseline_path(session.baselines_dir(), case.id, case.budget.name)
            try:
                baselines.save(baselines.from_log(read_log(log_path)), session.baselines_dir())
            except OSError as exc:
                raise CaseError(
                    f"cannot write the baseline {target} ({exc.strerror or exc}): any baseline already there is "
                    f"unchanged and the case's log {log_path} is complete; free some space, then write the baseline "
                    f"from the log with "
                    f"`{shell.PYTHON} -m pytest_marl baselines {log_path} --to {session.baselines_dir()}`"
                ) from exc
        self.user_properties.append((RESULT_KEY, row))
        if failures:
            raise CaseFailed(failures)

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException], style: Any = None) -> Any:
        if isinstance(excinfo.value, CaseFailed):
            return "\n".join(f"{self.case.id}: {reason}" for reason in excinfo.value.reasons)
        full = _full_traceback(self.config)
        if getattr(excinfo.value, "sentence", False) and not full:
            return f"{self.case.id}: {excinfo.value}"
        if style is None:
            # As pytest's own test functions do: --tb=line, short, native... as asked; by default the algorithm's
            # frames with one line of source each (--tb=long: every frame in full).
            tbstyle = self.config.getoption("tbstyle", "auto")
            style = "short" if tbstyle == "auto" and not full else tbstyle
        return super().repr_failure(excinfo, style=style)

    def _traceback_filter(self, excinfo: pytest.ExceptionInfo[BaseException]) -> Any:
        """The frames of the algorithm (and of the scenario, torch...): those of the suite, Optuna, pytest and
        pluggy left out; the frame that raised is always kept. Everything under ``--tb=long`` or ``-vv``."""
        traceback = excinfo.traceback
        if _full_traceback(self.config):
            return traceback
        hidden = _hidden_dirs()
        kept = traceback.filter(
            lambda entry: not os.path.realpath(str(entry.path)).startswith(hidden) and not entry.ishidden(excinfo)
        )
        if not kept or kept[-1] != traceback[-1]:
            kept = type(traceback)([*kept, traceback[-1]])
        return kept

    def reportinfo(self) -> tuple[Any, int, str]:
        return self.path, 0, f"marl case {self.case.id}"


def _error_sentence(exc: BaseException, *, storage: str | None, run_id: str, partial: Any) -> str | None:
    """The one sentence a case's error is shown as, where the suite knows what went wrong and what to do (the
    storage stopped answering; no space left for the journal or another file), else None (the error as it is).
    ``partial``: the case log as it stands (its ``.part`` file)."""
    lost = _storage_lost(exc)
    if lost is not None:
        return (
            f"the Optuna storage {shell.redacted(storage)} stopped answering during this case ({lost}); its studies "
            f"are intact (every write is a transaction), this case's log {partial} keeps what it recorded; when the "
            f"database is back, run the same command with {options.RUN_OPTION} {run_id} to resume"
        )
    full = _no_space(exc)
    if full is not None and str(full.filename).endswith(JOURNAL_NAME):
        return (
            f"no space left on device while writing the Optuna journal {full.filename}: that write was rolled back, "
            f"so the journal holds every trial finished before it (this case's log {partial} keeps what it "
            f"recorded); free some space and run the same command with {options.RUN_OPTION} {run_id} to resume"
        )
    if full is not None:
        return (
            f"no space left on device while writing {full.filename or 'a file of the run'}: that file is "
            f"incomplete, everything written before is intact (this case's log {partial} keeps what it recorded); "
            f"free some space and re-run the case"
        )
    return None


def _full_traceback(config: pytest.Config) -> bool:
    """``--tb=long``, ``-vv`` (or more): the user asked for every frame."""
    return config.getoption("tbstyle", "auto") == "long" or config.get_verbosity() >= 2


def _no_space(error: BaseException | None) -> OSError | None:
    """The "no space left on device" error somewhere in the chain that led to ``error``, if there is one."""
    return next(
        (e for e in shell.causes(error) if isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT)), None
    )


def _storage_lost(error: BaseException | None) -> str | None:
    """The first line of a database connection error somewhere in the chain that led to ``error``, if any: the
    driver's own (``OperationalError``: "connection refused") rather than Optuna's wrapper of it."""
    found = [
        e
        for e in shell.causes(error)
        if type(e).__name__ in ("OperationalError", "InterfaceError", "StorageInternalError")
        and type(e).__module__.startswith(("sqlalchemy", "optuna", "psycopg"))
    ]
    if not found:
        return None
    return shell.first_line(next((e for e in found if type(e).__name__ != "StorageInternalError"), found[0]))


def _check_scenario_params(case: Case, session: CaseSession) -> None:
    """A scenario registered with parameters it rejects fails its cases with the scenario's own sentence (checked
    once per scenario and session)."""
    checked = session.scenario_checks
    spec = case.scenario
    if spec.id not in checked:
        from ..strategies import valid_variation

        checked[spec.id] = valid_variation(spec, dict(spec.params))
    reason = checked[spec.id]
    if reason is not None:
        raise CaseError(
            f"scenario {spec.id} is registered with parameters it rejects ({dict(spec.params)}): {reason}; "
            "fix the parameters of its ScenarioSpec"
        )


def _without_samples(robustness: Any) -> Any:
    if robustness is None:
        return None
    from ..run.robustness import without_samples

    return without_samples(robustness)


def _interrupted_by_ctrl_c(error: BaseException | None) -> bool:
    """True when a KeyboardInterrupt is somewhere in the chain of exceptions that led to ``error``."""
    return any(isinstance(e, KeyboardInterrupt) for e in shell.causes(error))


class RegistrationFailure(pytest.Item):
    """A broken plugin, reported as one failing item so CI goes red and says which plugin broke."""

    def __init__(self, *, message: str, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.message = message
        self.add_marker("marl")

    def runtest(self) -> None:
        raise RuntimeError(self.message)

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException], style: Any = None) -> str:
        return self.message

    def reportinfo(self) -> tuple[Any, int, str]:
        return self.path, 0, self.name


class MarlSuite(pytest.Collector):
    """The parent node of every case (``SUITE_NODE``)."""

    def collect(self) -> list[pytest.Item]:  # items are made by MarlSession, not by walking files
        return []


def short_source(source: str) -> str:
    # "entry point 'broken = pkg:x' (group pytest_marl.algorithms) of ..." -> "pytest_marl.algorithms:broken"
    if source.startswith("entry point '"):
        name = source.split("'")[1].split("=")[0].strip()
        group = source.split("(group ")[1].split(")")[0]
        return f"{group}:{name}"
    # "hook pytest_marl_register_algorithms in '/path/to/conftest.py'" -> "hook:to/conftest.py"
    plugin_name = source.split("'")[1] if "'" in source else source
    return "hook:" + "/".join(plugin_name.replace("\\", "/").split("/")[-2:])
