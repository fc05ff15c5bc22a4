"""``build_config``: a learner's hyperparameters as its config dataclass, with one sentence for a name or a
value the dataclass does not take.

It must not know any algorithm: it reads the dataclass it is given.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any


def build_config(config_class: type, hyperparameters: Mapping[str, Any], algorithm: str) -> Any:
    """``config_class(**hyperparameters)``, naming any key that is not one of its fields."""
    known = {f.name for f in dataclasses.fields(config_class)}
    unknown = sorted(set(hyperparameters) - known)
    if unknown:
        raise ValueError(
            f"unknown hyperparameter(s) {', '.join(unknown)} for {algorithm}: valid ones are {', '.join(sorted(known))}"
        )
    return config_class(**hyperparameters)
