"""Performance thresholds: small gate objects that explain their own failure in one sentence with the numbers.

A threshold is written ``"<metric> <op> <value>"`` or, in a table, ``metric = "<op> <value>"``; ``"off"`` removes an
inherited one. A scenario declares defaults for every case on it (``ScenarioSpec.thresholds``); a project overrides
them per case in ``pyproject.toml``::

    [tool.pytest_marl.thresholds]
    "sar-v0-*" = { success_rate = ">= 0.1" }         # every case on sar-v0
    "sar-v0-sweep" = { mean_episode_length = "<= 50" }

Keys are case ids or ``fnmatch`` patterns over them; a key with ``@`` is matched against ``<case id>@<budget>``
instead (``"sar-v0-ppo-*@smoke"``), so a threshold can hold at one budget only. Matching entries apply in file order,
later ones winning per metric.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import math
import operator
from collections.abc import Mapping
from typing import Any

from .metrics import thresholdable

METRICS = thresholdable()
"""Gate-able metrics and the key of each one's standard error in a case summary. The ``trials_`` ones (learners
only) are means over all HPO trials; the others are the best hyperparameters re-trained, or the reference policy."""

_OPS = {">=": operator.ge, "<=": operator.le, ">": operator.gt, "<": operator.lt}


@dataclasses.dataclass(frozen=True)
class Threshold:
    metric: str
    op: str
    value: float
    source: str = ""
    """Where it was declared (scenario default or config key), for error messages."""

    def fails(self, summary: Mapping[str, float]) -> str | None:
        """None when the summary meets the threshold, else one line with value, SE, threshold and the miss."""
        measured = summary[self.metric]
        se = summary.get(METRICS[self.metric], float("nan"))
        if math.isfinite(measured) and _OPS[self.op](measured, self.value):
            return None
        miss = abs(measured - self.value) if math.isfinite(measured) else float("nan")
        return (
            f"{self.metric} {measured:.4g} ± {se:.2g} missed threshold {self.op} {self.value:g} "
            f"by {miss:.4g} (from {self.source})"
        )

    def __str__(self) -> str:
        return f"{self.metric} {self.op} {self.value:g}"


def parse_threshold(metric: str, text: Any, source: str) -> Threshold | None:
    """``parse_threshold("success_rate", ">= 0.5", ...)``; ``"off"`` gives None. Errors are one sentence."""
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r} in {source}: thresholds can gate {', '.join(METRICS)}")
    if not isinstance(text, str):
        raise ValueError(f"threshold for {metric} in {source} must be a string like '>= 0.5' or 'off' (got {text!r})")
    stripped = text.strip()
    if stripped == "off":
        return None
    for op in sorted(_OPS, key=len, reverse=True):
        if stripped.startswith(op):
            try:
                value = float(stripped[len(op) :])
            except ValueError:
                break
            if math.isfinite(value):
                return Threshold(metric, op, value, source)
            break
    raise ValueError(
        f"threshold {text!r} for {metric} in {source} is not valid: write an operator (>=, <=, >, <) and a finite "
        "number, for example '>= 0.5', or 'off'"
    )


def resolve_thresholds(
    case_id: str, scenario_defaults: Mapping[str, str], scenario_id: str, overrides: Mapping[str, Any], budget: str = ""
) -> list[Threshold]:
    """Scenario defaults, then every matching ``[tool.pytest_marl.thresholds]`` entry in file order."""
    chosen: dict[str, Threshold | None] = {
        metric: parse_threshold(metric, text, f"scenario {scenario_id} defaults")
        for metric, text in scenario_defaults.items()
    }
    for pattern, table in overrides.items():
        if not fnmatch.fnmatchcase(f"{case_id}@{budget}" if "@" in pattern else case_id, pattern):
            continue
        source = f"[tool.pytest_marl.thresholds] {pattern!r}"
        if not isinstance(table, Mapping):
            raise ValueError(f"{source} must be a table of metric = '<op> <value>' (got {table!r})")
        for metric, text in table.items():
            chosen[metric] = parse_threshold(metric, text, source)
    return [t for t in chosen.values() if t is not None]
