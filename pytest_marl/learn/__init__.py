"""The building blocks that learning algorithms share: the glue between torchrl's parts and the suite.

Everything here is optional for a third-party algorithm; the built-in learners use it so that each of their files
reads as the algorithm itself and none can get the loop wrong. Losses, value estimators, replay buffers and
collectors come from torchrl. One module per job, each saying in its docstring what it must not know (as torchrl
keeps ``objectives/`` and ``objectives/value/`` apart):

- ``collection``: the training env, the synchronous loop (``collect``), the asynchronous one (``collect_async``,
  with its wall-clock overlap, ``AsyncCollection``) and its repeatable schedule (``collect_in_turns``; ``actor_batches``
  picks by ``ACTOR_SCHEDULES``);
- ``features``: the learner-side observation transforms (``ObservationFeatures``), the scenario facts they need, and
  the team's coverage memory and novelty bonus (``CoverageMemory``, ``with_novelty_bonus``);
- ``networks``: ``mlp``, ``categorical_actor``, ``gaussian_actor``, ``stochastic_actor``, ``value_critic``,
  ``centralised_value_critic`` (MAPPO's), ``q_network``, ``action_value_network``, the dueling ``QNetwork`` and the
  recurrent pieces (``RecurrentMemory``, ``recurrent_categorical_actor``, ``with_recurrent_state``,
  ``replayed_memories``);
- ``returns``: advantages and value targets (``estimate_advantages``), V-trace (``vtrace``, ``vtrace_advantages``,
  ``lagged_advantages``) and n-step returns (``NStepReturns``);
- ``optim``: losses' keys (``group_keys``, ``actor_critic_keys``), ``q_learning_loss``, ``summed_loss``,
  ``update_keys``, ``gradient_step`` and the schedules (``annealing_frames``, ``anneal_learning_rate``);
- ``buffers``: the replay buffers, ``ProportionalPrioritizedSampler``, ``replay_buffer`` and ``td_error_magnitude``;
- ``exploration``: Ape-X's per-actor epsilons (``ApeXExploration``, ``apex_exploration``), ``AnnealedEpsilonGreedy``;
- ``mixing``: value decomposition, VDN and QMIX (``team_q_loss``, ``TeamQValues``);
- ``selection``: ``CheckpointSelection`` (early stopping on held-out episodes), ``averaged_module`` (weight EMA);
- ``search``: the team's search memory (``SearchMap``, ``SearchMemory``): where the target can still be and where
  a screener's cue points, from the observations and the scenario's public geometry;
- ``policy``: ``ModulePolicy``, a torchrl module as a ``pytest_marl.api.Policy``;
- ``config``: ``build_config``, ``LearnerOptions`` (the options a learner's config may inherit);
- ``hogwild``: Hogwild workers' shared Adam (``shared_adam``), their reporting (``SharedCounters``,
  ``ForwardingRun``) and how their updates interleaved (``update_overlap``, ``update_interleaving``).

``pytest_marl.learn`` re-exports every name an algorithm imports, so ``from pytest_marl.learn import collect`` keeps
working whichever module holds it.
"""

from __future__ import annotations

import logging

