"""Table 2's search regions, as the ``suggest_*`` helpers a learner's ``suggest`` composes (the public face is
``pytest_marl.hpo``, which re-exports this module).

Each helper draws one group of hyperparameters from an Optuna trial, with the paper's bounds and scales; where
Table 2's bounds cannot be used as written (a log scale from 0), the constant beside it says why. Nothing here
imports Optuna: a trial is what is passed in.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import optuna

LAYER_SIZES = (64, 128, 256, 512)
ENTROPY_COEFFICIENT_RANGE = (1e-5, 0.5)
"""Table 2 asks for "logarithmic [0, 0.5]"; a log scale cannot reach 0, so the region starts at 1e-5."""
CLIP_RANGE = (0.05, 1.0)
"""Table 2 asks for "linear [0, 1]"; a clip of 0 freezes the policy, so the region starts at 0.05."""


def suggest_network(trial: optuna.Trial) -> dict[str, Any]:
    """1 to 3 hidden layers, each of 64, 128, 256 or 512 units, chosen per layer."""
    layers = trial.suggest_categorical("hidden_layers", [1, 2, 3])
    return {"hidden_sizes": tuple(trial.suggest_categorical(f"layer_{i + 1}_size", LAYER_SIZES) for i in range(layers))}


def suggest_common(trial: optuna.Trial) -> dict[str, Any]:
    """Learning rate (log [1e-7, 1e-2]), network, discount [0.9, 0.9999], gradient clip [1, 100]."""
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-7, 1e-2, log=True),
        **suggest_network(trial),
        "gamma": trial.suggest_float("gamma", 0.9, 0.9999),
        "max_grad_norm": trial.suggest_float("max_grad_norm", 1.0, 100.0),
    }


def suggest_actor_critic(trial: optuna.Trial) -> dict[str, Any]:
    """Value function coefficient [0, 1] and entropy coefficient (log, see ENTROPY_COEFFICIENT_RANGE)."""
    return {
        "critic_coef": trial.suggest_float("critic_coef", 0.0, 1.0),
        "entropy_coef": trial.suggest_float("entropy_coef", *ENTROPY_COEFFICIENT_RANGE, log=True),
    }


def suggest_clip(trial: optuna.Trial) -> dict[str, Any]:
    return {"clip_epsilon": trial.suggest_float("clip_epsilon", *CLIP_RANGE)}


def suggest_replay(trial: optuna.Trial) -> dict[str, Any]:
    """Buffer size, epsilon time-steps, learning start [1, 5000], prioritized replay, target update [1, 1000]."""
    return {
        "buffer_size": trial.suggest_categorical("buffer_size", [10_000, 25_000, 50_000, 100_000]),
        "epsilon_timesteps": trial.suggest_categorical("epsilon_timesteps", [5_000, 10_000, 50_000]),
        "learning_starts": trial.suggest_int("learning_starts", 1, 5000),
        "prioritized_replay": trial.suggest_categorical("prioritized_replay", [True, False]),
        "target_update_freq": trial.suggest_int("target_update_freq", 1, 1000),
    }


def suggest_vtrace(trial: optuna.Trial) -> dict[str, Any]:
    """Table 2's "use V-trace" (true / false), for IMPALA and APPO."""
    return {"use_vtrace": trial.suggest_categorical("use_vtrace", [True, False])}


def suggest_observation(trial: optuna.Trial) -> dict[str, Any]:
    """The learner-side observation transforms (not in the paper's Table 2): one-hot bins of each entry scaled by the
    scenario's observation bounds (off or 20, sar-v0's side) and the elapsed time over the scenario's episode limit
    (off or on)."""
    return {
        "observation_bins": trial.suggest_categorical("observation_bins", [0, 20]),
        "time_feature": trial.suggest_categorical("time_feature", [False, True]),
    }
