"""Table 2's search regions, for a learner's ``suggest`` (the public path; the code is ``pytest_marl.run.hpo.regions``).

``from pytest_marl import hpo`` then ``{**hpo.suggest_common(trial), **hpo.suggest_actor_critic(trial)}``. Importing
it imports neither Optuna nor the study driver. The study itself (``run_study``, the storage, the slots) moved to
``pytest_marl.run.hpo``; its old names here still resolve, with a ``DeprecationWarning`` naming the new home.
"""

from __future__ import annotations

import importlib
import warnings
from typing import Any

from .run.hpo.regions import (
    CLIP_RANGE,
    ENTROPY_COEFFICIENT_RANGE,
    LAYER_SIZES,
    suggest_actor_critic,
    suggest_clip,
    suggest_common,
    suggest_network,
    suggest_observation,
    suggest_replay,
    suggest_vtrace,
)

__all__ = [
    "CLIP_RANGE",
    "ENTROPY_COEFFICIENT_RANGE",
    "LAYER_SIZES",
    "suggest_actor_critic",
    "suggest_clip",
    "suggest_common",
    "suggest_network",
    "suggest_observation",
    "suggest_replay",
    "suggest_vtrace",
]

_MOVED = {
    **dict.fromkeys(
        ("run_study", "no_study", "trial_records", "fingerprint", "TrialRecord", "StudyOutcome", "SlotSeededSampler"),
        "pytest_marl.run.hpo.study",
    ),
    "make_storage": "pytest_marl.run.hpo.storage",
    "RECORD_ATTR": "pytest_marl.run.hpo.study",
}


def __getattr__(name: str) -> Any:
    if name not in _MOVED:
        raise AttributeError(f"module 'pytest_marl.hpo' has no attribute {name!r}")
    warnings.warn(
        f"pytest_marl.hpo.{name} moved to {_MOVED[name]}.{name}; import it from there",
        DeprecationWarning,
        stacklevel=2,
    )
    return getattr(importlib.import_module(_MOVED[name]), name)
