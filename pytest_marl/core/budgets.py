"""Budget profiles: how much training, tuning and evaluation a case gets (``--marl-budget``).

A trial's training is stated in **environment steps** (one step of one environment, every agent acting once: a team
transition; a batch of N environments stepped T times is N * T steps) and/or in **finished episodes**; training stops
at whichever is reached first, and its checkpoints (the evaluations the HPO pruner sees) fall on the budget's
fractions of it. ``TrainingRun`` counts both from what the learner reports.

- ``ci`` (the default): the gate that sees learning. No study: every learner trains its defaults, with the budget's
  changes to them (batch sizes and update rates sized for tens of thousands of steps), on a small variation of
  ``sar-v0`` (a 5x5 grid, 15-step episodes, both UAV types) where each of the nine beats the random policy within
  seconds, on several seeds (the training run is the unit), with a threshold per learner that a policy acting at
  random cannot pass, and the random policy evaluated on the same episodes as every seed (the case reports how much
  better than random it was, and at what p-value).
- ``examples``: the learning budget of the example scenarios (``--marl-scenarios example-...``; on the 20x20
  ``sar-v0``, whose learners need millions of steps, its learner cases fail the reference check): no study, each
  learner's defaults re-trained on 5 seeds of 150,000 steps beside the random policy on the same episodes, sized so
  that ``ppo`` and ``sac`` beat random at p < 0.01 on ``example-mpe-spread-continuous-v0`` (docs/scenarios.md gives
  the table).
- ``smoke``: every learner and HPO method end to end on the full 20x20 grid in seconds; no learner separates from
  random there, so learners get no thresholds (a learner's comparison with its baseline still applies).
- ``paper``: the seed paper's protocol read literally (section 4.1.3): 100 trials per algorithm and HPO method, each
  trained for 200 episodes ("200 environment runs", about 14,000 steps) and scored on 200 evaluation episodes. It
  reproduces the paper's random-search rows; at that budget no learner separates from the random policy.
- ``long``: the learning budget on the paper's own 20x20 grid, sized so that the 18 learner cases (nine algorithms x
  random search and BASHA) fit an afternoon on 2 cores: 4 trials of 1M steps (the first the defaults, BASHA pruning the
  others at its rungs), the best re-trained on 5 fresh seeds each scored on 1,000 episodes beside the random policy on
  the same episodes (the training run is the unit a learner is gated and compared on: with 3 seeds x 200 episodes a
  3-step lead over random was not significant on the seed means).

A project declares its own in ``pyproject.toml`` with the same fields, any field left out taken from ``smoke``::

    [tool.pytest_marl.budgets.quick]
    trials = 2
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from .metrics import is_team_return, thresholdable


@dataclasses.dataclass(frozen=True)
class Budget:
    name: str
    description: str
    trials: int
    """HPO trials per learning case (the paper: 100 per algorithm and HPO method); 0: no study, the case trains its
    configuration (the defaults with this budget's ``hyperparameters``) on the ``retrain_seeds`` alone (``ci``)."""
    steps_per_trial: int | None
    """Training environment steps of one trial (team transitions, summed over the batched environments)."""
    episodes_per_trial: int | None
    """Training episodes of one trial (the paper: 200 "environment runs"); None: steps alone."""
    trial_eval_episodes: int
    """Seeded evaluation episodes that score a trial (its HPO objective and its place in the distribution)."""
    checkpoint_eval_episodes: int
    """Episodes of each intermediate evaluation reported to the pruner during a trial."""
    eval_episodes: int
    """Seeded evaluation episodes of the case's final result (the paper: 200)."""
    retrain_seeds: int
    """Fresh seeds the best trial's hyperparameters are re-trained on; their evaluations are pooled."""
    gate_learners: bool
    """Whether the scenario's default thresholds apply to learning cases; at ``smoke`` a learner only has to run
    end to end with finite metrics (thresholds a project sets for it in its config still apply)."""
    checkpoints: int = 4
    """Intermediate evaluations per training run (the pruner's rungs)."""
    first_trial_defaults: bool = False
    """Whether trial 0 trains the algorithm's default hyperparameters instead of a draw from its search region, so
    that a short study's best is never worse than the defaults by the luck of its draws."""
    case_time: str = ""
    """How long one learner case takes at this budget on a 2-core laptop, as measured (shown by ``--marl-list``)."""
    scenario_params: Mapping[str, Mapping[str, Any]] = dataclasses.field(default_factory=dict)
    """Scenario id -> parameter overrides its cases run with at this budget (``ci``: ``sar-v0`` on a 5x5 grid with
    15-step episodes); a scenario not named runs as registered. The baseline records the parameters, so a baseline
    of one variation is never compared with a run of another."""
    hpo_methods: tuple[str, ...] = ()
    """The HPO methods of this budget's cases when ``--marl-hpo`` does not choose; empty: every registered method
    that searches (``ci``: ``defaults``, which trains the algorithm's defaults and searches nothing)."""
    thresholds: Mapping[str, Mapping[str, str]] = dataclasses.field(default_factory=dict)
    """Thresholds of this budget's cases, written as ``[tool.pytest_marl.thresholds]`` is (case-id pattern -> metric
    -> ``"<= 14.5"``): applied after the scenario's defaults and before the project's own, which can override them."""
    hyperparameters: Mapping[str, Mapping[str, Any]] = dataclasses.field(default_factory=dict)
    """Algorithm name -> changes to its defaults at this budget: what trial 0 (``first_trial_defaults``) and the
    ``defaults`` HPO method train, and what every drawn trial starts from. The shipped defaults were sized for
    the ``long`` of before issue 36 (1.5M steps on 20x20); ``ci``'s tens of thousands of steps on a 5x5 grid need
    other batch sizes and update rates."""
    case_minutes: Mapping[str, float] = dataclasses.field(default_factory=dict)
    """Algorithm name -> the wall minutes one of its learner cases took at this budget, as measured (on one core of a
    2-core machine, ``-n 2``): ``--marl-list`` states them beside ``case_time``."""
    seeds_for: Mapping[str, int] = dataclasses.field(default_factory=dict)
    """Algorithm name -> re-training seeds of its learner cases instead of ``retrain_seeds`` (every run, CI's
    too): for the learners whose seeds spread so widely against their lead over the reference that ``retrain_seeds``
    cannot see a partial regression. ``ci`` gives them more only when the first are undecided instead
    (``more_seeds_for``), which costs a clean run fewer seeds for about the same power
    (``benchmarks/gate_false_alarms.py ci --power``)."""
    more_seeds_for: Mapping[str, int] = dataclasses.field(default_factory=dict)
    """Algorithm name -> seeds added to its re-training seeds when the first ones leave the comparison with its stored
    baseline undecided: a sequential test (``gate.first_look``). The first seeds fail the case at
    ``gate.SEQUENTIAL_SHARES[0]`` of alpha and pass it when every metric's p is above ``gate.SEQUENTIAL_FUTILITY``;
    otherwise this many more are trained and all of them are compared at the rest of alpha, so the case's false
    alarms stay at most alpha. A clean run most often stops at the first seeds, and a regression gets the power of
    all of them (``ci``: 5, then 10 more; ``benchmarks/gate_false_alarms.py ci --power``). Not when recording a
    baseline, nor where none is stored."""
    baseline_seeds: Mapping[str, int] = dataclasses.field(default_factory=dict)
    """Algorithm name -> re-training seeds of its learner cases when they record their baseline
    (``--marl-save-baselines``); an algorithm not named records ``retrain_seeds``. More than CI re-trains buys the
    gate power at no cost to CI: a baseline of ``gate.PREDICTION_MIN_SEEDS`` or more is compared by the prediction
    test on its own spread (``stats.prediction_p_value``), and its mean is better known
    (``benchmarks/gate_false_alarms.py ci --power``). Name only learners whose runs repeat under a seed: an asynchronous
    learner's runs move with the machine's load, which a sharper test measured under one load reports as a
    regression on another machine."""
    reference: str = ""
    """An algorithm (``random``) evaluated on the same episodes as every re-training seed of a learner case: the
    case reports the learner's means beside it and the one-sided Welch p-value that the learner is better, over
    training runs (the re-training seeds). Empty: no reference."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "hpo_methods", tuple(self.hpo_methods))
        if not isinstance(self.case_minutes, Mapping) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in self.case_minutes.values()
        ):
            raise ValueError(
                f"budget {self.name!r}: case_minutes must map algorithm names to minutes > 0 "
                f"(got {self.case_minutes!r})"
            )
        object.__setattr__(self, "case_minutes", {str(k): float(v) for k, v in self.case_minutes.items()})
        for name in ("scenario_params", "thresholds", "hyperparameters"):
            value = getattr(self, name)
            if not isinstance(value, Mapping) or not all(isinstance(v, Mapping) for v in value.values()):
                raise ValueError(f"budget {self.name!r}: {name} must be a table of tables (got {value!r})")
            object.__setattr__(self, name, {str(k): dict(v) for k, v in value.items()})
        for pattern, table in self.thresholds.items():
            unknown = sorted(m for m in set(table) - set(thresholdable()) if not is_team_return(m))
            if unknown:
                raise ValueError(
                    f"budget {self.name!r}: thresholds[{pattern!r}] names unknown metric(s) {', '.join(unknown)}; "
                    f"thresholds can gate {', '.join(thresholdable())}"
                )
        if not isinstance(self.reference, str):
            raise ValueError(
                f"budget {self.name!r}: reference must be an algorithm name or '' (got {self.reference!r})"
            )
        for name in ("trial_eval_episodes", "checkpoint_eval_episodes", "eval_episodes", "checkpoints"):
            _positive(self.name, name, getattr(self, name))
        if isinstance(self.trials, bool) or not isinstance(self.trials, int) or self.trials < 0:
            raise ValueError(f"budget {self.name!r}: trials must be an integer >= 0 (got {self.trials!r})")
        if isinstance(self.retrain_seeds, bool) or not isinstance(self.retrain_seeds, int) or self.retrain_seeds < 0:
            raise ValueError(
                f"budget {self.name!r}: retrain_seeds must be an integer >= 0 (got {self.retrain_seeds!r})"
            )
        if not isinstance(self.seeds_for, Mapping) or not all(
            isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in self.seeds_for.values()
        ):
            raise ValueError(
                f"budget {self.name!r}: seeds_for must map algorithm names to integers >= 1 (got {self.seeds_for!r})"
            )
        object.__setattr__(self, "seeds_for", {str(k): int(v) for k, v in self.seeds_for.items()})
        if not isinstance(self.more_seeds_for, Mapping) or not all(
            isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in self.more_seeds_for.values()
        ):
            raise ValueError(
                f"budget {self.name!r}: more_seeds_for must map algorithm names to integers >= 1, the seeds added "
                f"when the first ones are undecided (got {self.more_seeds_for!r})"
            )
        object.__setattr__(self, "more_seeds_for", {str(k): int(v) for k, v in self.more_seeds_for.items()})
        if not isinstance(self.baseline_seeds, Mapping) or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in self.baseline_seeds.values()
        ):
            raise ValueError(
                f"budget {self.name!r}: baseline_seeds must map algorithm names to integers "
                f"(got {self.baseline_seeds!r})"
            )
        for name, count in self.baseline_seeds.items():
            most = self.seeds(str(name)) + self.more_seeds(str(name))
            if count < most:
                raise ValueError(
                    f"budget {self.name!r}: baseline_seeds.{name} = {count} is fewer than the {most} seeds a run of "
                    f"it may re-train (retrain_seeds or seeds_for.{name}, plus more_seeds_for.{name}): give it at "
                    "least that many"
                )
        object.__setattr__(self, "baseline_seeds", {str(k): int(v) for k, v in self.baseline_seeds.items()})
        if self.trials == 0 and self.retrain_seeds == 0:
            raise ValueError(
                f"budget {self.name!r}: with trials = 0 (no study) the case trains only its retrain_seeds: give "
                "retrain_seeds >= 1"
            )
        if self.steps_per_trial is None and self.episodes_per_trial is None:
            raise ValueError(f"budget {self.name!r}: give steps_per_trial, episodes_per_trial or both")
        for name in ("steps_per_trial", "episodes_per_trial"):
            if getattr(self, name) is not None:
                _positive(self.name, name, getattr(self, name))

    def training(self) -> str:
        """One trial's training in words: ``2,000,000 steps``, ``200 episodes``."""
        parts = []
        if self.steps_per_trial is not None:
            parts.append(f"{self.steps_per_trial:,} steps")
        if self.episodes_per_trial is not None:
            parts.append(f"{self.episodes_per_trial:,} episodes")
        return " or ".join(parts)

    def seeds(self, algorithm: str, recording: bool = False) -> int:
        """Re-training seeds of a learner case of ``algorithm``: its ``baseline_seeds`` when it records its
        baseline, else its ``seeds_for``, else ``retrain_seeds``."""
        gated = self.seeds_for.get(algorithm, self.retrain_seeds)
        return self.baseline_seeds.get(algorithm, gated) if recording else gated

    def more_seeds(self, algorithm: str, recording: bool = False) -> int:
        """Seeds a learner case of ``algorithm`` adds when its first ones are undecided against its baseline
        (``more_seeds_for``); 0 when recording a baseline, which trains ``seeds`` at once."""
        return 0 if recording else self.more_seeds_for.get(algorithm, 0)

    def run_limits(self) -> dict[str, int | None]:
        """One training run's budget and checkpoints, as ``training.train_once`` takes them (its ``steps``,
        ``episodes``, ``checkpoints`` and ``checkpoint_episodes``)."""
        return {
            "steps": self.steps_per_trial,
            "episodes": self.episodes_per_trial,
            "checkpoints": self.checkpoints,
            "checkpoint_episodes": self.checkpoint_eval_episodes,
        }

    def line(self) -> str:
        """How ``--marl-list`` shows it."""
        plural = "" if self.retrain_seeds == 1 else "s"
        if self.trials:
            text = (
                f"{self.description}: {self.trials} trials x {self.training()}, {self.retrain_seeds} re-training "
                f"seed{plural}, {self.trial_eval_episodes}/{self.eval_episodes} trial/final evaluation episodes"
            )
            text += ", trial 0 the defaults" if self.first_trial_defaults else ""
        else:
            text = (
                f"{self.description}: no study, {self.retrain_seeds} training run{plural} of {self.training()}, "
                f"{self.eval_episodes} evaluation episodes each"
            )
        for scenario, params in self.scenario_params.items():
            text += f"; {scenario} at {', '.join(f'{k}={v}' for k, v in params.items())}"
        if self.hpo_methods:
            text += f"; HPO: {', '.join(self.hpo_methods)}"
        if self.reference:
            text += f"; each seed beside {self.reference} on the same episodes"
        if self.seeds_for:
            counts = sorted(set(self.seeds_for.values()))
            text += f"; {'/'.join(map(str, counts))} re-training seeds for {', '.join(sorted(self.seeds_for))}"
        if self.more_seeds_for:
            added = sorted(set(self.more_seeds_for.values()))
            text += (
                f"; {'/'.join(map(str, added))} more when the first are undecided against the baseline (sequential) "
                f"for {', '.join(sorted(self.more_seeds_for))}"
            )
        more = {name: n for name, n in sorted(self.baseline_seeds.items()) if n > self.seeds(name)}
        if more:
            counts = sorted(set(more.values()))
            text += f"; a baseline records {'/'.join(map(str, counts))} seeds for {', '.join(more)}"
        if self.thresholds:
            text += f"; a threshold of its own for {len(self.thresholds)} case pattern(s)"
        text += f"; {self.case_time}" if self.case_time else ""
        if self.case_minutes:
            measured = ", ".join(f"{name} {minutes:.0f}" for name, minutes in sorted(self.case_minutes.items()))
            text += f"; minutes per learner case, measured: {measured}"
        return text

    def scenario(self, spec: Any) -> Any:
        """``spec`` (a ``ScenarioSpec``) with this budget's parameter overrides for it, if any."""
        overrides = self.scenario_params.get(spec.id)
        if not overrides:
            return spec
        return dataclasses.replace(spec, params={**spec.params, **overrides})


def _positive(budget: str, name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"budget {budget!r}: {name} must be an integer >= 1 (got {value!r})")


SMOKE = Budget(
    "smoke",
    "every learner and HPO method end to end on the full 20x20 grid, quickly (no learner separates from random)",
    trials=4,
    steps_per_trial=20_000,
    episodes_per_trial=None,
    trial_eval_episodes=50,
    checkpoint_eval_episodes=20,
    eval_episodes=200,
    retrain_seeds=1,
    gate_learners=False,
    case_time="measured here: 15-20 s per learner case with -n 2 on an idle machine (up to 86 s under load)",
)

CI_GRID = {"grid_width": 5, "grid_height": 5, "episode_length": 15}
"""``ci``'s variation of ``sar-v0``: the paper's problem (both UAV types, one target, the same sensors and rewards) on a
5x5 grid with 15-step episodes, where the random policy's episodes last 12.7 steps on average and a sweep's 5.8, and
every learner closes much of that gap within seconds of training (on 6x6 with 20-step episodes the learners needed
two to three times the steps for a smaller and less repeatable lead)."""

CI_HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    # The shipped defaults are sized for 1.5M steps on 20x20 (hundreds of environments per batch); at 50,000 steps
    # that leaves the on-policy learners a handful of updates. Measured on this grid at 50,000 steps (3 seeds each,
    # the random policy 12.7): ppo at its defaults 11.7 and 11.6, with 128 environments 8.9, 8.4, 9.0; a2c 10.9 and
    # 10.6 against 8.0, 8.2, 7.7; pg 11.3 and 11.4 against 7.9, 7.1, 9.3; dqn 13.4 (worse than random) against 11.7,
    # 11.1, 9.7; sac 10.4 and 10.5 in three times the time of 128 environments (10.8, 10.6, 11.2).
    "ppo": {"num_envs": 128},
    "a2c": {"num_envs": 64, "learning_rate": 3e-3},
    # pg with 32 environments and a learning rate of 3e-3: 8.88 (sd 1.49 over 12 runs), its seeds too spread for
    # p < 0.01 at 5 of them; with 64 at 3e-3, 10.7 (sd 0.4); with 64 at 5e-3, 9.07, 9.23, 9.11, 8.57, 8.16, 11.08
    "pg": {"num_envs": 64, "rollout_steps": 15, "learning_rate": 5e-3},
    # The asynchronous learners' actors (a3c's workers) take turns with the learner at ci (actor_schedule /
    # worker_schedule "in_turns", dqn's actor_processes 0): the same lag and staleness on every run of a seed, so
    # their runs repeat and the gate can compare them on a 30-seed baseline's own spread (in processes, their runs
    # moved with the machine's load by up to 0.8 steps, and half their lead lost was caught in 39-76% of CI runs)
    # appo in turns at its own step size and entropy: 10.28 (sd 1.47 over 12 runs, one seed worse than random); with
    # entropy 0.03 10.25 (0.84), with 64 environments per actor 10.88 (0.81), with a learning rate of 3e-3 and
    # entropy 0.03 (as impala) 9.12 (1.16): the widest lead for its spread (10 runs each)
    "appo": {"envs_per_actor": 32, "learning_rate": 3e-3, "entropy_coef": 0.03, "actor_schedule": "in_turns"},
    # impala with envs_per_actor 32 and rollout_steps 15 alone: 11.48 (sd 0.57 over 12 runs), which does not separate
    # from random at 5 seeds; with a learning rate of 3e-3 and entropy 0.03 as well: 10.66, 9.70, 11.19, 9.15
    "impala": {
        "envs_per_actor": 32,
        "rollout_steps": 15,
        "learning_rate": 3e-3,
        "entropy_coef": 0.03,
        "actor_schedule": "in_turns",
    },
    # dqn's defaults (gamma 0.9, lr 1.5e-4, a target copy every 200 updates) are for 1.5M steps; with 8 updates per
    # batch 10.81 (sd 0.89 over 12 runs), with 16: 8.61, 9.12, 7.88
    "dqn": {
        "learning_rate": 1e-3,
        "target_update_freq": 25,
        "updates_per_batch": 16,
        "gamma": 0.99,
        "actor_processes": 0,
    },
    "sac": {"num_envs": 128},
    # C51's support sized to this grid's returns (at most 14 + 15 x 0.25 = 17.75; the default 90 is sar-v0's)
    "rainbow": {"v_max": 20.0},
    "a3c": {"envs_per_worker": 32, "entropy_coef": 0.03, "worker_schedule": "in_turns"},
}
"""Each built-in learner's changes to its defaults at ``ci`` (see ``Budget.hyperparameters``)."""

