"""Exploration: Ape-X's per-actor exploration rates (Horgan et al., 2018), ``epsilon_i = base ** (1 + alpha * i /
(K - 1))`` for actor i of K, each annealed from 1 over a run's first frames, applied epsilon-greedily over every
group's greedy action (``ApeXExploration``), in whichever process collects (``apex_exploration``: one process's);
and one epsilon for every environment, annealed linearly (``AnnealedEpsilonGreedy``, Rainbow's on top of its noise).

It must not know Q-networks, losses or replay: it reads each group's greedy action and writes the explored one.
"""

from __future__ import annotations

import dataclasses
import os

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from ..core.groups import Group

EPSILON = "epsilon"
"""Root key of the exploration rate each environment's step was taken with (``ApeXExploration`` writes it, in
whichever process collects): what a test or a diagnostic reads to see each actor's schedule."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class ApeXActors:
    """Ape-X's actors: how many, how many environments each steps, and the law of their exploration rates."""

    count: int
    """K, the number of actors."""
    envs_per_actor: int
    epsilon: float
    """The base rate: actor i explores with ``epsilon ** (1 + alpha * i / (K - 1))``."""
    alpha: float


def apex_epsilons(actors: ApeXActors, envs_per_actor: int | None = None) -> torch.Tensor:
    """Each environment's final epsilon: actor i's Ape-X rate, repeated over its environments (``envs_per_actor``
    of them, ``actors.envs_per_actor`` unless given: one actor process holds a slice of each actor's)."""
    k = actors.count
    exponents = torch.tensor([1 + actors.alpha * i / max(k - 1, 1) for i in range(k)], dtype=torch.float64)
    return (actors.epsilon**exponents).float().repeat_interleave(envs_per_actor or actors.envs_per_actor)


class ApeXExploration(TensorDictModuleBase):
    """Epsilon-greedy over each group's greedy action, with one annealed epsilon per environment. With
    ``per_process`` the generator is made on first use, in the process that uses it (an actor process), from the
    seed and that process's id, so that the actor processes do not all explore alike (and no generator has to be
    pickled: torch cannot send one to a spawned process)."""

    def __init__(
        self,
        groups: list[Group],
        final_epsilons: torch.Tensor,
        anneal_frames: int,
        seed: int,
        per_process: bool = False,
    ) -> None:
        super().__init__()
        self.groups = groups
        self.in_keys = [(g.name, "action") for g in groups]
        self.anneal_frames = max(anneal_frames, 1)
        self.out_keys = [(g.name, "action") for g in groups] + [EPSILON]
        self.final_epsilons = final_epsilons
        self.frames = 0
        self.seed = seed
        self.generator = None if per_process else torch.Generator().manual_seed(seed)

    def epsilons(self) -> torch.Tensor:
        progress = min(self.frames / self.anneal_frames, 1.0)
        return 1.0 + (self.final_epsilons - 1.0) * progress

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        if self.generator is None:
            self.generator = torch.Generator().manual_seed(hash((self.seed, os.getpid())) % 2**63)
        epsilon = self.epsilons()
        for group in self.groups:
            greedy = td.get((group.name, "action"))
            explore = torch.rand(greedy.shape, generator=self.generator) < epsilon.unsqueeze(-1)
            random = torch.randint(group.n_actions, greedy.shape, generator=self.generator)
            td.set((group.name, "action"), torch.where(explore, random, greedy))
        td.set(EPSILON, epsilon.unsqueeze(-1).expand(td.batch_size[0], 1).clone())
        self.frames += td.batch_size[0]
        return td


def apex_exploration(
    groups: list[Group], actors: ApeXActors, *, anneal_frames: int, seed: int, processes: int = 0
) -> ApeXExploration:
    """Ape-X's exploration for one collecting process: every actor's environments in the learner's (``processes``
    0), or 1/P of each actor's in each of P actor processes, each of which counts 1/P of the run's frames."""
    if processes:
        epsilons = apex_epsilons(actors, actors.envs_per_actor // processes)
        return ApeXExploration(groups, epsilons, anneal_frames // processes, seed, per_process=True)
    return ApeXExploration(groups, apex_epsilons(actors), anneal_frames, seed)


class AnnealedEpsilonGreedy(TensorDictModuleBase):
    """Epsilon-greedy over each group's (noisy) greedy action, epsilon annealed linearly over the frames collected."""

    def __init__(self, groups: list[Group], initial: float, final: float, anneal_frames: int, seed: int) -> None:
        super().__init__()
        self.groups = groups
        self.in_keys = self.out_keys = [(g.name, "action") for g in groups]
        self.initial, self.final, self.anneal_frames = initial, final, max(anneal_frames, 1)
        self.frames = 0
        self.generator = torch.Generator().manual_seed(seed)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        epsilon = self.initial + (self.final - self.initial) * min(self.frames / self.anneal_frames, 1.0)
        for group in self.groups:
            greedy = td.get((group.name, "action"))
            explore = torch.rand(greedy.shape, generator=self.generator) < epsilon
            random = torch.randint(group.n_actions, greedy.shape, generator=self.generator)
            td.set((group.name, "action"), torch.where(explore, random, greedy))
        self.frames += td.batch_size[0]
        return td
