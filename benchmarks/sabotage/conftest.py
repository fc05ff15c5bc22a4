"""A planted partial regression, as a user's CI would meet it: every built-in learner registered over itself from
this conftest with its learning rate x ``MARL_SABOTAGE_LR`` (default 0.3; ``slowed_learners.py``). Run from the
project root, so that the stored ``ci`` baselines and thresholds gate them (README, "What CI catches")::

    MARL_SABOTAGE_LR=0.3 pytest benchmarks/sabotage --marl-suite -m marl -n 2 \
        --marl-algorithms a2c,a3c,appo,dqn,impala,pg,ppo,rainbow,sac

Each case should fail; its line says which check caught it (threshold, baseline)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))  # slowed_learners, for this process and its spawned actors


def pytest_marl_register_algorithms(config):
    from slowed_learners import FACTOR

    from pytest_marl.core.registry import default_registry

    specs = default_registry().algorithms.values()
    return [
        dataclasses.replace(
            spec,
            factory=f"slowed_learners:{spec.name}",
            description=f"{spec.description} (sabotaged: learning rate x {FACTOR:g})",
        )
        for spec in specs
        if spec.learns and spec.variant_of is None
    ]
