"""The evaluation suite: turns the registry into test items, runs them, and prints the Table-3-style summary.

Registered by ``plugin.pytest_configure`` only under ``--marl-suite`` / ``--marl-list``. Importing this module must
stay light (no torch): the heavy work is imported inside ``MarlCase.runtest``.

A case is one (scenario, algorithm, HPO method); reference algorithms (``learns=False``) have no HPO axis. Its id
names all three (``sar-v0-ppo-basha``, ``sar-v0-sweep``) and its seed is derived from ``--marl-seed`` and the id
alone, so its result does not depend on which xdist worker runs it or in which order. Results travel to the
controller on ``report.user_properties``, never through globals, so the table works under ``pytest -n``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
import uuid
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pytest

from . import plugin, progress
from .budgets import BUDGETS, Budget
from .config import project_settings
from .registry import RegistrationError, Registry
from .report import format_results_table, format_trials_table
from .spec import AlgorithmSpec, ScenarioSpec
from .thresholds import Threshold, resolve_thresholds

HPO_METHODS = {
    "random": "random search (Optuna RandomSampler)",
    "basha": "Bayesian optimisation with asynchronous successive halving (Optuna TPE + SuccessiveHalvingPruner)",
}
RESULT_KEY = "marl"
"""Key of the case summary in ``report.user_properties``."""

SUITE_NODE = "pytest-marl"
"""Node id of the parent of every case: cases read ``pytest-marl::case[sar-v0-sweep]``."""

_ENTRY_POINTS = pytest.StashKey[Registry]()


def stable_seed(*parts: object) -> int:
    """A seed from the parts' text: the same on every machine, process and Python hash seed."""
    digest = hashlib.sha256(":".join(str(p) for p in parts).encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


def entry_point_registry(config: pytest.Config) -> Registry:
    """The entry points, read once per session."""
    if _ENTRY_POINTS not in config.stash:
        config.stash[_ENTRY_POINTS] = Registry().load_entry_points()
    return config.stash[_ENTRY_POINTS]


def build_registry(config: pytest.Config) -> Registry:
    """Everything registered through entry points and ``pytest_marl_register_*`` hooks (conftests included)."""
    entry_points = entry_point_registry(config)
    known_sources: dict[int, str] = {}
    for (kind, key), source in entry_points.sources.items():
        table = entry_points.algorithms if kind == "algorithm" else entry_points.scenarios
        known_sources[id(table[key])] = source
    registry = Registry()
    registry.errors.extend(entry_points.errors)
    for kind in ("algorithm", "scenario"):
        hook = getattr(config.hook, f"pytest_marl_register_{kind}s")
        for impl in reversed(hook.get_hookimpls()):  # call order: conftests first, entry points (trylast) last
            source = f"hook pytest_marl_register_{kind}s in {impl.plugin_name!r}"
            try:
                registered = impl.function(*[{"config": config}[name] for name in impl.argnames])
            except Exception as exc:  # a broken conftest must not hide the other plugins
                registry.errors.append(RegistrationError(source, f"{source} raised {type(exc).__name__}: {exc}"))
                continue
            items = registered if isinstance(registered, (list, tuple)) else [registered]
            for item in items:
                registry.add(kind, item, known_sources.get(id(item), source))
    return registry


def _split(values: Iterable[str]) -> list[str]:
    return [name.strip() for value in values for name in value.split(",") if name.strip()]


def _select(option: str, asked: list[str], known: dict[str, Any], what: str) -> list[str]:
    if not asked:
        return sorted(known)
    unknown = [name for name in asked if name not in known]
    if unknown:
        raise pytest.UsageError(
            f"{option}: unknown {what} {', '.join(repr(n) for n in unknown)}; "
            f"known {what}s: {', '.join(sorted(known)) or 'none registered'}"
        )
    return list(dict.fromkeys(asked))


@dataclasses.dataclass(frozen=True)
class Case:
    scenario: ScenarioSpec
    algorithm: AlgorithmSpec
    hpo: str | None
    budget: Budget
    eval_episodes: int
    seed: int
    thresholds: tuple[Threshold, ...]
    robustness: Any = None
    """A ``robustness.RobustnessPlan`` when ``[tool.pytest_marl.robustness]`` declares variations for this case."""

    @property
    def id(self) -> str:
        return case_id(self.scenario.id, self.algorithm.name, self.hpo)


def case_id(scenario_id: str, algorithm: str, hpo: str | None) -> str:
    return f"{scenario_id}-{algorithm}" + (f"-{hpo}" if hpo else "")


class CaseFailed(Exception):
    """A case ran but missed a threshold or regressed against its baseline; ``reasons`` are one line each."""

    def __init__(self, reasons: list[str]) -> None:
        super().__init__("; ".join(reasons))
        self.reasons = reasons


GATED = ("mean_episode_length", "mean_episode_reward", "success_rate")


class MarlCase(pytest.Item):
    """One evaluation case; its outcome is its thresholds and its baseline, its summary row travels on the report."""

    def __init__(self, *, case: Case, session_state: MarlSession, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.case = case
        self.session_state = session_state
        self.add_marker("marl")
        self.extra_keyword_matches.update({case.scenario.id, case.algorithm.name, *([case.hpo] if case.hpo else [])})

    def runtest(self) -> None:
        from .baselines import provenance
        from .logs import CASE_METADATA, PROVENANCE_METADATA, CaseLogWriter
        from .runner import run_case  # torch, optuna and the algorithm are imported only now

        case, state = self.case, self.session_state
        log_path = state.log_dir() / f"{case.id}.mcap"
        metadata = {
            CASE_METADATA: case_metadata(case),
            PROVENANCE_METADATA: provenance(case.seed, state.config.rootpath),
        }
        with CaseLogWriter(log_path, metadata=metadata) as log:
            try:
                outcome = run_case(case, state.run_context(), state.progress_writer(case.id), log)
                result = outcome.summary
                misses = [miss for threshold in case.thresholds if (miss := threshold.fails(result))]
                misses += [
                    f"{metric} is {result[metric]} (not a finite number)"
                    for metric in GATED
                    if not math.isfinite(result[metric])
                ]
                robustness_failures = (outcome.robustness or {}).get("failures", [])
                check = state.check_baseline(case, outcome)
            except Exception as exc:
                if _interrupted_by_ctrl_c(exc):
                    # Optuna 5.1 turns a Ctrl-C that lands while it stores a trial into an UnboundLocalError of
                    # its own; give pytest back the interruption, so the session stops and the log says so.
                    log.write("/case/summary", {"case": case.id, "verdict": "interrupted"})
                    raise KeyboardInterrupt from exc
                log.write(
                    "/case/summary", {"case": case.id, "verdict": "error", "error": f"{type(exc).__name__}: {exc}"}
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
                "misses": misses,
                "baseline": check.row(),
                "robustness": _without_samples(outcome.robustness),
                "log": str(log_path),
                **result,
            }
            failures = misses + robustness_failures + check.failures
            log.write("/case/summary", {**row, "verdict": "failed" if failures else "passed", "failures": failures})
        if check.status == "saved":
            from . import baselines
            from .logs import read_log

            baselines.save(baselines.from_log(read_log(log_path)), state.baselines_dir())
        self.user_properties.append((RESULT_KEY, row))
        if failures:
            raise CaseFailed(failures)

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException], style: Any = None) -> str:
        if isinstance(excinfo.value, CaseFailed):
            return "\n".join(f"{self.case.id}: {reason}" for reason in excinfo.value.reasons)
        return super().repr_failure(excinfo, style=style)

    def reportinfo(self) -> tuple[Any, int, str]:
        return self.path, 0, f"marl case {self.case.id}"


