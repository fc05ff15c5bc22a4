"""``a3c``: Asynchronous Advantage Actor-Critic (Mnih et al. 2016), Hogwild-style, for heterogeneous agent groups.

``workers`` actor-learner processes (``torch.multiprocessing``) each step batched environments of their own with a
private copy of the networks, compute A2C gradients on their own rollouts (torchrl's ``A2CLoss`` on ``GAE``
advantages, collected by torchrl's ``Collector``) and apply them to the shared parameters, which live in shared
memory, with one Adam whose moments are shared too: no lock, no waiting for the other workers (Hogwild!, Recht et al.
2011). Before each rollout a worker copies the shared parameters into its private copy, so a gradient is computed
on parameters that other workers may already have moved: the staleness A3C accepts. The main process only adds up the
steps and episodes the workers report, evaluates at the budget's checkpoints, and tells the workers to stop when the
budget is spent or the trial is pruned.

**Not deterministic under a seed** (its spec says ``deterministic=False``): which worker's gradient lands first, on
which version of the parameters, depends on how the operating system schedules the processes, so two runs with the
same seed differ. Each worker's environments and sampling are seeded from the run's seed and the worker's index;
``workers=1`` is deterministic, and so is ``worker_schedule = "in_turns"`` (``ci`` runs it): the same workers take
turns in this process, each gradient on parameters ``workers - 1`` updates old. ``self.timeline`` keeps every
worker's update intervals, from which ``update_overlap`` measures how much of the updates ran while another worker
was also updating, and ``update_interleaving`` how often consecutive updates came from different workers.

One actor and one critic per agent group (UAV_LR and UAV_HR never share parameters); Table 1's rows for A3C are
A2C's.
"""

from __future__ import annotations

import copy
import dataclasses
import queue
import time
import traceback
from collections.abc import Mapping
from typing import Any

import optuna
import torch
from tensordict.nn import TensorDictSequential
from torchrl.objectives import A2CLoss, ValueEstimators

from pytest_marl import hpo
from pytest_marl.api import Scenario, TrainingRun
from pytest_marl.core.case import stable_seed
from pytest_marl.learn import (
    ForwardingRun,
    ModulePolicy,
    ObservationLayout,
    SharedCounters,
    actor_critic_keys,
    build_config,
    check_schedule,
    collect,
    estimate_advantages,
    groups_of,
    observation_features,
    observation_layout,
    shared_adam,
    stochastic_actor,
    summed_loss,
    training_env,
    update_interleaving,
    update_overlap,
    value_critic,
)

__all__ = ["A3C", "WORKER_SCHEDULES", "A3CConfig", "shared_adam", "update_interleaving", "update_overlap"]


@dataclasses.dataclass
class A3CConfig:
    learning_rate: float = 1e-3
    """Adam step size (Table 2: log [1e-7, 1e-2])."""
    hidden_sizes: tuple[int, ...] = (128, 128)
    """Units of each hidden layer of the actor and of the critic (Table 2: 1-3 layers of 64/128/256/512)."""
    gamma: float = 0.99
    """Discount factor (Table 2: [0.9, 0.9999])."""
    max_grad_norm: float = 10.0
    """Gradient clip: maximum global norm of each worker's update (Table 2: [1, 100])."""
    critic_coef: float = 0.5
    """Weight of the value-function loss (Table 2: [0, 1])."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus (Table 2: log scale, see pytest_marl.hpo.ENTROPY_COEFFICIENT_RANGE)."""
    gae_lambda: float = 0.95
    """GAE's lambda (not tuned in the paper)."""
    workers: int = 2
    """Actor-learner workers (one per core is the natural choice; this project's machines have 2)."""
    worker_schedule: str = "hogwild"
    """How the workers run (``WORKER_SCHEDULES``): ``hogwild``, each in a process of its own, updating the shared
    parameters with no lock (the paper's; not repeatable under a seed); ``in_turns``, taking turns in this process,
    each gradient computed on parameters ``workers - 1`` updates old (the staleness of Hogwild workers that keep the
    same pace), exact under a seed and with no overlap. Not the paper's hyperparameter: an execution schedule (``ci``
    runs ``in_turns``)."""
    envs_per_worker: int = 64
    """Environments each worker steps together."""
    rollout_steps: int = 8
    """Steps per environment in each worker's rollout; one rollout, one asynchronous gradient step."""
    observation_bins: int = 20
    """Learner-side transform: each observation entry, scaled by the scenario's observation bounds, one-hot over this
    many bins (0: raw; 20 = sar-v0's side; off where the scenario's observation space is unbounded)."""
    time_feature: bool = True
    """Learner-side transform: append the steps since reset over the scenario's episode limit (sar-v0's L_e = 70; off
    where the scenario declares none)."""


