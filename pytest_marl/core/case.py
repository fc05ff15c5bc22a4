"""The case model: one (scenario, algorithm, HPO method) with its budget, seed, thresholds and robustness plan.

A case's id names all three axes (``sar-v0-ppo-basha``; a reference policy has no HPO axis: ``sar-v0-sweep``) and
its seed derives from ``--marl-seed`` and the id alone (``stable_seed``), so its result does not depend on which
xdist worker runs it or in which order. Below the pytest items and the session: nothing here imports pytest, torch
or Optuna.
"""

from __future__ import annotations

import dataclasses
import hashlib
from typing import Any

from ..spec import AlgorithmSpec, HpoMethodSpec, ScenarioSpec
from .budgets import Budget
from .metrics import declared
from .thresholds import Threshold


def stable_seed(*parts: object) -> int:
    """A seed from the parts' text: the same on every machine, process and Python hash seed."""
    digest = hashlib.sha256(":".join(str(p) for p in parts).encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


def case_id(scenario_id: str, algorithm: str, hpo: str | None) -> str:
    return f"{scenario_id}-{algorithm}" + (f"-{hpo}" if hpo else "")


@dataclasses.dataclass(frozen=True, kw_only=True)
class Case:
    scenario: ScenarioSpec
    algorithm: AlgorithmSpec
    hpo_method: HpoMethodSpec | None
    """How a learner is tuned; None for a reference policy."""
    budget: Budget
    eval_episodes: int
    seed: int
    thresholds: tuple[Threshold, ...]
    robustness: Any = None
    """A ``robustness.RobustnessPlan`` when ``[tool.pytest_marl.robustness]`` declares variations for this case."""
    reference: AlgorithmSpec | None = None
    """The budget's reference policy (``ci``: ``random``), evaluated on the same episodes as each re-training seed
    of a learner; None: no reference."""

    @property
    def hpo(self) -> str | None:
        """The HPO method's name (None for a reference policy)."""
        return self.hpo_method.name if self.hpo_method is not None else None

    @property
    def id(self) -> str:
        return case_id(self.scenario.id, self.algorithm.name, self.hpo)

    @property
    def repeatable(self) -> bool:
        """Whether the case's training runs repeat under a seed: its algorithm is deterministic, or its budget's
        changes to the algorithm's defaults include the settings that make it so (``AlgorithmSpec.repeatable_with``:
        ``ci`` runs the asynchronous learners' actors in turns)."""
        return self.algorithm.repeats_with(self.budget.hyperparameters.get(self.algorithm.name, {}))


def case_metadata(case: Case) -> dict[str, Any]:
    """What the case is, as the log's ``case`` metadata records it (enough to reproduce it)."""
    return {
        "case": case.id,
        "scenario": case.scenario.id,
        "scenario_params": dict(case.scenario.params),
        "algorithm": case.algorithm.name,
        "algorithm_factory": str(case.algorithm.factory),
        "learns": case.algorithm.learns,
        "capabilities": {
            "on_policy": case.algorithm.on_policy,
            "asynchronous": case.algorithm.asynchronous,
            "deterministic": case.algorithm.deterministic,
            "repeatable": case.repeatable,
        },
        "hpo": case.hpo,
        "hpo_label": case.hpo_method.label if case.hpo_method is not None else None,
        "budget": case.budget.name,
        "budget_profile": dataclasses.asdict(case.budget),
        "seed": case.seed,
        "eval_episodes": case.eval_episodes,
        "thresholds": [str(t) for t in case.thresholds],
        "reference": case.reference.name if case.reference is not None else None,
        "metrics": {m.name: "higher" if m.higher_is_better else "lower" for m in declared(case.scenario)},
    }
