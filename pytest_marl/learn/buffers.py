"""Replay buffers, the learners' memory of transitions (a Foxglove episode replay is another thing: ``logs``): the
proportional prioritized sampler of Ape-X (``ProportionalPrioritizedSampler``, a torchrl ``Sampler``), the priority
of a transition (``td_error_magnitude``), a sampled item's index and weight (``per_item``).

It must not know networks or collection: it samples indices of a torchrl storage.
"""

from __future__ import annotations

from typing import Any

import torch
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler


def per_item(sample: Any, key: str) -> torch.Tensor:
    """A sampled item's ``index`` or ``priority_weight``: one per transition, or per sequence (its first step's)."""
    return sample.get(key).reshape(sample.shape[0], -1)[:, 0]


def td_error_magnitude(td_error: torch.Tensor) -> torch.Tensor:
    """|delta| from the squared TD error that torchrl's ``DQNLoss`` stores in ``td_error``."""
    return td_error.clamp_min(0).sqrt()


class ProportionalPrioritizedSampler(Sampler):
    """Proportional prioritized replay (Schaul et al., 2016) for torchrl replay buffers, in plain torch.

    torchrl's own ``PrioritizedSampler`` needs its compiled segment trees, and the ``_torchrl`` extension of the
    torchrl wheels does not load beside the CPU build of torch 2.13 (undefined symbol): this sampler keeps the
    priorities in a tensor and draws with ``torch.multinomial``, O(size) per batch, which at replay sizes up to
    1e5 costs well under a millisecond. Same contract as torchrl's: new transitions get the largest priority seen,
    ``update_priority(index, |delta|)`` sets ``(|delta| + eps) ** alpha``, samples carry ``priority_weight`` =
    (p_i / p_min) ** -beta. torchrl's ``DQNLoss`` writes the *squared* TD error into ``td_error``: pass its square
    root (``td_error_magnitude``), or priorities come out as |delta| ** (2 alpha).
    """

    def __init__(self, max_size: int, alpha: float, beta: float, eps: float = 1e-8) -> None:
        self.priorities = torch.zeros(max_size, dtype=torch.float64)
        self.alpha, self.beta, self.eps = alpha, beta, eps
        self.max_priority = 1.0

    def sample(self, storage: Any, batch_size: int) -> tuple[torch.Tensor, dict]:
        size = len(storage)
        if size == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        weights = self.priorities[:size]
        index = torch.multinomial(weights, batch_size, replacement=True, generator=self._rng)
        chosen = weights[index]
        return index, {"priority_weight": (chosen / weights.min()).pow(-self.beta).float()}

    def extend(self, index: torch.Tensor) -> None:
        self.priorities[torch.as_tensor(index).reshape(-1)] = self.max_priority**self.alpha

    def add(self, index: int) -> None:
        self.extend(torch.as_tensor([index]))

    @torch.no_grad()
    def update_priority(self, index: Any, priority: Any, *, storage: Any = None) -> None:
        priority = torch.as_tensor(priority, dtype=torch.float64).reshape(-1).abs() + self.eps
        self.max_priority = max(self.max_priority, float(priority.max()))
        self.priorities[torch.as_tensor(index).reshape(-1)] = priority**self.alpha

    def state_dict(self) -> dict[str, Any]:
        return {"priorities": self.priorities.clone(), "max_priority": self.max_priority}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.priorities.copy_(state_dict["priorities"])
        self.max_priority = state_dict["max_priority"]

    def _empty(self) -> None:
        self.priorities.zero_()
        self.max_priority = 1.0

    def dumps(self, path: Any) -> None:
        raise NotImplementedError("ProportionalPrioritizedSampler is not saved to disk")

    def loads(self, path: Any) -> None:
        raise NotImplementedError("ProportionalPrioritizedSampler is not loaded from disk")


def replay_buffer(
    capacity: int, batch_size: int, *, prioritized: bool, alpha: float, beta: float, seed: int
) -> TensorDictReplayBuffer:
    """torchrl's ``TensorDictReplayBuffer`` on a ``LazyTensorStorage`` of ``capacity`` items, sampling
    ``batch_size`` of them proportionally to their ``td_error`` priority (``ProportionalPrioritizedSampler``) or
    uniformly, from a generator seeded with ``seed``."""
    sampler = ProportionalPrioritizedSampler(capacity, alpha, beta) if prioritized else RandomSampler()
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(max(capacity, 1)),
        sampler=sampler,
        batch_size=max(batch_size, 1),
        priority_key="td_error",
        generator=torch.Generator().manual_seed(seed),
    )