BUILT_IN_LEARNERS = ("a2c", "a3c", "appo", "dqn", "impala", "pg", "ppo", "rainbow", "sac")
"""The nine of the seed paper, as registered."""

CI_THRESHOLDS: dict[str, dict[str, str]] = {
    # Each learner's one-sided 99.9% prediction bound for a 5-seed mean (pytest_marl.core.thresholds.learning_threshold)
    # from 17 clean training runs of its ci configuration: 12 of `python benchmarks/gate_false_alarms.py ci 12
    # --sabotaged 6` (docs/explanation/ci-sabotage-runs.json) and the 5 seeds of its ci baseline; the
    # comment gives their mean and seed sd (random on the same episodes: 12.35 to 12.51). Each lies below random's
    # 99% bound the other way, so a policy acting at random does not pass. a3c, appo, dqn and impala, whose actors
    # take turns with the learner at ci since issue 37, have theirs from the 30 seeds of their ci baselines
    # (`python -m pytest_marl thresholds --alpha 0.001`).
    f"sar-v0-{name}-defaults": {"mean_episode_length": f"<= {bound:g}"}
    for name, bound in {
        "a2c": 11.6,  # 9.11 (sd 1.29)
        "a3c": 11.8,  # 10.66 (0.69), in turns
        "appo": 11.1,  # 8.96 (1.29), in turns, at a step size of 3e-3
        "dqn": 10.1,  # 8.25 (1.11), its actors in its process
        "impala": 11.3,  # 9.65 (0.98), in turns
        "pg": 11.1,  # 9.39 (0.86)
        "ppo": 10.8,  # 8.96 (0.95)
        "rainbow": 10.9,  # 8.88 (1.07)
        "sac": 11.8,  # 10.70 (0.55); random's bound 11.82
    }.items()
}
"""Each built-in learner's threshold at ``ci`` (see ``Budget.thresholds``)."""

