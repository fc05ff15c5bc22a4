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

import dataclasses
import os
import re
import socket
import tempfile
import time
import uuid
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pytest

from ..core import options, shell
from ..core.case import Case, case_id, stable_seed
from ..core.metrics import declared
from ..core.registry import Registry
from ..core.thresholds import resolve_thresholds
from ..evidence.baselines import case_samples
from ..evidence.ranking import summary_lines as ranking_lines
from ..evidence.report import format_learning_table, format_results_table, format_trials_table
from ..spec import ScenarioSpec
from . import progress
from .config import project_budget_table, project_settings
from .items import RESULT_KEY, SUITE_NODE, MarlCase, MarlSuite, RegistrationFailure, short_source
from .registration import build_registry

RUN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")


def _split(values: Iterable[str]) -> list[str]:
    return [name.strip() for value in values for name in value.split(",") if name.strip()]


def _select(option: str, asked: list[str], known: dict[str, Any], what: str, source: str | None = None) -> list[str]:
    """``asked`` (from ``option``, or from the project's ``source`` list) in order, or every known one."""
    if not asked:
        return sorted(known)
    unknown = [name for name in asked if name not in known]
    if unknown:
        raise pytest.UsageError(
            f"{source or option}: unknown {what} {', '.join(repr(n) for n in unknown)}; "
            f"known {what}s: {', '.join(sorted(known)) or 'none registered'}"
        )
    return list(dict.fromkeys(asked))


def _variation_json(text: str) -> dict[str, Any]:
    import json

    try:
        value = json.loads(text)
    except ValueError as exc:
        raise pytest.UsageError(
            f"{options.VARIATION_OPTION} {text!r} is not JSON ({exc}); give an object of scenario parameters, "
            "for example '{\"grid_width\": 15}'"
        ) from None
    if not isinstance(value, dict):
        raise pytest.UsageError(
            f"{options.VARIATION_OPTION} must be a JSON object of scenario parameters, not {text!r}"
        )
    return value


def _check_explicit_variations(explicit: list[dict[str, Any]], scenarios: list[ScenarioSpec]) -> None:
    """A variation the user asked for by hand must be one every selected scenario can build: else a usage error
    with the scenario's own reason (a drawn variation that cannot be built is filtered instead)."""
    if not explicit:
        return
    import json

    from ..strategies import valid_variation

    for overrides in explicit:
        for scenario in scenarios:
            reason = valid_variation(scenario, {**scenario.params, **overrides})
            if reason is not None:
                raise pytest.UsageError(
                    f"{options.VARIATION_OPTION} '{json.dumps(overrides, sort_keys=True)}': scenario {scenario.id} "
                    f"cannot be built with it ({reason}); give only parameters it accepts, with valid values"
                )


def _robustness_plan(
    case_id: str, budget: str, settings: Any, count: int | None, explicit: list, scenario: ScenarioSpec
) -> Any:
    if not settings and not explicit:
        return None  # nothing declared: robustness.py (and Hypothesis) stay unimported
    from ..run.robustness import resolve_plan
    from ..strategies import strategies_of

    if explicit and not settings:
        settings = {"*": {"vary": ["explicit"]}}
    plan = resolve_plan(case_id, budget, settings, count, explicit)
    if plan is not None and not plan.explicit:
        found = strategies_of(scenario)
        known = sorted(found.variations) if found is not None else []
        unknown = [family for family in plan.families if family not in known]
        if unknown:
            raise ValueError(
                f"{plan.source}: scenario {scenario.id} has no variation famil{'ies' if len(unknown) > 1 else 'y'} "
                f"{', '.join(map(repr, unknown))}; it has: {', '.join(known) or 'none (its spec names no strategies)'}"
            )
    return plan


def _unwritable(folder: Path) -> str | None:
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


def _value_taken_as_path(config: pytest.Config) -> tuple[str, str] | None:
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