WORKER_SCHEDULES = ("hogwild", "in_turns")
"""The values of ``A3CConfig.worker_schedule``."""


class _Networks(torch.nn.Module):
    """Every group's actor and A2C loss (which holds the critic), as one module that can be copied and shared."""

    def __init__(self, groups, config: A3CConfig, layout: ObservationLayout) -> None:
        super().__init__()
        actors, losses = [], []
        for group in groups:
            features = observation_features(
                layout, group, bins=config.observation_bins, time_feature=config.time_feature
            )
            actor = stochastic_actor(group, hidden_sizes=config.hidden_sizes, features=features)
            loss = A2CLoss(
                actor,
                value_critic(group, hidden_sizes=config.hidden_sizes, features=features),
                entropy_coeff=config.entropy_coef,
                critic_coeff=config.critic_coef,
                loss_critic_type="l2",
                functional=False,  # the loss uses the modules' own parameters: the ones a worker copies into
            )
            loss.set_keys(**actor_critic_keys(group))
            loss.make_value_estimator(ValueEstimators.GAE, gamma=config.gamma, lmbda=config.gae_lambda)
            actors.append(actor)
            losses.append(loss)
        self.actors = torch.nn.ModuleList(actors)
        self.losses = torch.nn.ModuleList(losses)
        self.policy_module = TensorDictSequential(*actors)


@dataclasses.dataclass
class _Shared:
    """What every worker process receives: the scenario and config to build its own environments from, and the
    networks and Adam whose parameters and moments live in shared memory."""

    scenario: Scenario
    config: A3CConfig
    groups: list
    networks: _Networks
    optimizer: torch.optim.Adam

    @property
    def parameters(self) -> list[torch.nn.Parameter]:
        return list(self.networks.parameters())


class _Worker:
    """One actor-learner: its own environments (seeded from the run's seed and its index) and private copy of the
    networks; each ``step`` takes one rollout on the private parameters, applies its gradient to the shared ones with
    the shared Adam and copies the shared parameters back. ``run`` receives each rollout's steps and episodes
    (``pytest_marl.learn.collect``'s reporting) and says when to stop."""

    def __init__(self, shared: _Shared, index: int, run_seed: int, run: Any) -> None:
        config = shared.config
        self.shared, self.seed = shared, stable_seed(run_seed, "a3c-worker", index)
        torch.manual_seed(self.seed)
        env = training_env(shared.scenario, config.envs_per_worker, step_count=bool(config.time_feature))
        env.set_seed(self.seed)
        self.local = copy.deepcopy(shared.networks)
        self.local_parameters = list(self.local.parameters())
        self.updates: list[tuple[float, float]] = []
        self.batches = collect(
            env,
            self.local.policy_module,
            run,
            frames_per_batch=config.envs_per_worker * config.rollout_steps,
            groups=shared.groups,
            policy=lambda: None,
        )

    def step(self) -> bool:
        """One rollout and its asynchronous gradient step; False when the run is over (nothing was done)."""
        batch = next(self.batches, None)
        if batch is None:
            return False
        started = time.perf_counter()
        estimate_advantages(batch, self.local.losses)
        total = summed_loss(self.local.losses, batch)
        for p in self.local_parameters:
            p.grad = None
        total.backward()
        torch.nn.utils.clip_grad_norm_(self.local_parameters, self.shared.config.max_grad_norm)
        for common, mine in zip(self.shared.parameters, self.local_parameters):
            common.grad = mine.grad  # this process's view of the shared parameter takes our gradient
        self.shared.optimizer.step()  # Hogwild: no lock
        self.local.load_state_dict(self.shared.networks.state_dict())
        self.updates.append((started, time.perf_counter()))
        return True

    def close(self) -> None:
        self.batches.close()  # shuts the collector down