CI = Budget(
    "ci",
    "the gate that sees learning (the default; CI runs it): each learner's defaults on a 5x5 sar-v0, re-trained on "
    "several seeds beside the random policy",
    trials=0,
    steps_per_trial=50_000,
    episodes_per_trial=None,
    trial_eval_episodes=50,
    checkpoint_eval_episodes=20,
    eval_episodes=200,
    retrain_seeds=5,
    # The nine's baselines hold 30 seeds (the asynchronous four repeat under a seed here: their actors take turns,
    # CI_HYPERPARAMETERS), so that CI's are compared on the baseline's own spread (the prediction test); and their
    # test is sequential: 5 seeds, 10 more when those are undecided. With 5 against 30, half their lead lost was caught
    # in 49-100% of cases; with 5+10, in 85-100% (appo 85%, the others 93-100%), on 6.8-7.5 seeds when clean
    # (benchmarks/gate_false_alarms.py ci --power; README, "What CI catches"). Not a third party's learner unless its
    # project says so.
    more_seeds_for={name: 10 for name in BUILT_IN_LEARNERS},
    baseline_seeds={name: 30 for name in BUILT_IN_LEARNERS},
    gate_learners=True,
    checkpoints=1,
    scenario_params={"sar-v0": CI_GRID},
    hpo_methods=("defaults",),
    thresholds=CI_THRESHOLDS,
    hyperparameters=CI_HYPERPARAMETERS,
    reference="random",
    case_time="measured here: 26-171 s per learner case (pg fastest; a3c, which looks twice, slowest) with -n 2 "
    "beside the other tests, on a fresh clone of an idle machine",
)