def _unmatched_keys(settings: dict[str, Any], registry: Registry, budgets: Iterable[str]) -> list[str]:
    """The keys of a ``[tool.pytest_marl.thresholds]``-style table that match no case of any registered scenario,
    algorithm and HPO method at any budget (so a key is not reported merely because this run selects fewer)."""
    import fnmatch

    ids = [
        case_id(scenario, name, hpo)
        for scenario in registry.scenarios
        for name, algorithm in registry.algorithms.items()
        for hpo in (registry.hpo_methods if algorithm.learns else [None])
    ]
    budgets = list(budgets)
    unmatched = []
    for pattern in settings:
        if "@" in pattern:
            found = any(fnmatch.fnmatchcase(f"{cid}@{budget}", pattern) for cid in ids for budget in budgets)
        else:
            found = any(fnmatch.fnmatchcase(cid, pattern) for cid in ids)
        if not found:
            unmatched.append(pattern)
    return unmatched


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
        workerinput = getattr(config, "workerinput", None)  # set by pytest-xdist in its workers
        # One run id for the controller and all workers: it names the run folder and the studies.
        # The random part keeps two runs started in the same second by one process (pytester) apart.
        named = config.getoption(options.RUN_OPTION)
        if named is not None and not RUN_NAME.fullmatch(named):
            raise pytest.UsageError(
                f"{options.RUN_OPTION} {named!r} is not a run name; use letters, digits, '.', '_' and '-' "
                "(up to 64, starting with a letter or digit), for example --marl-run=paper-protocol-1"
            )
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
        if config.getoption(options.HEARTBEAT_OPTION) < 1:
            raise pytest.UsageError(
                f"{options.HEARTBEAT_OPTION} must be a whole number of seconds >= 1 "
                f"(got {config.getoption(options.HEARTBEAT_OPTION)})"
            )
        self.is_worker = workerinput is not None
        self.storage_used: str | None = None
        """The ``--marl-storage`` URL as Optuna is given it (a ``postgresql://`` URL names its driver)."""
        if config.pluginmanager.hasplugin("xdist"):
            config.pluginmanager.register(_XdistRunId(self.run_id, self.process_tag), "marl-xdist")
        if config.getoption(options.SAVE_BASELINES_OPTION) and config.getoption(options.STRICT_BASELINES_OPTION):
            raise pytest.UsageError(
                f"{options.SAVE_BASELINES_OPTION} writes the baselines and {options.STRICT_BASELINES_OPTION} compares "
                "against them: give one or the other"
            )
        if config.getoption(options.REPLAY_OPTION) < 0:
            raise pytest.UsageError(
                f"{options.REPLAY_OPTION} must be >= 0 (got {config.getoption(options.REPLAY_OPTION)})"
            )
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
            misread = _value_taken_as_path(config)
            if misread is not None:
                option, value = misread
                raise pytest.UsageError(
                    f"{option} {value}: pytest took the existing folder {value} for a test path when it picked its "
                    f"rootdir, so the project's [tool.pytest_marl] settings and baselines/ may be missed; write "
                    f"{option}={value} (with '=')"
                )
        from ..evidence.gate import gate_settings  # light: scipy and torch are imported only when a case is compared

        try:
            self.gate_settings = gate_settings(project_settings(config).get("gate", {}))
        except ValueError as exc:
            raise pytest.UsageError(str(exc)) from None
        storage_url = config.getoption(options.STORAGE_OPTION)
        if storage_url and not self.is_worker and config.getoption(options.SUITE_OPTION):
            # the schema once, here, before any worker starts; workers then only add studies
            from ..run.hpo.storage import create_schema

            try:
                self.storage_used = create_schema(storage_url)
            except Exception as exc:
                raise pytest.UsageError(
                    f"{options.STORAGE_OPTION} {shell.redacted(storage_url)}: cannot use it as an Optuna storage "
                    f"({shell.first_line(exc)}); give the URL of a database this user can reach, such as "
                    "postgresql://user:password@host/database (pip install 'pytest-marl[postgres]') or "
                    "sqlite:///file.db"
                ) from None
        if config.getoption(options.SUITE_OPTION) and not self.is_worker and not config.option.collectonly:
            self._check_folders()

    def _check_folders(self) -> None:
        """Every folder this run will write can be created and written, or one sentence naming it (before any case
        runs, so no case fails halfway for it)."""
        config = self.config
        folders = [(options.OUTPUT_OPTION, self._folder(options.OUTPUT_OPTION, config.rootpath / "marl-runs"))]
        if config.getoption(options.LOG_DIR_OPTION):
            folders.append((options.LOG_DIR_OPTION, self.log_dir()))
        if config.getoption(options.SAVE_BASELINES_OPTION):
            folders.append((options.BASELINES_OPTION, self.baselines_dir()))
        for option, folder in folders:
            problem = _unwritable(folder)
            if problem is None:
                continue
            given = config.getoption(option)
            what = f"{option} {given}" if given else f"the default of {option}"
            raise pytest.UsageError(
                f"{what}: the folder {folder} {problem}; give a folder this user can create and write, as {option}=DIR"
            )

    def run_dir(self) -> Path:
        """This run's folder: ``<--marl-output or marl-runs/>/<run id>``."""
        return self._folder(options.OUTPUT_OPTION, self.config.rootpath / "marl-runs") / self.run_id

    def log_dir(self) -> Path:
        """Where the case logs go: ``--marl-log-dir``, or ``logs/`` in the run's folder."""
        return self._folder(options.LOG_DIR_OPTION, self.run_dir() / "logs")

    def case_log(self, case_id: str, final: bool = False) -> Path:
        """Where a case's log is written: ``<logs>/<case>.mcap``. In a shared run (``--marl-run``) a log is written
        as ``<logs>/joined/<case>.<host>-<pid>.mcap`` (one per session, so sessions on one host never write the same
        file), and the session that ran the case's finale renames its own to ``<logs>/<case>.mcap`` (``final``)."""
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
            recording=bool(self.config.getoption(options.SAVE_BASELINES_OPTION)),
        )

    def check_baseline(self, case: Case, outcome: Any) -> Any:
        """Save this case's baseline (``--marl-save-baselines``) or compare it with the stored one."""
        from ..evidence import baselines, gate

        root = self.baselines_dir()
        if self.config.getoption(options.SAVE_BASELINES_OPTION):
            # Written from the finished log by ``runtest`` once the log is closed: the log is the one source.
            path = baselines.baseline_path(root, case.id, case.budget.name)
            return gate.BaselineCheck("saved", path, note=f"baseline written to {path}")
        unit, samples = case_samples(case, outcome)
        alpha, effects = self.gate_settings.alpha, dict(self.gate_settings.min_effect)
        check = gate.check_case(
            variations=[
                {"overrides": item["overrides"], **item["samples"]}
                for item in (outcome.robustness or {}).get("variations", [])
                if "samples" in item
            ],
            root=root,
            case_id=case.id,
            scenario_id=case.scenario.id,
            scenario_params=dict(case.scenario.params),
            budget=case.budget.name,
            unit=unit,
            samples=samples,
            final=outcome.final,
            metrics=declared(case.scenario),
            strict=self.config.getoption(options.STRICT_BASELINES_OPTION),
            alpha=alpha,
            min_effect=effects,
            seed=case.seed,
        )
        if check.status == "regressed" and not case.algorithm.deterministic and not case.budget.gate_learners:
            # A learner that is not repeatable under a seed (asynchronous actors) re-runs as if re-seeded; at a
            # budget that does not gate learners (smoke) its comparison is reported, and cannot fail the case.
            check = dataclasses.replace(
                check,
                failures=[],
                note=f"{check.note} (reported only: {case.algorithm.name} is not deterministic under a seed, and "
                f"the {case.budget.name} budget does not gate learners)",
            )
        return check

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
        """The selected cases, and a skip reason for each incompatible (algorithm, scenario) pair."""
        config = self.config
        settings = project_settings(config)
        # what runs without a selection option: the project's [tool.pytest_marl] scenarios / algorithms lists, else
        # every registered one but the example scenarios (tag "example"), which run only when named
        default_scenarios = settings.get("scenarios") or [
            sid for sid, spec in sorted(registry.scenarios.items()) if not _opt_in(registry, sid, spec)
        ]
        scenarios = _select(
            options.SCENARIOS_OPTION,
            _split(config.getoption(options.SCENARIOS_OPTION)) or default_scenarios,
            registry.scenarios,
            "scenario",
            source=None if config.getoption(options.SCENARIOS_OPTION) else "[tool.pytest_marl] scenarios",
        )
        # ... and every registered algorithm but the variants (``variant_of``), which run only when named
        default_algorithms = settings.get("algorithms") or [
            name for name, spec in sorted(registry.algorithms.items()) if spec.variant_of is None
        ]
        algorithms = _select(
            options.ALGORITHMS_OPTION,
            _split(config.getoption(options.ALGORITHMS_OPTION)) or default_algorithms,
            registry.algorithms,
            "algorithm",
            source=None if config.getoption(options.ALGORITHMS_OPTION) else "[tool.pytest_marl] algorithms",
        )
        budget_name = config.getoption(options.BUDGET_OPTION)
        budgets = project_budget_table(config)
        if budget_name not in budgets:
            raise pytest.UsageError(
                f"{options.BUDGET_OPTION}: unknown profile {budget_name!r}; known: {', '.join(budgets)}"
            )
        budget = budgets[budget_name]
        # without --marl-hpo: the budget's methods (ci: defaults), else every registered method that searches
        hpo_methods = _select(
            options.HPO_OPTION,
            _split(config.getoption(options.HPO_OPTION))
            or list(budget.hpo_methods)
            or [name for name, method in sorted(registry.hpo_methods.items()) if method.searches],
            registry.hpo_methods,
            "HPO method",
            source=None if config.getoption(options.HPO_OPTION) else f"budget {budget.name!r} hpo_methods",
        )
        searching = [name for name in hpo_methods if registry.hpo_methods[name].searches]
        if budget.trials == 0 and searching:
            raise pytest.UsageError(
                f"{options.HPO_OPTION} {','.join(searching)}: the {budget.name!r} budget has no study (trials = 0), "
                f"so there is nothing to search; its learner cases train the configuration "
                f"({options.HPO_OPTION} defaults), or give {options.BUDGET_OPTION} smoke (or another budget with "
                f"trials) to tune"
            )
        reference = None
        if budget.reference:
            if budget.reference not in registry.algorithms:
                raise pytest.UsageError(
                    f"budget {budget.name!r} compares learners with {budget.reference!r}, which is not a registered "
                    f"algorithm; registered: {', '.join(sorted(registry.algorithms))}"
                )
            reference = registry.algorithms[budget.reference]
        episodes = config.getoption(options.EPISODES_OPTION)
        if episodes is None:
            episodes = budget.eval_episodes
            if not 1 <= episodes <= options.MAX_EVAL_EPISODES:
                raise pytest.UsageError(
                    f"budget {budget.name!r} asks for {episodes:,} evaluation episodes per case: it must be between "
                    f"1 and {options.MAX_EVAL_EPISODES:,} (or give {options.EPISODES_OPTION}=E)"
                )
        overrides = settings.get("thresholds", {})
        robustness_settings = settings.get("robustness", {})
        self._warn_unmatched(settings, registry, budgets)
        explicit = [_variation_json(text) for text in config.getoption(options.VARIATION_OPTION)]
        _check_explicit_variations(explicit, [registry.scenarios[s] for s in scenarios])
        count = config.getoption(options.VARIATIONS_OPTION)
        if count is not None and count < 0:
            raise pytest.UsageError(f"{options.VARIATIONS_OPTION} must be >= 0 (got {count})")
        base_seed = config.getoption(options.SEED_OPTION)
        cases, skips = [], {}
        for scenario_id in scenarios:
            scenario = budget.scenario(registry.scenarios[scenario_id])
            for name in algorithms:
                algorithm = registry.algorithms[name]
                for hpo in hpo_methods if algorithm.learns else [None]:
                    cid = case_id(scenario_id, name, hpo)
                    method = registry.hpo_methods[hpo] if hpo else None
                    try:
                        defaults = scenario.thresholds if budget.gate_learners or not algorithm.learns else {}
                        thresholds = resolve_thresholds(
                            cid, defaults, scenario_id, overrides, budget.name, budget_thresholds=budget.thresholds
                        )
                        plan = _robustness_plan(cid, budget.name, robustness_settings, count, explicit, scenario)
                    except ValueError as exc:
                        raise pytest.UsageError(str(exc)) from None
                    seed = stable_seed(base_seed, cid)
                    cases.append(
                        Case(
                            scenario,
                            algorithm,
                            method,
                            budget,
                            episodes,
                            seed,
                            tuple(thresholds),
                            plan,
                            reference=reference if algorithm.learns else None,
                        )
                    )
                    reason = algorithm.skip_reason(scenario)
                    if reason:
                        skips[cid] = reason
        return cases, skips

    def _warn_unmatched(self, settings: dict[str, Any], registry: Registry, budgets: Iterable[str]) -> None:
        """One warning per table key that matches no case (a typo would otherwise be silently ignored); under xdist
        from the first worker only, so the session shows it once."""
        workerinput = getattr(self.config, "workerinput", None)
        if workerinput is not None and workerinput.get("workerid", "gw0") != "gw0":
            return
        for table in ("thresholds", "robustness"):
            for key in _unmatched_keys(settings.get(table, {}), registry, budgets):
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
            item = MarlCase.from_parent(suite, name=f"case[{case.id}]", case=case, session_state=self)
            item.collision = _collision(registry, case)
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
        if not self.rows and not self.outcomes:
            return
        terminalreporter.write_sep("=", "pytest-marl results")
        for line in format_results_table(self.rows, self.outcomes):
            terminalreporter.write_line(line)
        for nodeid, part in sorted(self.crashed.items()):
            case = nodeid.split("case[", 1)[1].rstrip("]")
            terminalreporter.write_line(
                f"{case}: crashed (its worker process died); the log it had written so far is {part}: "
                f"recover it with `{shell.PYTHON} -m pytest_marl salvage {part}`"
            )
        learning = format_learning_table(self.rows)
        if learning:
            terminalreporter.write_sep(
                "-", "learning gate: each learner over its re-training seeds beside the reference on the same episodes"
            )
            for line in learning:
                terminalreporter.write_line(line)
            terminalreporter.write_line(
                "p: one-sided Welch test over training runs that the learner is better than the reference (an episode "
                "length: shorter); a learner fails when it misses its threshold (one a policy acting at random "
                "cannot pass), when its seeds regressed against its baseline, or, with no threshold of its own "
                "('beat <reference>'), when p is not below the gate's alpha"
            )
        ranking = ranking_lines(self.rows)
        if ranking:
            terminalreporter.write_sep("-", "ranking: which learner is best, over training runs")
            for line in ranking:
                terminalreporter.write_line(line)
        trials = format_trials_table(self.rows)
        if trials:
            terminalreporter.write_sep("-", "HPO trials: distribution over all trials (the paper's Table 3 view)")
            for line in trials:
                terminalreporter.write_line(line)
        checks = {row["case"]: row["baseline"] for row in self.rows.values() if "baseline" in row}
        if checks:
            terminalreporter.write_sep("-", f"baselines ({self.baselines_dir()})")
            for name, check in sorted(checks.items()):
                terminalreporter.write_line(f"{name}: {check['note']}")
            saved = sum(check["status"] == "saved" for check in checks.values())
            if saved:
                terminalreporter.write_line(
                    f"wrote {saved} baseline(s): review them with `git diff {self.baselines_dir()}` and commit them"
                )
        robust = {row["case"]: row["robustness"] for row in self.rows.values() if row.get("robustness")}
        if robust:
            from ..run.robustness import summary_line

            terminalreporter.write_sep("-", "robustness: the evaluated policy on generated scenario variations")
            for name, robustness in sorted(robust.items()):
                terminalreporter.write_line(f"{name}: {summary_line(robustness)}")
        if self.rows:
            log_dir = self.log_dir()
            terminalreporter.write_line(f"case logs (MCAP): {log_dir}")
            terminalreporter.write_line(f"paper report: {shell.PYTHON} -m pytest_marl report {log_dir}")


class _XdistRunId:
    """Hands the controller's run id to every xdist worker (registered only when pytest-xdist is installed)."""

    def __init__(self, run_id: str, process_tag: str) -> None:
        self.run_id, self.process_tag = run_id, process_tag

    def pytest_configure_node(self, node: Any) -> None:
        node.workerinput["marl_run_id"] = self.run_id
        node.workerinput["marl_process_tag"] = self.process_tag


def _opt_in(registry: Registry, scenario_id: str, spec: Any) -> bool:
    """Whether a scenario runs only when named: tagged ``example`` (every one of the specs, where two collide)."""
    collision = registry.collision("scenario", scenario_id)
    specs = collision.specs if collision is not None else (spec,)
    return all("example" in each.tags for each in specs)


def _collision(registry: Registry, case: Case) -> str | None:
    """The line naming both sources of a name the case uses that two entry points registered, or None."""
    names = [("scenario", case.scenario.id), ("algorithm", case.algorithm.name)]
    if case.hpo:
        names.append(("hpo_method", case.hpo))
    if case.reference is not None:
        names.append(("algorithm", case.reference.name))
    for kind, key in names:
        collision = registry.collision(kind, key)
        if collision is not None:
            return collision.message
    return None
