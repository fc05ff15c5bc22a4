"""Learner building blocks: the proportional prioritized sampler."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from pytest_marl.learn import ProportionalPrioritizedSampler


def buffer(alpha: float = 1.0, beta: float = 1.0) -> TensorDictReplayBuffer:
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(100),
        sampler=ProportionalPrioritizedSampler(100, alpha=alpha, beta=beta),
        batch_size=20000,
        priority_key="td_error",
        generator=torch.Generator().manual_seed(0),
    )
    rb.extend(TensorDict({"x": torch.arange(4.0)}, batch_size=[4]))
    return rb


def test_new_transitions_are_sampled_uniformly() -> None:
    counts = torch.bincount(buffer().sample()["x"].long(), minlength=4).float() / 20000
    assert torch.allclose(counts, torch.full((4,), 0.25), atol=0.02)


def test_sampling_is_proportional_to_priority_and_weighted() -> None:
    rb = buffer()
    rb.update_priority(torch.arange(4), torch.tensor([1.0, 1.0, 1.0, 7.0]))
    sample = rb.sample()
    share = (sample["x"] == 3).double().mean()
    assert abs(share - 0.7) < 0.02
    weights = sample["priority_weight"]
    assert torch.allclose(weights[sample["x"] == 3], torch.tensor(1 / 7.0), atol=1e-4)
    assert torch.allclose(weights[sample["x"] == 0], torch.tensor(1.0), atol=1e-6)


def test_update_through_the_buffer_with_sampled_indices() -> None:
    # What DQN does; torchrl's update_tensordict_priority would silently skip a sampler of another class.
    rb = buffer(alpha=0.5)
    sample = rb.sample()
    rb.update_priority(sample.get("index"), torch.full(sample.shape, 16.0))
    assert rb._sampler.max_priority >= 16.0
    assert torch.allclose(rb._sampler.priorities[sample.get("index")], torch.tensor(4.0, dtype=torch.float64))