def _without_samples(robustness: Any) -> Any:
    if robustness is None:
        return None
    from .robustness import without_samples

    return without_samples(robustness)


def _variation_json(text: str) -> dict[str, Any]:
    import json

    try:
        value = json.loads(text)
    except ValueError as exc:
        raise pytest.UsageError(
            f"{plugin.VARIATION_OPTION} {text!r} is not JSON ({exc}); give an object of scenario parameters, "
            "for example '{\"grid_width\": 15}'"
        ) from None
    if not isinstance(value, dict):
        raise pytest.UsageError(f"{plugin.VARIATION_OPTION} must be a JSON object of scenario parameters, not {text!r}")
    return value


def _robustness_plan(
    case_id: str, budget: str, settings: Any, count: int | None, explicit: list, scenario: ScenarioSpec
) -> Any:
    if not settings and not explicit:
        return None  # nothing declared: robustness.py (and Hypothesis) stay unimported
    from .robustness import resolve_plan
    from .strategies import strategies_of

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


def _interrupted_by_ctrl_c(error: BaseException | None) -> bool:
    """True when a KeyboardInterrupt is somewhere in the chain of exceptions that led to ``error``."""
    seen = set()
    while error is not None and id(error) not in seen:
        if isinstance(error, KeyboardInterrupt):
            return True
        seen.add(id(error))
        error = error.__cause__ or error.__context__
    return False


