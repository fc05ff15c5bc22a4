"""The batched torch face of the SAR scenario: a torchrl ``EnvBase`` over ``SARBatch`` (N environments as tensors).

Agents are grouped by type, as torchrl's multi-agent wrappers do: ``("lr", "observation")`` has shape
``(N, n_lr, 3 * n_agents)``, ``("lr", "action")`` is categorical over the four moves with shape ``(N, n_lr)``,
``("lr", "reward")`` is ``(N, n_lr, 1)`` and carries the team reward, and the same for ``"hr"``. ``done``,
``terminated`` and ``truncated`` are shared by the whole team (shape ``(N, 1)``) because an episode ends for every
agent at once. Partial resets (``"_reset"``) reset only the masked environments, so torchrl collectors work as usual.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .core import SARBatch
from .params import SARParams

GROUPS = ("lr", "hr")


class SARTorchEnv(EnvBase):
    """``num_envs`` SAR environments stepped together; see the module docstring for the keys."""

    batch_locked = True

    def __init__(self, params: SARParams | None = None, num_envs: int = 1, device: str | torch.device = "cpu") -> None:
        params = params or SARParams()
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.params = params
        self.core = SARBatch(params, num_envs, device=device)
        self.group_map = {
            "lr": [f"lr_{i}" for i in range(params.n_lr)],
            "hr": [f"hr_{i}" for i in range(params.n_hr)],
        }
        self._group_slices = {"lr": slice(0, params.n_lr), "hr": slice(params.n_lr, params.n_agents)}
        n, size = num_envs, params.observation_size
        counts = {"lr": params.n_lr, "hr": params.n_hr}
        self.observation_spec = Composite(
            {
                g: Composite(
                    observation=Unbounded((n, counts[g], size), dtype=torch.float32, device=self.device),
                    shape=(n, counts[g]),
                )
                for g in GROUPS
            },
            shape=(n,),
        )
        self.action_spec = Composite(
            {
                g: Composite(
                    action=Categorical(4, shape=(n, counts[g]), dtype=torch.int64, device=self.device),
                    shape=(n, counts[g]),
                )
                for g in GROUPS
            },
            shape=(n,),
        )
        self.reward_spec = Composite(
            {
                g: Composite(reward=Unbounded((n, counts[g], 1), device=self.device), shape=(n, counts[g]))
                for g in GROUPS
            },
            shape=(n,),
        )
        self.done_spec = Composite(
            done=Categorical(2, shape=(n, 1), dtype=torch.bool, device=self.device),
            terminated=Categorical(2, shape=(n, 1), dtype=torch.bool, device=self.device),
            truncated=Categorical(2, shape=(n, 1), dtype=torch.bool, device=self.device),
            shape=(n,),
        )

    def _set_seed(self, seed: int | None) -> None:
        self.core.seed(0 if seed is None else seed)

    def _group_td(self, group: str, **entries: torch.Tensor) -> TensorDict:
        s = self._group_slices[group]
        return TensorDict(entries, batch_size=(*self.batch_size, s.stop - s.start), device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.batch_size)
        self.core.reset(mask)
        observations = self.core.observations()
        false = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        out = {g: self._group_td(g, observation=observations[:, s]) for g, s in self._group_slices.items()}
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = torch.cat((tensordict.get(("lr", "action")), tensordict.get(("hr", "action"))), dim=1).T
        reward = self.core.step(actions).unsqueeze(-1)
        terminated = self.core.terminated.unsqueeze(-1)
        truncated = self.core.truncated().unsqueeze(-1)
        observations = self.core.observations()
        out = {
            g: self._group_td(
                g, observation=observations[:, s], reward=reward.unsqueeze(1).expand(-1, s.stop - s.start, 1)
            )
            for g, s in self._group_slices.items()
        }
        out.update(done=terminated | truncated, terminated=terminated, truncated=truncated)
        return TensorDict(out, batch_size=self.batch_size, device=self.device)


def make_batched_env(num_envs: int = 1, device: str | torch.device = "cpu", **params) -> SARTorchEnv:
    """Factory named by the ``sar-v0`` spec: keyword parameters as in ``SARParams``."""
    return SARTorchEnv(SARParams.from_mapping(params), num_envs=num_envs, device=device)