LONG_HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    # Sized for throughput, so that a case fits 20 minutes on one core: measured at the defaults, 200k steps on one
    # core, sac 3.1k env steps/s (64 environments, 8 replayed samples per collected frame) and rainbow 5.1k (8
    # updates of 256 per 1,024 frames); with these changes 7.0k and 6.2k (a replay ratio of 2 and 1, dqn's).
    "sac": {"num_envs": 256},
    "rainbow": {"updates_per_batch": 4},
    # Step sizes from 2-seed probes at 1M steps on this grid (benchmarks/learning_curve.py --budget long --steps
    # 1000000 --seeds 2 --episodes 500; docs/learning-curves/README.md, "Step sizes at 1M steps"): ppo 64.35 at its
    # default 1e-3, 61.91 at 3e-3 (seeds 59.92, 63.90), 62.80 at 5e-3, 64.65 at 1e-2; dqn 64.78 at 5e-4 (63.99,
    # 65.56) against about 66 at 1.5e-4. The long cases' 5 fresh seeds did not confirm the gain (ppo 64.32, dqn
    # 65.50; docs/long-budget). Three times the step size collapsed a2c, a3c and pg (68-69, worse than random) and
    # made rainbow and sac no better: they keep their defaults.
    "ppo": {"learning_rate": 3e-3},
    "dqn": {"learning_rate": 5e-4},
}
"""Each built-in learner's changes to its defaults at ``long`` (see ``Budget.hyperparameters``)."""

