"""The suite's session: options read once, the cases selected, folders and storage shared with xdist workers, the
regression gate, progress lines, and the end-of-session summary (the Table-3-style tables).

Registered as a plugin object by ``options.pytest_configure`` only under ``--marl-suite`` / ``--marl-list`` (no
globals; xdist-safe). Importing this module must stay light (no torch): the heavy work is imported when a case runs.

Bad input is refused before any case runs, as one ``pytest.UsageError`` sentence naming the option and what is
valid: option values (threads, episodes, variations), a folder that cannot be written, ``--marl-output DIR``
written with a space where pytest took DIR for a test path, a ``--marl-variation`` the scenario cannot build. A
threshold key that matches no case is a warning. A case whose xdist worker was killed still gets its row
("crashed", with the command that recovers its log).
"""

from __future__ import annotations

import os
import socket
import time
import uuid
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import pytest

from ..core import options, shell
from ..core.case import Case
from ..core.registry import Registry
from . import progress, validation
from .config import project_settings
from .items import RESULT_KEY, SUITE_NODE, MarlCase, MarlSuite, RegistrationFailure, short_source
from .registration import build_registry
from .selection import Selection, SelectionError, collision_line, select_cases, unmatched_keys
from .summary import write_summary


class MarlSession:
    """Per-session state of the suite, registered as a plugin object (no globals, xdist-safe)."""

    def __init__(self, config: pytest.Config) -> None:
        self.config = config
        self.rows: dict[str, dict[str, Any]] = {}
        self.outcomes: dict[str, str] = {}
        self.crashed: dict[str, str] = {}
        """Node id -> the ``.mcap.part`` log of a case whose xdist worker died while running it."""
        self.scenario_checks: dict[str, str | None] = {}
        """Scenario id -> why it rejects its registered parameters (None: it accepts them), checked once."""
        validation.check_options(config)
        self.loggers: tuple[str, ...] = ()
        """``--marl-logger``'s names, checked: the torchrl loggers each case also writes through."""
        if config.getoption(options.LOGGER_OPTION):
            from ..run.loggers import parse_loggers

            self.loggers = parse_loggers(config.getoption(options.LOGGER_OPTION))
        workerinput = getattr(config, "workerinput", None)  # set by pytest-xdist in its workers
        # One run id for the controller and all workers: it names the run folder and the studies.
        # The random part keeps two runs started in the same second by one process (pytester) apart.
        named = config.getoption(options.RUN_OPTION)
        self.run_id = (
            workerinput["marl_run_id"]
            if workerinput
            else named or f"{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:6]}"
        )
        self.shared_run = named is not None
        """``--marl-run NAME``: other processes may share this run's studies (and its folder, on this host)."""
        self.process_tag = workerinput["marl_process_tag"] if workerinput else f"{socket.gethostname()}-{os.getpid()}"
        """This session's host and controller pid: names its logs in a shared run, where several sessions on one
        host write into the same run folder."""
        self.is_worker = workerinput is not None
        self.storage_used: str | None = None
        """The ``--marl-storage`` URL as Optuna is given it (a ``postgresql://`` URL names its driver)."""
        if config.pluginmanager.hasplugin("xdist"):
            config.pluginmanager.register(_XdistRunId(self.run_id, self.process_tag), "marl-xdist")
        from ..evidence.gate import gate_settings  # light: scipy and torch are imported only when a case is compared

        try:
            self.gate_settings = gate_settings(project_settings(config).get("gate", {}))
        except ValueError as exc:
            raise pytest.UsageError(str(exc)) from None
        storage_url = config.getoption(options.STORAGE_OPTION)
        if storage_url and not self.is_worker and config.getoption(options.SUITE_OPTION):
            self.storage_used = validation.storage_schema(storage_url)
        if config.getoption(options.SUITE_OPTION) and not self.is_worker and not config.option.collectonly:
            folders = [(options.OUTPUT_OPTION, self._folder(options.OUTPUT_OPTION, config.rootpath / "marl-runs"))]
            if config.getoption(options.LOG_DIR_OPTION):
                folders.append((options.LOG_DIR_OPTION, self.log_dir()))
            if config.getoption(options.SAVE_BASELINES_OPTION):
                folders.append((options.BASELINES_OPTION, self.baselines_dir()))
            validation.check_folders(config, folders)

    def run_dir(self) -> Path:
        """This run's folder: ``<--marl-output or marl-runs/>/<run id>``."""
        return self._folder(options.OUTPUT_OPTION, self.config.rootpath / "marl-runs") / self.run_id

    def log_dir(self) -> Path:
        """Where the case logs go: ``--marl-log-dir``, or ``logs/`` in the run's folder."""
        return self._folder(options.LOG_DIR_OPTION, self.run_dir() / "logs")

    def case_log(self, case_id: str, final: bool = False) -> Path:
        """Where a case's log is written: ``<logs>/<case>.mcap``. In a shared run (``--marl-run``) a log is written
        as ``<logs>/joined/<case>.<host>-<pid>.mcap`` (one per session, so sessions on one host never write the same
        file), and the session that ran the case's re-training renames its own to ``<logs>/<case>.mcap`` (``final``)."""
        if self.shared_run and not final:
            return self.log_dir() / "joined" / f"{case_id}.{self.process_tag}.mcap"
        return self.log_dir() / f"{case_id}.mcap"

    def baselines_dir(self) -> Path:
        return self._folder(options.BASELINES_OPTION, self.config.rootpath / "baselines")

    def _folder(self, option: str, default: Path) -> Path:
        """A folder option, relative to where pytest was invoked; absolute, so every message names it fully."""
        value = self.config.getoption(option)
        return (self.config.invocation_params.dir / value).resolve() if value else default

    def run_context(self) -> Any:
        from ..run.runner import RunContext  # imports torch: only when a case runs

        return RunContext(
            run_dir=self.run_dir(),
            run_id=self.run_id,
            storage_url=self.config.getoption(options.STORAGE_OPTION),
            threads=self.config.getoption(options.THREADS_OPTION),
            replay_episodes=self.config.getoption(options.REPLAY_OPTION),
            heartbeat=self.config.getoption(options.HEARTBEAT_OPTION),
            outage_seconds=self.config.getoption(options.OUTAGE_OPTION),
            recording=bool(self.config.getoption(options.SAVE_BASELINES_OPTION)),
            first_look=self.first_look,
        )

    def first_look(self, case: Case, final: dict[str, list[float]]) -> str:
        """The sequential test's first look at a case's first re-trained seeds (``gate.first_look``) against the
        stored baseline; a recording run never asks (it trains its baseline seeds at once)."""
        from ..evidence import gate

        return gate.first_look(case, final, root=self.baselines_dir(), settings=self.gate_settings)

    def check_baseline(self, case: Case, outcome: Any) -> Any:
        """Save this case's baseline (``--marl-save-baselines``) or compare it with the stored one
        (``gate.judge_baseline``)."""
        from ..evidence import baselines, gate

        root = self.baselines_dir()
        if self.config.getoption(options.SAVE_BASELINES_OPTION):
            # Written from the finished log by ``runtest`` once the log is closed: the log is the one source.
            path = baselines.baseline_path(root, case.id, case.budget.name)
            return gate.BaselineCheck("saved", path, note=f"baseline written to {path}")
        strict = self.config.getoption(options.STRICT_BASELINES_OPTION)
        return gate.judge_baseline(case, outcome, root=root, settings=self.gate_settings, strict=strict)

    def progress_file(self) -> Path:
        """Where xdist workers write progress lines for the controller to show: one file per session (a shared run's
        folder may hold several sessions of this host)."""
        name = Path(progress.PROGRESS_FILE)
        return self.run_dir() / (f"{name.stem}.{self.process_tag}{name.suffix}" if self.shared_run else name.name)

    def progress_writer(self, case_id: str) -> Any:
        """Where a case's progress lines go: the terminal, or (in an xdist worker) the run's progress file."""
        if self.config.getoption(options.PROGRESS_OPTION) == "off":
            return lambda text: None
        if self.is_worker:
            write = progress.file_writer(self.progress_file())
        else:
            write = progress.terminal_writer(self.config) or (lambda line: None)
        return lambda text: write(f"[pytest-marl] {case_id}: {text}")

    def pytest_report_header(self, config: pytest.Config) -> list[str]:
        """Which storage the run uses, with the driver where the URL given names none."""
        given = config.getoption(options.STORAGE_OPTION)
        if not self.storage_used:
            return []
        driver = ""
        if self.storage_used != given:
            driver = f" (driver {self.storage_used.partition('://')[0].partition('+')[2]}, for the URL given)"
        return [f"pytest-marl storage: {shell.redacted(self.storage_used)}{driver}"]

    def pytest_sessionstart(self, session: pytest.Session) -> None:
        numprocesses = getattr(self.config.option, "numprocesses", None)
        emit = progress.terminal_writer(self.config)
        if (
            self.is_worker
            or not numprocesses
            or emit is None
            or self.config.getoption(options.PROGRESS_OPTION) == "off"
        ):
            return
        self._tail = progress.ProgressTail(self.progress_file(), emit)
        self._tail.start()

    def pytest_sessionfinish(self, session: pytest.Session) -> None:
        tail = getattr(self, "_tail", None)
        if tail is not None:
            tail.stop()

    def cases(self, registry: Registry) -> tuple[list[Case], dict[str, str]]:
        """The selected cases, and a skip reason for each incompatible (algorithm, scenario) pair
        (``selection.select_cases``; a bad selection is one usage error)."""
        request = Selection.from_config(self.config)
        try:
            if request.budget in request.budgets:
                self._warn_unmatched(request.settings, registry, request.budgets)
            return select_cases(registry, request)
        except SelectionError as exc:
            raise pytest.UsageError(str(exc)) from None

    def _warn_unmatched(self, settings: Mapping[str, Any], registry: Registry, budgets: Iterable[str]) -> None:
        """One warning per table key that matches no case (a typo would otherwise be silently ignored); under xdist
        from the first worker only, so the session shows it once."""
        workerinput = getattr(self.config, "workerinput", None)
        if workerinput is not None and workerinput.get("workerid", "gw0") != "gw0":
            return
        for table in ("thresholds", "robustness"):
            for key in unmatched_keys(settings.get(table, {}), registry, budgets):
                warnings.warn(
                    pytest.PytestConfigWarning(
                        f"[tool.pytest_marl.{table}] key {key!r} matches no case: keys are case ids or fnmatch "
                        "patterns over them, such as 'sar-v0-sweep' or 'sar-v0-*' ('<pattern>@<budget>' for one "
                        "budget); see the case ids with --marl-suite --collect-only -q"
                    ),
                    stacklevel=1,
                )

    @pytest.hookimpl(tryfirst=True)  # before -k / -m deselection, so they apply to our items
    def pytest_collection_modifyitems(self, session: pytest.Session, config: pytest.Config, items: list) -> None:
        if not config.getoption(options.SUITE_OPTION):
            return
        registry = build_registry(config)
        cases, skips = self.cases(registry)
        suite = MarlSuite.from_parent(session, name=SUITE_NODE, nodeid=SUITE_NODE)
        new_items: list[pytest.Item] = [
            RegistrationFailure.from_parent(
                suite, name=f"registration[{short_source(error.source)}]", message=error.message
            )
            for error in registry.errors
        ]
        for case in cases:
            item = MarlCase.from_parent(suite, name=f"case[{case.id}]", case=case, marl_session=self)
            item.collision = collision_line(registry, case)
            if case.id in skips and item.collision is None:
                item.add_marker(pytest.mark.skip(reason=skips[case.id]))
            new_items.append(item)
        items.extend(new_items)
        # Report them as collected, so "collected N items" and --collect-only count them like any other test.
        config.hook.pytest_collectreport(report=pytest.CollectReport(suite.nodeid, "passed", None, new_items))

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        for key, value in report.user_properties:
            if key == RESULT_KEY:
                self.rows[report.nodeid] = value
        if report.nodeid in self.crashed:
            return  # xdist's report of a killed worker: the row says "crashed"
        if report.nodeid.startswith(f"{SUITE_NODE}::case[") and (
            report.when == "call" or (report.when == "setup" and report.outcome != "passed")
        ):
            self.outcomes[report.nodeid] = report.outcome

    @pytest.hookimpl(optionalhook=True)  # a pytest-xdist hook: called on the controller when a worker dies
    def pytest_handlecrashitem(self, crashitem: str, report: Any, sched: Any) -> None:
        if not crashitem.startswith(f"{SUITE_NODE}::case["):
            return
        case = crashitem.split("case[", 1)[1].rstrip("]")
        self.crashed[crashitem] = str(self.case_log(case).with_name(self.case_log(case).name + ".part"))
        self.outcomes[crashitem] = "crashed"

    def pytest_terminal_summary(self, terminalreporter: Any) -> None:
        write_summary(
            terminalreporter,
            rows=self.rows,
            outcomes=self.outcomes,
            crashed=self.crashed,
            baselines_dir=self.baselines_dir(),
            log_dir=self.log_dir() if self.rows else None,
        )


class _XdistRunId:
    """Hands the controller's run id to every xdist worker (registered only when pytest-xdist is installed)."""

    def __init__(self, run_id: str, process_tag: str) -> None:
        self.run_id, self.process_tag = run_id, process_tag

    def pytest_configure_node(self, node: Any) -> None:
        node.workerinput["marl_run_id"] = self.run_id
        node.workerinput["marl_process_tag"] = self.process_tag
