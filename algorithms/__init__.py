"""Built-in algorithms of pytest-marl, installed as the package ``pytest_marl_algorithms``.

The specs below are what the ``pytest_marl.algorithms`` entry points in ``pyproject.toml`` register, exactly as a
third party would register its own. They name each implementation as a ``"module:attr"`` string, so listing and
selecting cases imports no torch. One file per algorithm, readable top to bottom; a variant (``variant_of``: the
same learner with an addition that is not the named algorithm) is a subclass in a file of its own, and runs only
when named.
"""

from __future__ import annotations

from pytest_marl.spec import AlgorithmSpec

RANDOM = AlgorithmSpec(
    name="random",
    factory="pytest_marl_algorithms.random_policy:RandomAlgorithm",
    description="uniformly random actions for every agent (reference: the floor every learner must beat)",
    learns=False,
    action_spaces=("discrete", "continuous"),
)

SWEEP = AlgorithmSpec(
    name="sweep",
    factory="pytest_marl_algorithms.sweep:SweepAlgorithm",
    description="scripted search: UAV_LR sweeps lanes, UAV_HR searches and goes to UAV_LR's cue (reference)",
    learns=False,
    requires=("sar",),
)

PPO = AlgorithmSpec(
    name="ppo",
    factory="pytest_marl_algorithms.ppo:PPO",
    description="Proximal Policy Optimisation, one actor-critic per agent group (torchrl ClipPPOLoss + GAE)",
    on_policy=True,
    action_spaces=("discrete", "continuous"),
)

PPO_SEARCH = AlgorithmSpec(
    name="ppo_search",
    factory="pytest_marl_algorithms.ppo_search:SearchPPO",
    description=(
        "ppo with the team's search memory: uncleared cells and the screener's cues, kept from the observations "
        "(not the paper's; the strong reference on search-and-rescue scenarios; elsewhere ppo at its step size)"
    ),
    on_policy=True,
    action_spaces=("discrete", "continuous"),
    variant_of="ppo",
)

DQN = AlgorithmSpec(
    name="dqn",
    factory="pytest_marl_algorithms.dqn:DQN",
    description=(
        "DQN with Ape-X: actor processes with their own epsilons feeding one prioritized replay, one learner "
        "(torchrl DQNLoss); not repeatable under a seed (actor_processes = 0: one process, exact replay)"
    ),
    on_policy=False,
    asynchronous=True,
    deterministic=False,
    repeatable_with={"actor_processes": 0},
)

DQN_VDN = AlgorithmSpec(
    name="dqn_vdn",
    factory="pytest_marl_algorithms.dqn_mixing:VDN",
    description="VDN on dqn's learner: one TD loss on the team's Q-value, the sum of the agents' (torchrl QMixerLoss)",
    on_policy=False,
    asynchronous=True,
    deterministic=False,
    repeatable_with={"actor_processes": 0},
    variant_of="dqn",
)

DQN_QMIX = AlgorithmSpec(
    name="dqn_qmix",
    factory="pytest_marl_algorithms.dqn_mixing:QMIX",
    description="QMIX on dqn's learner: the agents' Q-values mixed by a monotonic network (torchrl QMixerLoss)",
    on_policy=False,
    asynchronous=True,
    deterministic=False,
    repeatable_with={"actor_processes": 0},
    variant_of="dqn",
)

DQN_RECURRENT = AlgorithmSpec(
    name="dqn_recurrent",
    factory="pytest_marl_algorithms.dqn_recurrent:RecurrentDQN",
    description="dqn with memory: a GRU before each Q-head, sequences replayed from their stored state (R2D2-style)",
    on_policy=False,
    variant_of="dqn",
)

PG = AlgorithmSpec(
    name="pg",
    factory="pytest_marl_algorithms.pg:PG",
    description="vanilla policy gradient: REINFORCE with a learned state-value baseline (torchrl ReinforceLoss, TD(1))",
    on_policy=True,
    action_spaces=("discrete", "continuous"),
)

A2C = AlgorithmSpec(
    name="a2c",
    factory="pytest_marl_algorithms.a2c:A2C",
    description="synchronous advantage actor-critic, one gradient step per batch (torchrl A2CLoss + GAE)",
    on_policy=True,
    action_spaces=("discrete", "continuous"),
)

A3C = AlgorithmSpec(
    name="a3c",
    factory="pytest_marl_algorithms.a3c:A3C",
    description="asynchronous advantage actor-critic: Hogwild workers in their own processes (torchrl A2CLoss + GAE)",
    on_policy=True,
    asynchronous=True,
    deterministic=False,
    repeatable_with={"worker_schedule": "in_turns"},
    action_spaces=("discrete", "continuous"),
)

RAINBOW = AlgorithmSpec(
    name="rainbow",
    factory="pytest_marl_algorithms.rainbow:Rainbow",
    description="Rainbow: double, dueling, prioritized, n-step, C51, noisy nets (torchrl DistributionalDQNLoss)",
    on_policy=False,
)

SAC = AlgorithmSpec(
    name="sac",
    factory="pytest_marl_algorithms.sac:SAC",
    description=(
        "soft actor-critic, automatic temperature, one Adam per part: discrete (torchrl DiscreteSACLoss) or, on "
        "continuous actions, the original (twin Q(s, a), a TanhNormal actor; torchrl SACLoss)"
    ),
    on_policy=False,
    action_spaces=("discrete", "continuous"),
)

APPO = AlgorithmSpec(
    name="appo",
    factory="pytest_marl_algorithms.appo:APPO",
    description="asynchronous PPO: actor processes collect while the learner updates, V-trace (torchrl ClipPPOLoss)",
    on_policy=True,
    asynchronous=True,
    deterministic=False,
    repeatable_with={"actor_schedule": "in_turns"},
    action_spaces=("discrete", "continuous"),
)

IMPALA = AlgorithmSpec(
    name="impala",
    factory="pytest_marl_algorithms.impala:IMPALA",
    description="IMPALA: actor processes, one learner, V-trace on the taken actions' log-probs (torchrl A2CLoss)",
    on_policy=True,
    asynchronous=True,
    deterministic=False,
    repeatable_with={"actor_schedule": "in_turns"},
    action_spaces=("discrete", "continuous"),
)