def _work(shared: _Shared, index: int, run_seed: int, counters: Any, stop: Any, results: Any) -> None:
    """One actor-learner process: rollouts on private parameters, gradients applied to the shared ones. A module-level
    function of picklable arguments, so that the process can be spawned (``torch.multiprocessing`` sends the shared
    parameters and Adam moments as handles to the same shared memory)."""
    try:
        torch.set_num_threads(1)
        worker = _Worker(shared, index, run_seed, SharedCounters(run_seed, counters, stop))
        while worker.step():
            pass
        results.put((index, worker.updates, None))
    except BaseException:  # reported to the main process, which raises it
        results.put((index, [], traceback.format_exc()))


class A3C:
    """The suite's handle on one A3C run: build with hyperparameters, ``train``, then ``policy``."""

    @staticmethod
    def suggest(trial: optuna.Trial) -> dict[str, Any]:
        """Table 1's rows for A3C (those of A2C) in Table 2's regions, plus the learner-side transforms."""
        return {**hpo.suggest_common(trial), **hpo.suggest_actor_critic(trial), **hpo.suggest_observation(trial)}

    def __init__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> None:
        self.config = config = build_config(A3CConfig, hyperparameters, "a3c")
        if config.workers < 1:
            raise ValueError(f"a3c: workers must be >= 1 (got {config.workers})")
        check_schedule(config.worker_schedule, "a3c", "worker_schedule", WORKER_SCHEDULES)
        torch.manual_seed(seed)
        self.scenario, self.seed = scenario, seed
        self.env = scenario.make_batched_env(
            num_envs=config.envs_per_worker
        )  # the groups' shapes; workers build theirs
        self.groups = groups_of(self.env)
        self.layout = observation_layout(scenario, self.env)  # the scenario's observation bounds and episode limit
        self.shared = _Networks(self.groups, config, self.layout)
        self.shared.share_memory()
        self.parameters = list(self.shared.parameters())
        self.optimizer = shared_adam(self.parameters, config.learning_rate)
        self.timeline: list[list[tuple[float, float]]] = []

    def train(self, run: TrainingRun) -> None:
        if self.config.worker_schedule == "in_turns":
            return self._train_in_turns(run)
        # spawn, not fork: forking after torch's OpenMP threads have started is unsafe (and fails on macOS)
        context = torch.multiprocessing.get_context("spawn")
        shared = _Shared(self.scenario, self.config, self.groups, self.shared, self.optimizer)
        counters = context.Array("q", 2)  # steps, episodes
        stop = context.Event()
        results = context.Queue()
        workers = [
            context.Process(target=_work, args=(shared, i, run.seed, counters, stop, results), daemon=True)
            for i in range(self.config.workers)
        ]
        for worker in workers:
            worker.start()
        reported, outcomes = [0, 0], {}
        try:
            while len(outcomes) < len(workers):
                try:
                    index, updates, error = results.get(timeout=0.05)
                    outcomes[index] = (updates, error)
                    if error is not None:
                        break
                except queue.Empty:
                    pass
                steps, episodes = counters[0], counters[1]
                if steps > reported[0] and not stop.is_set():
                    done = run.collected(self.policy(), steps=steps - reported[0], episodes=episodes - reported[1])
                    reported = [steps, episodes]
                    if done:
                        stop.set()
                if not any(w.is_alive() for w in workers) and results.empty():
                    break
        finally:
            stop.set()
            for worker in workers:
                worker.join(timeout=30)
                if worker.is_alive():
                    worker.terminate()
        errors = [error for _, error in outcomes.values() if error]
        if errors:
            raise RuntimeError(f"an a3c worker failed:\n{errors[0]}")
        self.timeline = [updates for updates, _ in outcomes.values()]

    def _train_in_turns(self, run: TrainingRun) -> None:
        """The workers in this process, each taking one rollout and update in turn (0, 1, ..., 0, 1, ...): each
        worker's private parameters were copied after its own last update, so its gradient lands on parameters that
        ``workers - 1`` other updates have moved since, on every run of a seed."""
        shared = _Shared(self.scenario, self.config, self.groups, self.shared, self.optimizer)
        reporting = ForwardingRun(run, self.policy)
        workers = [_Worker(shared, i, run.seed, reporting) for i in range(self.config.workers)]
        try:
            while all(worker.step() for worker in workers):
                pass
        finally:
            for worker in workers:
                worker.close()
        self.timeline = [worker.updates for worker in workers]

    def policy(self) -> ModulePolicy:
        """The shared parameters, evaluated by sampling from the policy, as it was trained."""
        return ModulePolicy(self.shared.policy_module, self.groups, deterministic=False)
