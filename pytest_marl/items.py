"""The pytest items of the suite: one ``MarlCase`` per case, one ``RegistrationFailure`` per broken plugin, under
the ``MarlSuite`` node (``pytest-marl::case[sar-v0-sweep]``).

A case's result travels to the controller on ``report.user_properties`` (``RESULT_KEY``), never through globals, so
the summary works under ``pytest -n``. Importing this module stays light (no torch): ``MarlCase.runtest`` imports
the runner only when a case runs. The items reach the session's state (folders, storage, progress, the gate) through
the ``session_state`` object they are given; they never import the session module.
"""

from __future__ import annotations

import math
from typing import Any

import pytest

from . import topics
from .case import Case, case_metadata
from .metrics import NAMES as GATED

RESULT_KEY = "marl"
"""Key of the case summary in ``report.user_properties``."""

SUITE_NODE = "pytest-marl"
"""Node id of the parent of every case: cases read ``pytest-marl::case[sar-v0-sweep]``."""


class CaseFailed(Exception):
    """A case ran but missed a threshold or regressed against its baseline; ``reasons`` are one line each."""

    def __init__(self, reasons: list[str]) -> None:
        super().__init__("; ".join(reasons))
        self.reasons = reasons


class MarlCase(pytest.Item):
    """One evaluation case; its outcome is its thresholds and its baseline, its summary row travels on the report."""

    def __init__(self, *, case: Case, session_state: Any, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.case = case
        self.session_state = session_state
        self.add_marker("marl")
        self.extra_keyword_matches.update({case.scenario.id, case.algorithm.name, *([case.hpo] if case.hpo else [])})

    def runtest(self) -> None:
        from .baselines import provenance
        from .logs import CaseLogWriter
        from .runner import run_case  # torch, optuna and the algorithm are imported only now

        case, state = self.case, self.session_state
        log_path = state.log_dir() / f"{case.id}.mcap"
        metadata = {
            topics.CASE_METADATA: case_metadata(case),
            topics.PROVENANCE_METADATA: provenance(case.seed, state.config.rootpath),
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
                    log.write(topics.SUMMARY, {"case": case.id, "verdict": "interrupted"})
                    raise KeyboardInterrupt from exc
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
                "misses": misses,
                "baseline": check.row(),
                "robustness": _without_samples(outcome.robustness),
                "log": str(log_path),
                **result,
            }
            failures = misses + robustness_failures + check.failures
            log.write(topics.SUMMARY, {**row, "verdict": "failed" if failures else "passed", "failures": failures})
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


def _interrupted_by_ctrl_c(error: BaseException | None) -> bool:
    """True when a KeyboardInterrupt is somewhere in the chain of exceptions that led to ``error``."""
    seen = set()
    while error is not None and id(error) not in seen:
        if isinstance(error, KeyboardInterrupt):
            return True
        seen.add(id(error))
        error = error.__cause__ or error.__context__
    return False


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