LONG_THRESHOLDS: dict[str, dict[str, str]] = {
    # From each BASHA case's 5 re-training seeds at long (baselines/*-basha@long.json; `python -m pytest_marl
    # thresholds --budget long` prints the bounds): with 5 runs measured, no learner's 99% prediction bound for a
    # 5-run mean lies below random's 99% bound the other way (ppo's is 66.82, random's 65.48), so ci's rule sets
    # none. Here the threshold is random's 99% bound itself (a policy acting at random passes it 1 time in 100),
    # set only where the learner's measured mean is at least 2 standard errors of its seed means below it: ppo
    # 64.32 (SE 0.47, bound 65.48), appo 65.59 (SE 0.25, bound 66.25; 66.1, the bound from random's own long baseline,
    # 66.61 - 2.33 x 0.39 / sqrt(5) = 66.20, rounded down). pg (65.88, SE 0.23, bound 66.15) and the
    # learners that do not beat random at p < 0.01 get none: their cases are held to beating random over their
    # training runs (the reference check, gate.reference_failure), which at this budget most of them fail.
    "sar-v0-ppo-basha": {"mean_episode_length": "<= 65.4"},
    "sar-v0-appo-basha": {"mean_episode_length": "<= 66.1"},
    # ppo_search (not one of the paper's: ppo with the team's search memory), from its cases' 5 re-training seeds at
    # ac7ed85: the learner's own 99% prediction bound for a 5-run mean (53.51, seed sd 2.01 -> 58.27; 52.55, sd
    # 2.00 -> 57.28), far below random's bound the other way (65.98, 65.82)
    "sar-v0-ppo_search-basha": {"mean_episode_length": "<= 58.3"},
    "sar-v0-ppo_search-random": {"mean_episode_length": "<= 57.3"},
}
"""The built-in learners' thresholds at ``long`` (see ``Budget.thresholds``)."""

