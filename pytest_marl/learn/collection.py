"""Collection: the training env (``training_env``: the scenario's batched face with the learner-side
transforms), the synchronous loop (``collect``: a torchrl ``Collector``, seeded, every batch's steps and finished
episodes reported to the ``TrainingRun``, stop when spent or pruned), the asynchronous one (``collect_async``:
actor processes of their own through torchrl's ``MultiAsyncCollector``, weights sent after every update, the
wall-clock overlap measured by ``AsyncCollection``) and its repeatable schedule (``collect_in_turns``: the same
actors taking turns with the learner in this process, each batch one round of updates old, exact under a seed);
``actor_batches`` picks one of the two by a learner's ``actor_schedule`` (``ACTOR_SCHEDULES``).

It must not know losses or networks beyond the policy module it is handed.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector, MultiAsyncCollector
from torchrl.data import Unbounded
from torchrl.envs import (
    EnvBase,
    StepCounter,
    Transform,
    TransformedEnv,
)

from ..api import Policy, TrainingRun
from ..core.case import stable_seed
from ..core.groups import Group, groups_of
from .features import POSITIONS_TAG, CoverageMemory
from .returns import expand_done_keys
from .search import SearchMap, SearchMemory


def with_step_count(env: EnvBase, needed: bool = True) -> EnvBase:
    """The env with torchrl's ``StepCounter`` (``step_count``: steps since reset) when the time feature ``needed``
    it; otherwise the env itself (the transform costs a few percent of a fast learner's throughput)."""
    return TransformedEnv(env, StepCounter()) if needed else env


def with_coverage(env: EnvBase, bins: int) -> EnvBase:
    """The env with the learner's ``CoverageMemory`` over a ``bins`` x ``bins`` grid (``bins`` 0: the env itself)."""
    if not bins:
        return env
    env = env if isinstance(env, TransformedEnv) else TransformedEnv(env)
    env.append_transform(CoverageMemory(groups_of(env), bins))
    return env


def with_search(env: EnvBase, search: SearchMap | None) -> EnvBase:
    """The env with the learner's ``SearchMemory`` over ``search``'s tables (None: the env itself)."""
    if search is None:
        return env
    env = env if isinstance(env, TransformedEnv) else TransformedEnv(env)
    env.append_transform(SearchMemory(groups_of(env), search))
    return env


def training_env(
    scenario: Any, num_envs: int, *, step_count: bool, coverage_bins: int = 0, search: SearchMap | None = None
) -> EnvBase:
    """The scenario's batched face with ``num_envs`` environments, with ``StepCounter`` when the time feature needs
    it, the coverage memory when ``coverage_bins`` and the search memory when ``search``: the one way every
    learner builds its env, a module-level function, so ``functools.partial(training_env, ...)`` can build an actor
    process's env."""
    if coverage_bins and POSITIONS_TAG not in scenario.spec.tags:
        raise ValueError(
            f"coverage_memory and novelty_bonus read each agent's observation as (x, y, flag) triples, which scenario "
            f"{scenario.id!r} does not declare (a scenario that does has the tag {POSITIONS_TAG!r}, as sar-v0); set "
            "coverage_memory = 0 and novelty_bonus = 0 on it"
        )
    env = with_coverage(with_step_count(scenario.make_batched_env(num_envs=num_envs), needed=step_count), coverage_bins)
    return with_search(env, search)


def collect(
    env: EnvBase,
    module: TensorDictModuleBase,
    run: TrainingRun,
    *,
    frames_per_batch: int,
    groups: Sequence[Group],
    policy: Callable[[], Policy],
) -> Iterator[TensorDictBase]:
    """Batches of ``frames_per_batch`` environment steps collected by torchrl's ``Collector`` with ``module``, seeded
    with the run's seed, done keys copied into each group. After the caller has learnt from a batch (the body of its
    ``for`` loop), the batch's steps and finished episodes are reported to ``run`` with ``policy()``; the loop ends
    when the budget is spent or the trial was pruned, and the collector is shut down in every case."""
    collector = Collector(
        env, module, frames_per_batch=frames_per_batch, total_frames=-1, auto_register_policy_transforms=False
    )
    collector.set_seed(run.seed)
    try:
        for batch in collector:
            expand_done_keys(batch, groups)
            yield batch
            if run.collected(policy(), steps=batch.numel(), episodes=episodes_finished(batch)):
                return
    finally:
        collector.shutdown()


WALL_TIME = "wall_time"
"""Root key, in actor processes' data, of the monotonic clock (shared by all processes) when each step was taken."""


ACTOR = "actor"
"""Root key, in actor processes' data, of the index of the actor process that collected each step."""


class ActorStamps(Transform):
    """Writes, at every reset and step of an actor process's env, ``time.monotonic()`` into ``wall_time`` (so that a
    learner can tell when its actors collected each step of a batch) and the actor's index into ``actor`` (so that
    it can keep per-actor state across the batches of an asynchronous collection: ``NStepReturns``' unfinished
    transitions)."""

    def __init__(self, actor: int) -> None:
        super().__init__(in_keys=[], out_keys=[WALL_TIME, ACTOR])
        self.actor = int(actor)

    def _stamp(self, td: TensorDictBase) -> TensorDictBase:
        import time

        td.set(WALL_TIME, torch.full((*td.batch_size, 1), time.monotonic(), dtype=torch.float64))
        td.set(ACTOR, torch.full((*td.batch_size, 1), self.actor, dtype=torch.int64))
        return td

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._stamp(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._stamp(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Any) -> Any:
        for key, dtype in ((WALL_TIME, torch.float64), (ACTOR, torch.int64)):
            observation_spec[key] = Unbounded(shape=(*observation_spec.shape, 1), dtype=dtype)
        return observation_spec


def _clocked_env(make_env: Callable[[], EnvBase], actor: int = 0) -> EnvBase:
    env = make_env()
    env = env if isinstance(env, TransformedEnv) else TransformedEnv(env)
    env.append_transform(ActorStamps(actor))
    return env


def actor_of(batch: TensorDictBase) -> int:
    """The actor process that collected a batch of ``collect_async`` (0 for a batch collected in this process)."""
    return int(batch.get(ACTOR).reshape(-1)[0]) if ACTOR in batch.keys() else 0


ASYNC_KEYS = (WALL_TIME, ("next", WALL_TIME), ACTOR, ("next", ACTOR))
"""The keys ``collect_async`` adds to every batch, for a learner to drop before it stores transitions."""


class AsyncCollection:
    """How far an asynchronous collection overlapped with learning: of the env steps the actors took (in the
    batches the learner received), how many they took while the learner was updating (``overlap`` 1: collection
    never waited for learning; 0: the two took turns), and the share of the wall time the learner was updating."""

    def __init__(self) -> None:
        self.updates: list[tuple[float, float]] = []
        self.steps = 0
        self.steps_during_updates = 0
        self.wall_seconds = 0.0

    def count(self, batch: TensorDictBase) -> None:
        """Count a batch's steps, and those taken during an update already finished (a batch arrives after every
        step in it was taken, so no later update can matter)."""
        import bisect

        stamps = batch.get(("next", WALL_TIME)).reshape(-1).tolist()
        starts = [a for a, _ in self.updates]
        self.steps += len(stamps)
        for t in stamps:
            i = bisect.bisect_right(starts, t) - 1
            self.steps_during_updates += i >= 0 and t <= self.updates[i][1]

    @property
    def overlap(self) -> float:
        return self.steps_during_updates / self.steps if self.steps else 0.0

    def summary(self) -> dict[str, float]:
        busy = sum(b - a for a, b in self.updates)
        return {
            "actor_steps": float(self.steps),
            "actor_steps_during_updates": float(self.steps_during_updates),
            "overlap": self.overlap,
            "learner_busy": busy / self.wall_seconds if self.wall_seconds else 0.0,
        }


def collect_async(
    make_env: Callable[[], EnvBase],
    module: TensorDictModuleBase,
    run: TrainingRun,
    *,
    actors: int,
    frames_per_batch: int,
    groups: Sequence[Group],
    policy: Callable[[], Policy],
    stats: list[AsyncCollection] | None = None,
) -> Iterator[TensorDictBase]:
    """``collect`` with the environments stepped by ``actors`` processes of their own (torchrl's
    ``MultiAsyncCollector``): each actor keeps collecting with the weights it last received while the learner learns
    from the batch it was given (the body of the caller's ``for`` loop); after that body the learner's weights are
    sent to the actors and the batch is reported to ``run``. ``make_env`` must be picklable (actors are spawned).
    The batches come in the order the actors finish them, so a run is not repeatable under a seed. ``stats``, if
    given, receives an ``AsyncCollection`` that measures how far collection and learning overlapped."""
    import functools
    import time

    measure = AsyncCollection()
    if stats is not None:
        stats.append(measure)
    collector = MultiAsyncCollector(
        [functools.partial(_clocked_env, make_env, actor=i) for i in range(actors)],
        module,
        frames_per_batch=frames_per_batch,
        total_frames=-1,
        auto_register_policy_transforms=False,
    )
    collector.set_seed(run.seed)
    started = time.perf_counter()
    try:
        for batch in collector:
            expand_done_keys(batch, groups)
            measure.count(batch)
            update_started = time.monotonic()
            yield batch
            measure.updates.append((update_started, time.monotonic()))
            collector.update_policy_weights_()
            if run.collected(policy(), steps=batch.numel(), episodes=episodes_finished(batch)):
                return
    finally:
        measure.wall_seconds = time.perf_counter() - started
        collector.shutdown()


def collect_in_turns(
    make_env: Callable[[], EnvBase],
    module: TensorDictModuleBase,
    run: TrainingRun,
    *,
    actors: int,
    frames_per_batch: int,
    groups: Sequence[Group],
    policy: Callable[[], Policy],
    stats: list[AsyncCollection] | None = None,
) -> Iterator[TensorDictBase]:
    """``collect_async``'s actors on a fixed schedule, in this process: each of ``actors`` actors steps environments
    of its own (``make_env``, seeded from the run's seed and its index) with a copy of ``module``'s weights, and the
    actors deliver their batches in turn (0, 1, ..., 0, 1, ...). After the learner has learnt from a batch (the body
    of the caller's ``for`` loop), the actor that collected it receives the learner's weights and the batch is
    reported to ``run``. So every batch after the first round was collected by weights ``actors - 1`` updates older
    than the learner's: the lag that ``collect_async``'s actors have when they and the learner keep the same pace,
    which V-trace corrects as before, but now the same on every run of a seed. What it gives up is the overlap: the
    actors collect while the learner waits, and the learner learns while they wait. Batches carry the same keys as
    ``collect_async``'s (``ASYNC_KEYS``, ``actor_of``)."""
    import copy
    import time

    if actors < 1:
        raise ValueError(f"collect_in_turns: actors must be >= 1 (got {actors})")
    measure = AsyncCollection()
    if stats is not None:
        stats.append(measure)
    copies = [copy.deepcopy(module) for _ in range(actors)]
    collectors = []
    for i, actor_module in enumerate(copies):
        collector = Collector(
            _clocked_env(make_env, actor=i),
            actor_module,
            frames_per_batch=frames_per_batch,
            total_frames=-1,
            auto_register_policy_transforms=False,
        )
        collector.set_seed(stable_seed(run.seed, "actor", i))
        collectors.append(collector)
    streams = [iter(c) for c in collectors]
    started = time.perf_counter()
    try:
        turn = 0
        while True:
            actor = turn % actors
            batch = next(streams[actor])
            expand_done_keys(batch, groups)
            measure.count(batch)
            update_started = time.monotonic()
            yield batch
            measure.updates.append((update_started, time.monotonic()))
            copies[actor].load_state_dict(module.state_dict())
            if run.collected(policy(), steps=batch.numel(), episodes=episodes_finished(batch)):
                return
            turn += 1
    finally:
        measure.wall_seconds = time.perf_counter() - started
        for collector in collectors:
            collector.shutdown()


ACTOR_SCHEDULES = ("async", "in_turns")
"""How a learner with actors runs them (its ``actor_schedule``): ``async``, in processes of their own that collect
while the learner learns (``collect_async``: the paper's, not repeatable under a seed), or ``in_turns``, taking turns
with the learner in this process on a fixed schedule (``collect_in_turns``: exact under a seed, no overlap)."""


def check_schedule(
    schedule: str, what: str, option: str = "actor_schedule", choices: Sequence[str] = ACTOR_SCHEDULES
) -> None:
    """Refuse an unknown schedule in one sentence that names the valid ones."""
    if schedule not in choices:
        raise ValueError(f"{what}: {option} = {schedule!r} is not one of {', '.join(map(repr, choices))}")


def actor_batches(
    schedule: str, make_env: Callable[[], EnvBase], module: TensorDictModuleBase, run: TrainingRun, **options: Any
) -> Iterator[TensorDictBase]:
    """``collect_async`` (``schedule`` ``async``) or ``collect_in_turns`` (``in_turns``) with the same arguments."""
    check_schedule(schedule, "actor_batches")
    collect_with = collect_async if schedule == "async" else collect_in_turns
    return collect_with(make_env, module, run, **options)


def episodes_finished(batch: TensorDictBase) -> int:
    """Episodes that ended in a collected batch."""
    return int(batch.get(("next", "done")).sum())