from ..core.groups import Group, agent_names, groups_of
from .buffers import ProportionalPrioritizedSampler, per_item, replay_buffer, td_error_magnitude
from .collection import (
    ACTOR_SCHEDULES,
    ASYNC_KEYS,
    AsyncCollection,
    actor_batches,
    actor_of,
    check_schedule,
    collect,
    collect_async,
    collect_in_turns,
    training_env,
    with_coverage,
    with_search,
    with_step_count,
)
from .config import LearnerOptions, build_config
from .exploration import EPSILON, AnnealedEpsilonGreedy, ApeXActors, ApeXExploration, apex_epsilons, apex_exploration
from .features import (
    COVERAGE,
    IS_INIT,
    NOVELTY_BINS,
    POSITIONS_TAG,
    STEP_COUNT,
    CoverageMemory,
    ObservationFeatures,
    ObservationLayout,
    coverage_bins_for,
    coverage_cells,
    episode_limit_of,
    episodic_novelty,
    observation_features,
    observation_layout,
    with_novelty_bonus,
)
from .hogwild import ForwardingRun, SharedCounters, shared_adam, update_interleaving, update_overlap
from .mixing import MIXINGS, TEAM, TeamQValues, team_q_loss, team_transitions
from .networks import (
    MEMORY,
    DistributionalQNetwork,
    QNetwork,
    RecurrentMemory,
    action_value_network,
    categorical_actor,
    centralised_value_critic,
    dueling_q_actor,
    featurised_in_keys,
    gaussian_actor,
    mlp,
    q_network,
    recurrent_categorical_actor,
    recurrent_in_keys,
    recurrent_memory,
    recurrent_state_key,
    replayed_memories,
    stochastic_actor,
    value_critic,
    with_recurrent_state,
)
from .optim import (
    ACTOR_CRITIC_TERMS,
    LOSS_FUNCTIONS,
    actor_critic_keys,
    anneal_learning_rate,
    annealing_frames,
    gradient_step,
    group_keys,
    q_learning_loss,
    summed_loss,
    update_keys,
)
from .policy import ModulePolicy
from .returns import (
    NStepReturns,
    estimate_advantages,
    expand_done_keys,
    lagged_advantages,
    n_step_returns,
    vtrace,
    vtrace_advantages,
)
from .search import PARTS as SEARCH_PARTS
from .search import SEARCH, SEARCH_MAP, SearchMap, SearchMemory, search_map_for
from .selection import CheckpointOptions, CheckpointSelection, averaged_module

__all__ = [
    "ACTOR_CRITIC_TERMS",
    "ACTOR_SCHEDULES",
    "ASYNC_KEYS",
    "COVERAGE",
    "EPSILON",
    "IS_INIT",
    "LOSS_FUNCTIONS",
    "MEMORY",
    "MIXINGS",
    "NOVELTY_BINS",
    "POSITIONS_TAG",
    "SEARCH",
    "SEARCH_MAP",
    "SEARCH_PARTS",
    "STEP_COUNT",
    "TEAM",
    "AnnealedEpsilonGreedy",
    "ApeXActors",
    "ApeXExploration",
    "AsyncCollection",
    "CheckpointOptions",
    "CheckpointSelection",
    "CoverageMemory",
    "DistributionalQNetwork",
    "ForwardingRun",
    "Group",
    "LearnerOptions",
    "ModulePolicy",
    "NStepReturns",
    "ObservationFeatures",
    "ObservationLayout",
    "ProportionalPrioritizedSampler",
    "QNetwork",
    "RecurrentMemory",
    "SearchMap",
    "SearchMemory",
    "SharedCounters",
    "TeamQValues",
    "action_value_network",
    "actor_batches",
    "actor_critic_keys",
    "actor_of",
    "agent_names",
    "anneal_learning_rate",
    "annealing_frames",
    "apex_epsilons",
    "apex_exploration",
    "averaged_module",
    "build_config",
    "categorical_actor",
    "centralised_value_critic",
    "check_schedule",
    "collect",
    "collect_async",
    "collect_in_turns",
    "coverage_bins_for",
    "coverage_cells",
    "dueling_q_actor",
    "episode_limit_of",
    "episodic_novelty",
    "estimate_advantages",
    "expand_done_keys",
    "featurised_in_keys",
    "gaussian_actor",
    "gradient_step",
    "group_keys",
    "groups_of",
    "lagged_advantages",
    "mlp",
    "n_step_returns",
    "observation_features",
    "observation_layout",
    "per_item",
    "q_learning_loss",
    "q_network",
    "recurrent_categorical_actor",
    "recurrent_in_keys",
    "recurrent_memory",
    "recurrent_state_key",
    "replay_buffer",
    "replayed_memories",
    "search_map_for",
    "shared_adam",
    "stochastic_actor",
    "summed_loss",
    "td_error_magnitude",
    "team_q_loss",
    "team_transitions",
    "training_env",
    "update_interleaving",
    "update_keys",
    "update_overlap",
    "value_critic",
    "vtrace",
    "vtrace_advantages",
    "with_coverage",
    "with_novelty_bonus",
    "with_recurrent_state",
    "with_search",
    "with_step_count",
]

# torchrl logs an INFO line per replay storage it initialises: noise in a suite that builds hundreds of them.
logging.getLogger("torchrl").setLevel(logging.WARNING)