EXAMPLES_HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    # The example scenarios step at about 1,400 env steps/s (MPE's Python world, through PettingZoo's AEC-to-parallel
    # conversion), so a run of 150,000 steps is about 2 minutes of environment alone; smaller batches than the
    # 20x20 defaults give the learners more updates within it (ppo's 512 environments would leave it 18 updates).
    "ppo": {"num_envs": 64},
    "ppo_search": {"num_envs": 64},  # ppo's, for the same batches (its memory is off there: ppo at its step size)
    "sac": {"num_envs": 64},
}
"""Each built-in learner's changes to its defaults at ``examples`` (see ``Budget.hyperparameters``)."""

EXAMPLES = Budget(
    "examples",
    "the learning budget of the example scenarios (ppo and sac on example-mpe-spread-continuous-v0): each learner's "
    "defaults re-trained on 5 seeds beside the random policy",
    trials=0,
    steps_per_trial=150_000,
    episodes_per_trial=None,
    trial_eval_episodes=50,
    checkpoint_eval_episodes=50,
    eval_episodes=200,
    retrain_seeds=5,
    gate_learners=True,
    checkpoints=1,
    hpo_methods=("defaults",),
    hyperparameters=EXAMPLES_HYPERPARAMETERS,
    reference="random",
    case_time="measured here on example-mpe-spread-continuous-v0: 4-12 min per learner case on one core of a 2-core "
    "machine (python benchmarks/continuous_example.py)",
    # the 7 learners' cases there, as docs/scenarios.md gives them (sac slowest: its updates cost as much as the world),
    # and ppo_search's on a fresh clone (docs/beyond-the-paper)
    case_minutes={
        "a2c": 7.4,
        "a3c": 7.3,
        "appo": 3.7,
        "impala": 7.0,
        "pg": 7.0,
        "ppo": 7.7,
        "ppo_search": 8.6,
        "sac": 12.0,
    },
)