def case_samples(case: Case, outcome: Any) -> tuple[str, dict[str, list[float]]]:
    """The gate's samples: per evaluation episode for a reference policy, per HPO trial for a learner."""
    from .baselines import episode_samples, trial_samples

    if case.algorithm.learns:
        return "trial", trial_samples(t.summary for t in outcome.trials)
    evaluation = outcome.evaluation
    return "episode", episode_samples(evaluation.rewards, evaluation.lengths, evaluation.successes)


def case_metadata(case: Case) -> dict[str, Any]:
    """What the case is, as the log's ``case`` metadata records it (enough to reproduce it)."""
    return {
        "case": case.id,
        "scenario": case.scenario.id,
        "scenario_params": dict(case.scenario.params),
        "algorithm": case.algorithm.name,
        "algorithm_factory": str(case.algorithm.factory),
        "learns": case.algorithm.learns,
        "hpo": case.hpo,
        "budget": case.budget.name,
        "budget_profile": dataclasses.asdict(case.budget),
        "seed": case.seed,
        "eval_episodes": case.eval_episodes,
        "thresholds": [str(t) for t in case.thresholds],
    }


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


class MarlSession:
    """Per-session state of the suite, registered as a plugin object (no globals, xdist-safe)."""

    def __init__(self, config: pytest.Config) -> None:
        self.config = config
        self.rows: dict[str, dict[str, Any]] = {}
        self.outcomes: dict[str, str] = {}
        workerinput = getattr(config, "workerinput", None)  # set by pytest-xdist in its workers
        # One run id for the controller and all workers: it names the run folder and the studies.
        # The random part keeps two runs started in the same second by one process (pytester) apart.
        self.run_id = (
            workerinput["marl_run_id"] if workerinput else f"{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:6]}"
        )
        self.is_worker = workerinput is not None
        if config.pluginmanager.hasplugin("xdist"):
            config.pluginmanager.register(_XdistRunId(self.run_id), "marl-xdist")
        if config.getoption(plugin.SAVE_BASELINES_OPTION) and config.getoption(plugin.STRICT_BASELINES_OPTION):
            raise pytest.UsageError(
                f"{plugin.SAVE_BASELINES_OPTION} writes the baselines and {plugin.STRICT_BASELINES_OPTION} compares "
                "against them: give one or the other"
            )
        if config.getoption(plugin.REPLAY_OPTION) < 0:
            raise pytest.UsageError(
                f"{plugin.REPLAY_OPTION} must be >= 0 (got {config.getoption(plugin.REPLAY_OPTION)})"
            )
        from .gate import gate_settings  # light: scipy and torch are imported only when a case is compared

        try:
            self.gate_settings = gate_settings(project_settings(config).get("gate", {}))
        except ValueError as exc:
            raise pytest.UsageError(str(exc)) from None
        storage_url = config.getoption(plugin.STORAGE_OPTION)
        if storage_url and not self.is_worker and config.getoption(plugin.SUITE_OPTION):
            # Create the RDB schema once, here, before any worker starts: several processes creating it at
            # once race (SQLite: "UNIQUE constraint failed: alembic_version"). Workers then only add studies.
            import optuna

            try:
                optuna.storages.RDBStorage(storage_url)
            except Exception as exc:
                raise pytest.UsageError(
                    f"{plugin.STORAGE_OPTION} {storage_url!r} is not a usable Optuna RDB storage URL ({exc}); "
                    "give an SQLAlchemy URL such as postgresql://user:password@host/database or sqlite:///file.db"
                ) from None

    def run_dir(self) -> Path:
        """This run's folder: ``<--marl-output or marl-runs/>/<run id>``."""
        return self._folder(plugin.OUTPUT_OPTION, self.config.rootpath / "marl-runs") / self.run_id

    def log_dir(self) -> Path:
        """Where the case logs go: ``--marl-log-dir``, or ``logs/`` in the run's folder."""
        return self._folder(plugin.LOG_DIR_OPTION, self.run_dir() / "logs")

    def baselines_dir(self) -> Path:
        return self._folder(plugin.BASELINES_OPTION, self.config.rootpath / "baselines")

    def _folder(self, option: str, default: Path) -> Path:
        """A folder option, relative to where pytest was invoked; absolute, so every message names it fully."""
        value = self.config.getoption(option)
        return (self.config.invocation_params.dir / value).resolve() if value else default

    def run_context(self) -> Any:
        from .runner import RunContext  # imports torch: only when a case runs

        return RunContext(
            run_dir=self.run_dir(),
            run_id=self.run_id,
            storage_url=self.config.getoption(plugin.STORAGE_OPTION),
            threads=self.config.getoption(plugin.THREADS_OPTION),
            replay_episodes=self.config.getoption(plugin.REPLAY_OPTION),
        )

    def check_baseline(self, case: Case, outcome: Any) -> Any:
        """Save this case's baseline (``--marl-save-baselines``) or compare it with the stored one."""
        from . import baselines, gate

        root = self.baselines_dir()
        if self.config.getoption(plugin.SAVE_BASELINES_OPTION):
            # Written from the finished log by ``runtest`` once the log is closed: the log is the one source.
            path = baselines.baseline_path(root, case.id, case.budget.name)
            return gate.BaselineCheck("saved", path, note=f"baseline written to {path}")
        unit, samples = case_samples(case, outcome)
        alpha, effects = self.gate_settings
        return gate.check_case(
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
            strict=self.config.getoption(plugin.STRICT_BASELINES_OPTION),
            alpha=alpha,
            min_effect=effects,
        )

    def progress_writer(self, case_id: str) -> Any:
        """Where a case's progress lines go: the terminal, or (in an xdist worker) the run's progress file."""
        if self.config.getoption(plugin.PROGRESS_OPTION) == "off":
            return lambda text: None
        if self.is_worker:
            write = progress.file_writer(self.run_dir() / progress.PROGRESS_FILE)
        else:
            write = progress.terminal_writer(self.config) or (lambda line: None)
        return lambda text: write(f"[pytest-marl] {case_id}: {text}")

    def pytest_sessionstart(self, session: pytest.Session) -> None:
        numprocesses = getattr(self.config.option, "numprocesses", None)
        emit = progress.terminal_writer(self.config)
        if self.is_worker or not numprocesses or emit is None or self.config.getoption(plugin.PROGRESS_OPTION) == "off":
            return
        self._tail = progress.ProgressTail(self.run_dir() / progress.PROGRESS_FILE, emit)
        self._tail.start()

    def pytest_sessionfinish(self, session: pytest.Session) -> None:
        tail = getattr(self, "_tail", None)
        if tail is not None:
            tail.stop()

    def cases(self, registry: Registry) -> tuple[list[Case], dict[str, str]]:
        """The selected cases, and a skip reason for each incompatible (algorithm, scenario) pair."""
        config = self.config
        scenarios = _select(
            plugin.SCENARIOS_OPTION, _split(config.getoption(plugin.SCENARIOS_OPTION)), registry.scenarios, "scenario"
        )
        algorithms = _select(
            plugin.ALGORITHMS_OPTION,
            _split(config.getoption(plugin.ALGORITHMS_OPTION)),
            registry.algorithms,
            "algorithm",
        )
        hpo_methods = _select(plugin.HPO_OPTION, _split(config.getoption(plugin.HPO_OPTION)), HPO_METHODS, "HPO method")
        budget_name = config.getoption(plugin.BUDGET_OPTION)
        if budget_name not in BUDGETS:
            raise pytest.UsageError(
                f"{plugin.BUDGET_OPTION}: unknown profile {budget_name!r}; known: {', '.join(BUDGETS)}"
            )
        budget = BUDGETS[budget_name]
        episodes = config.getoption(plugin.EPISODES_OPTION) or budget.eval_episodes
        if episodes < 1:
            raise pytest.UsageError(f"{plugin.EPISODES_OPTION} must be >= 1 (got {episodes})")
        settings = project_settings(config)
        overrides = settings.get("thresholds", {})
        robustness_settings = settings.get("robustness", {})
        explicit = [_variation_json(text) for text in config.getoption(plugin.VARIATION_OPTION)]
        count = config.getoption(plugin.VARIATIONS_OPTION)
        if count is not None and count < 0:
            raise pytest.UsageError(f"{plugin.VARIATIONS_OPTION} must be >= 0 (got {count})")
        base_seed = config.getoption(plugin.SEED_OPTION)
        cases, skips = [], {}
        for scenario_id in scenarios:
            scenario = registry.scenarios[scenario_id]
            for name in algorithms:
                algorithm = registry.algorithms[name]
                for hpo in hpo_methods if algorithm.learns else [None]:
                    cid = case_id(scenario_id, name, hpo)
                    try:
                        defaults = scenario.thresholds if budget.gate_learners or not algorithm.learns else {}
                        thresholds = resolve_thresholds(cid, defaults, scenario_id, overrides, budget.name)
                        plan = _robustness_plan(cid, budget.name, robustness_settings, count, explicit, scenario)
                    except ValueError as exc:
                        raise pytest.UsageError(str(exc)) from None
                    seed = stable_seed(base_seed, cid)
                    cases.append(Case(scenario, algorithm, hpo, budget, episodes, seed, tuple(thresholds), plan))
                    reason = algorithm.skip_reason(scenario)
                    if reason:
                        skips[cid] = reason
        return cases, skips

    @pytest.hookimpl(tryfirst=True)  # before -k / -m deselection, so they apply to our items
    def pytest_collection_modifyitems(self, session: pytest.Session, config: pytest.Config, items: list) -> None:
        if not config.getoption(plugin.SUITE_OPTION):
            return
        registry = build_registry(config)
        cases, skips = self.cases(registry)
        suite = MarlSuite.from_parent(session, name=SUITE_NODE, nodeid=SUITE_NODE)
        new_items: list[pytest.Item] = [
            RegistrationFailure.from_parent(suite, name=f"registration[{_short(error.source)}]", message=error.message)
            for error in registry.errors
        ]
        for case in cases:
            item = MarlCase.from_parent(suite, name=f"case[{case.id}]", case=case, session_state=self)
            if case.id in skips:
                item.add_marker(pytest.mark.skip(reason=skips[case.id]))
            new_items.append(item)
        items.extend(new_items)
        # Report them as collected, so "collected N items" and --collect-only count them like any other test.
        config.hook.pytest_collectreport(report=pytest.CollectReport(suite.nodeid, "passed", None, new_items))

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        for key, value in report.user_properties:
            if key == RESULT_KEY:
                self.rows[report.nodeid] = value
        if report.nodeid.startswith(f"{SUITE_NODE}::case[") and (
            report.when == "call" or (report.when == "setup" and report.outcome != "passed")
        ):
            self.outcomes[report.nodeid] = report.outcome

    def pytest_terminal_summary(self, terminalreporter: Any) -> None:
        if not self.rows and not self.outcomes:
            return
        terminalreporter.write_sep("=", "pytest-marl results")
        for line in format_results_table(self.rows, self.outcomes):
            terminalreporter.write_line(line)
        trials = format_trials_table(self.rows)
        if trials:
            terminalreporter.write_sep("-", "HPO trials: distribution over all trials (the paper's Table 3 view)")
            for line in trials:
                terminalreporter.write_line(line)
        checks = {row["case"]: row["baseline"] for row in self.rows.values() if "baseline" in row}
        if checks:
            terminalreporter.write_sep("-", f"baselines ({self.baselines_dir()})")
            for case_id, check in sorted(checks.items()):
                terminalreporter.write_line(f"{case_id}: {check['note']}")
            saved = sum(check["status"] == "saved" for check in checks.values())
            if saved:
                terminalreporter.write_line(
                    f"wrote {saved} baseline(s): review them with `git diff {self.baselines_dir()}` and commit them"
                )
        robust = {row["case"]: row["robustness"] for row in self.rows.values() if row.get("robustness")}
        if robust:
            from .robustness import summary_line

            terminalreporter.write_sep("-", "robustness: the evaluated policy on generated scenario variations")
            for case_id, robustness in sorted(robust.items()):
                terminalreporter.write_line(f"{case_id}: {summary_line(robustness)}")
        if self.rows:
            log_dir = self.log_dir()
            terminalreporter.write_line(f"case logs (MCAP): {log_dir}")
            terminalreporter.write_line(f"paper report: python -m pytest_marl report {log_dir}")


