"""The built-in HPO methods of the seed paper (sections 2.6 and 4.1.3), registered through the entry-point group
``pytest_marl.hpo_methods`` exactly as a third party registers its own (say CMA-ES or Hyperband from Optuna):

- ``random``: random search, Optuna's ``RandomSampler``; every trial trains to the end;
- ``basha``: Bayesian optimisation (``TPESampler``, sequential model-based) with asynchronous successive halving
  (``SuccessiveHalvingPruner``), fed by the evaluations a learner reports at each checkpoint of its training.

A spec names its sampler and pruner as ``"module:attr"`` strings, so listing the methods imports no Optuna.
"""

from __future__ import annotations

from typing import Any

from .spec import HpoMethodSpec


def random_sampler(seed: int) -> Any:
    import optuna

    return optuna.samplers.RandomSampler(seed=seed)


def tpe_sampler(seed: int) -> Any:
    import optuna

    return optuna.samplers.TPESampler(seed=seed)


def successive_halving() -> Any:
    import optuna

    return optuna.pruners.SuccessiveHalvingPruner()


RANDOM = HpoMethodSpec(
    name="random",
    sampler="pytest_marl.hpo_methods:random_sampler",
    description="random search (Optuna RandomSampler)",
    label="Random",
)

BASHA = HpoMethodSpec(
    name="basha",
    sampler="pytest_marl.hpo_methods:tpe_sampler",
    pruner="pytest_marl.hpo_methods:successive_halving",
    description="Bayesian optimisation with asynchronous successive halving (Optuna TPE + SuccessiveHalvingPruner)",
    label="BASHA",
)