BUDGETS = {
    budget.name: budget
    for budget in (
        CI,
        SMOKE,
        EXAMPLES,
        Budget(
            "paper",
            "the seed paper's protocol read literally (200 training episodes per trial)",
            trials=100,
            steps_per_trial=None,
            episodes_per_trial=200,
            trial_eval_episodes=200,
            checkpoint_eval_episodes=50,
            eval_episodes=200,
            retrain_seeds=3,
            gate_learners=True,
            case_time="4-27 min per learner case with -n 2 on a loaded machine (appo and impala longest: their actor "
            "processes start afresh for each of the 100 trials)",
        ),
        Budget(
            "long",
            "the learning budget on the paper's 20x20 grid: each learner tuned, its best re-trained on 5 seeds "
            "beside the random policy on the same episodes",
            trials=4,
            steps_per_trial=1_000_000,
            episodes_per_trial=None,
            trial_eval_episodes=200,
            checkpoint_eval_episodes=100,
            eval_episodes=1000,
            retrain_seeds=5,
            gate_learners=True,
            first_trial_defaults=True,
            hyperparameters=LONG_HYPERPARAMETERS,
            thresholds=LONG_THRESHOLDS,
            reference="random",
            case_time="measured here with -n 2 (the BASHA cases, in a worktree of the commit, tests sharing the "
            "machine part of the time): 7.5-21.7 min per learner case, the nine about 51 min on two workers",
            case_minutes={
                "a2c": 9.5,
                "a3c": 10.8,
                "appo": 7.5,
                "dqn": 11.0,
                "impala": 7.9,
                "pg": 13.5,
                # its BASHA case on a fresh clone of eba4937, the machine otherwise idle (the random-search case,
                # every trial to the end: 32.9); the 9.5 stated before was not repeated
                "ppo": 18.7,
                # its random-search case (every trial to the end) on a fresh clone of 77d85b4, the machine otherwise
                # idle; BASHA 25.2 (30.0 and 31.5 before 77d85b4 made the search memory's resets and ppo's
                # minibatches cheaper, with the same numbers to the last digit)
                "ppo_search": 26.2,
                "rainbow": 21.7,
                "sac": 10.0,
            },
        ),
    )
}
"""The built-in budgets."""

FIELDS = {f.name for f in dataclasses.fields(Budget)} - {"name"}


def project_budgets(settings: Mapping[str, Any], source: str = "[tool.pytest_marl.budgets]") -> dict[str, Budget]:
    """The built-ins plus a project's ``[tool.pytest_marl.budgets.<name>]`` tables (fields left out: ``smoke``'s)."""
    if not isinstance(settings, Mapping):
        raise ValueError(f"{source} must be a table of budgets, one [tool.pytest_marl.budgets.<name>] each")
    out = dict(BUDGETS)
    for name, table in settings.items():
        where = f"{source[:-1]}.{name}]"
        if not isinstance(table, Mapping):
            raise ValueError(f"{where} must be a table of budget fields ({', '.join(sorted(FIELDS))})")
        unknown = sorted(set(table) - FIELDS)
        if unknown:
            raise ValueError(f"{where}: unknown field(s) {', '.join(unknown)}; valid: {', '.join(sorted(FIELDS))}")
        fields = {**dataclasses.asdict(SMOKE), "description": f"declared in {where}", "case_time": ""}
        try:
            out[name] = Budget(**{**fields, **dict(table), "name": name})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from None
    return out