class _XdistRunId:
    """Hands the controller's run id to every xdist worker (registered only when pytest-xdist is installed)."""

    def __init__(self, run_id: str) -> None:
        self.run_id = run_id

    def pytest_configure_node(self, node: Any) -> None:
        node.workerinput["marl_run_id"] = self.run_id


def _short(source: str) -> str:
    # "entry point 'broken = pkg:x' (group pytest_marl.algorithms) of ..." -> "pytest_marl.algorithms:broken"
    if source.startswith("entry point '"):
        name = source.split("'")[1].split("=")[0].strip()
        group = source.split("(group ")[1].split(")")[0]
        return f"{group}:{name}"
    # "hook pytest_marl_register_algorithms in '/path/to/conftest.py'" -> "hook:to/conftest.py"
    plugin_name = source.split("'")[1] if "'" in source else source
    return "hook:" + "/".join(plugin_name.replace("\\", "/").split("/")[-2:])


def list_registry(config: pytest.Config) -> list[str]:
    """The lines ``pytest --marl-list`` prints."""
    registry = build_registry(config)
    lines = ["scenarios:"]
    for sid, spec in sorted(registry.scenarios.items()):
        lines.append(f"  {sid:<24} {spec.description}  [tags: {', '.join(spec.tags) or '-'}]")
    lines.append("algorithms:")
    for name, spec in sorted(registry.algorithms.items()):
        kind = "learning" if spec.learns else "reference"
        lines.append(f"  {name:<24} {spec.description}  [{kind}]")
    lines.append("HPO methods (learning algorithms only):")
    lines += [f"  {name:<24} {text}" for name, text in HPO_METHODS.items()]
    lines.append("budgets:")
    lines += [
        f"  {b.name:<24} {b.description}: {b.trials} trials x {b.episodes_per_trial} episodes, "
        f"{b.eval_episodes} evaluation episodes"
        for b in BUDGETS.values()
    ]
    if registry.errors:
        lines.append("broken registrations:")
        lines += [f"  {error.message}" for error in registry.errors]
    return lines
