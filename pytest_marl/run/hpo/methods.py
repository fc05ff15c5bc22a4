"""The built-in HPO methods of the seed paper (sections 2.6 and 4.1.3), registered through the entry-point group
``pytest_marl.hpo_methods`` exactly as a third party registers its own (say CMA-ES or Hyperband from Optuna):

- ``random``: random search, Optuna's ``RandomSampler``; every trial trains to the end;
- ``basha``: Bayesian optimisation (``TPESampler``, sequential model-based, its random start-up sized to the study:
  ``tpe_startup_trials``) with asynchronous successive halving (``SuccessiveHalvingPruner``), fed by the evaluations
  a learner reports at each checkpoint of its training;
- ``defaults``: no search (not the paper's): every trial trains the algorithm's defaults, with the budget's changes
  to them (``Budget.hyperparameters``). The ``ci`` budget's cases use it: a gate on a configuration, not on the luck
  of a draw. It runs where a budget or ``--marl-hpo`` names it.

A spec names its sampler and pruner as ``"module:attr"`` strings, so listing the methods imports no Optuna.
"""

from __future__ import annotations

from typing import Any

from ...spec import HpoMethodSpec


def random_sampler(seed: int) -> Any:
    import optuna

    return optuna.samplers.RandomSampler(seed=seed)


def tpe_startup_trials(trials: int | None) -> int:
    """TPE's random start-up for a study of ``trials`` trials: Optuna's 10 where there are 30 or more, else a third
    of them and at least 2, so that TPE models the later trials at every shipped budget (``smoke``'s 4 trials: 2 at
    random, the defaults among them, then 2 from TPE; ``long``'s 10: 3 then 7; ``paper``'s 100: 10 then 90). With
    Optuna's default of 10 a study of 10 trials or fewer is random search."""
    if trials is None:
        return 10
    return min(10, max(2, trials // 3))


def tpe_sampler(seed: int, trials: int | None = None) -> Any:
    import optuna

    return optuna.samplers.TPESampler(seed=seed, n_startup_trials=tpe_startup_trials(trials))


def successive_halving() -> Any:
    import optuna

    return optuna.pruners.SuccessiveHalvingPruner()


RANDOM = HpoMethodSpec(
    name="random",
    sampler="pytest_marl.run.hpo.methods:random_sampler",
    description="random search (Optuna RandomSampler)",
    label="Random",
)

BASHA = HpoMethodSpec(
    name="basha",
    sampler="pytest_marl.run.hpo.methods:tpe_sampler",
    pruner="pytest_marl.run.hpo.methods:successive_halving",
    description=(
        "Bayesian optimisation with asynchronous successive halving (Optuna TPE after min(10, max(2, trials // 3)) "
        "random start-up trials + SuccessiveHalvingPruner)"
    ),
    label="BASHA",
)

DEFAULTS = HpoMethodSpec(
    name="defaults",
    sampler="pytest_marl.run.hpo.methods:random_sampler",  # never asked: a trial of this method draws nothing
    description="no search: every trial trains the algorithm's defaults with the budget's changes (the ci budget's)",
    label="Defaults",
    searches=False,
)
