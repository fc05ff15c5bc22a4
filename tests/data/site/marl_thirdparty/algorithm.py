"""A deliberately tiny learner: it estimates, from its training episodes, which single move direction of the UAV_HR
earns the most reward, and the UAV_LR acts at random. Enough to exercise the whole interface (suggest, train with
checkpoints, policy) without depending on pytest-marl's own learners."""

from __future__ import annotations

import torch

from pytest_marl.api import TrainingRun


class DirectionPolicy:
    def __init__(self, direction: int, seed: int) -> None:
        self.direction = direction
        self.generator = torch.Generator().manual_seed(seed)

    def reset(self, num_envs: int) -> None:
        pass

    def act(self, observations):
        lr = torch.randint(4, observations["lr"].shape[:2], generator=self.generator)
        hr = torch.randint(4, observations["hr"].shape[:2], generator=self.generator)
        keep = torch.rand(hr.shape, generator=self.generator) < self.bias
        return {"lr": lr, "hr": torch.where(keep, torch.full_like(hr, self.direction), hr)}


class GreedyHR:
    @staticmethod
    def suggest(trial):
        return {"bias": trial.suggest_float("bias", 0.0, 0.9)}

    def __init__(self, scenario, hyperparameters, seed):
        self.scenario = scenario
        self.bias = float(hyperparameters.get("bias", 0.5))
        self.seed = seed
        self.direction = 0

    def _policy(self, direction):
        policy = DirectionPolicy(direction, self.seed)
        policy.bias = self.bias
        return policy

    def train(self, run: TrainingRun) -> None:
        from pytest_marl.evaluation import evaluate

        totals = [0.0] * 4
        for round_ in range(10_000):
            direction = round_ % 4
            result = evaluate(self._policy(direction), self.scenario, 16, seed=run.seed + round_)
            totals[direction] += sum(result.rewards)
            self.direction = max(range(4), key=totals.__getitem__)
            # every episode played is experience: its steps and its (finished) episodes count against the budget
            if run.collected(self.policy(), steps=sum(result.lengths), episodes=result.episodes):
                return

    def policy(self):
        return self._policy(self.direction)


class LabPPO:
    """A lab's variant of a built-in learner, registered under a name of its own: pytest-marl's ``ppo`` with 128
    environments per batch and a learning rate of 2e-3 as its defaults (what ``python -m pytest_marl init`` gates in
    docs/how-to/gate-in-ci.md)."""

    DEFAULTS = {"num_envs": 128, "learning_rate": 2e-3}

    @staticmethod
    def suggest(trial):
        from pytest_marl_algorithms.ppo import PPO

        return PPO.suggest(trial)

    def __init__(self, scenario, hyperparameters, seed):
        from pytest_marl_algorithms.ppo import PPO

        self.inner = PPO(scenario, {**self.DEFAULTS, **hyperparameters}, seed)

    def train(self, run: TrainingRun) -> None:
        self.inner.train(run)

    def policy(self):
        return self.inner.policy()
