"""Registration records for algorithms, scenarios and HPO methods: what an entry point or a registration hook returns.

A spec is cheap data: names, capability flags and ``"module:attr"`` strings that are imported only when a case
needs them (PettingZoo's registry does the same). Importing this module imports nothing heavy, so listing or
selecting cases never pays for torch.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import re
from collections.abc import Mapping, Sequence
from typing import Any

ALGORITHM_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
SCENARIO_ID = re.compile(r"^[a-z][a-z0-9_]*(?:-[a-z0-9_]+)*-v[0-9]+$")
HPO_METHOD_NAME = ALGORITHM_NAME
TEAM_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
ACTION_SPACES = ("discrete", "continuous")
"""The kinds of action a scenario declares (``ScenarioSpec.action_space``) and an algorithm acts in
(``AlgorithmSpec.action_spaces``): ``discrete`` (every agent's space a Gymnasium ``Discrete``) or ``continuous``
(a bounded ``Box``)."""


@dataclasses.dataclass(frozen=True)
class AlgorithmSpec:
    """An algorithm as the suite sees it, before anything heavy is imported."""

    name: str
    """Lower-case identifier used in case ids and ``--marl-algorithms`` (for example ``ppo``)."""
    factory: str
    """``"module:attr"`` of a callable ``(scenario, hyperparameters, seed) -> Algorithm``; see ``pytest_marl.api``."""
    description: str = ""
    """One line shown by ``pytest --marl-list``."""
    learns: bool = True
    """False for reference policies (``random``, ``sweep``): no training and no HPO axis in the case ids."""
    asynchronous: bool = False
    """True when training runs several actors or learners concurrently (A3C, APPO, IMPALA, Ape-X)."""
    on_policy: bool | None = None
    """True for a learner that trains only on experience of its current policy (PPO, A2C), False for one that learns
    from a replay of older experience (DQN, SAC); None for a reference policy."""
    deterministic: bool = True
    """Whether the same seed gives the same result on CPU. An asynchronous learner whose result depends on how its
    processes interleave declares False (and says why in its docstring); ``--marl-list`` and the case log show it."""
    repeatable_with: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """For a learner that declares ``deterministic=False``: the hyperparameters under which its runs do repeat under
    a seed after all (``dqn``: ``{"actor_processes": 0}``; ``impala`` and ``appo``: ``{"actor_schedule": "in_turns"}``;
    ``a3c``: ``{"worker_schedule": "in_turns"}``). A case whose budget sets them is judged as a repeatable learner's
    (``repeats_with``); empty: no such setting."""
    requires: tuple[str, ...] = ()
    """Scenario tags the algorithm needs (``("sar",)`` for a scripted SAR policy); other pairs are skipped."""
    action_spaces: tuple[str, ...] = ("discrete",)
    """The kinds of action space it acts in (``ACTION_SPACES``): ``("discrete",)`` unless it says more, so an
    algorithm written before scenarios could declare continuous actions is never handed one. Its cases are not
    generated on a scenario whose ``action_space`` is not among them, and ``--marl-list`` says so."""
    variant_of: str | None = None
    """The registered algorithm this one is a variant of: the same learner with an addition that is not the named
    algorithm (``dqn_vdn``: ``dqn``'s learner with VDN's value decomposition). A variant runs only when
    ``--marl-algorithms`` (or the project's ``[tool.pytest_marl] algorithms``) names it; ``--marl-list`` says so."""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not ALGORITHM_NAME.match(self.name):
            raise ValueError(
                f"algorithm name {self.name!r} is not valid: use lower-case letters, digits and underscores, "
                "starting with a letter (for example 'ppo' or 'my_dqn')"
            )
        if self.variant_of is not None and (
            not isinstance(self.variant_of, str) or not ALGORITHM_NAME.match(self.variant_of)
        ):
            raise ValueError(
                f"algorithm {self.name!r}: variant_of must be the name of the algorithm it varies (for example "
                f"'dqn'), not {self.variant_of!r}"
            )
        _check_reference("factory", self.factory, self.name)
        object.__setattr__(self, "requires", tuple(self.requires))
        if not isinstance(self.repeatable_with, Mapping):
            raise ValueError(
                f"algorithm {self.name!r}: repeatable_with must map hyperparameter names to the values that make its "
                f"runs repeat under a seed (for example {{'actor_processes': 0}}), not {self.repeatable_with!r}"
            )
        object.__setattr__(self, "repeatable_with", dict(self.repeatable_with))
        kinds = (self.action_spaces,) if isinstance(self.action_spaces, str) else tuple(self.action_spaces)
        if not kinds or any(kind not in ACTION_SPACES for kind in kinds):
            raise ValueError(
                f"algorithm {self.name!r}: action_spaces must name one or both of {', '.join(ACTION_SPACES)} "
                f"(got {self.action_spaces!r})"
            )
        object.__setattr__(self, "action_spaces", kinds)

    def load(self) -> Any:
        return resolve(self.factory, what=f"algorithm {self.name!r}")

    def repeats_with(self, hyperparameters: Mapping[str, Any]) -> bool:
        """Whether a run with these hyperparameters (the changes to its defaults) gives the same result for the same
        seed on CPU: always for a ``deterministic`` algorithm, else when they include every ``repeatable_with``
        setting."""
        if self.deterministic:
            return True
        return bool(self.repeatable_with) and all(
            key in hyperparameters and hyperparameters[key] == value for key, value in self.repeatable_with.items()
        )

    def acts_in(self, scenario: ScenarioSpec) -> bool:
        """Whether it acts in the scenario's kind of action space (else its cases there are not generated)."""
        return scenario.action_space in self.action_spaces

    def skip_reason(self, scenario: ScenarioSpec) -> str | None:
        """Why this algorithm cannot run on ``scenario``, or None when it can."""
        missing = [tag for tag in self.requires if tag not in scenario.tags]
        if missing:
            return (
                f"algorithm {self.name!r} requires scenario tags {', '.join(missing)}, "
                f"which {scenario.id!r} does not have (its tags: {', '.join(scenario.tags) or 'none'})"
            )
        return None


@dataclasses.dataclass(frozen=True)
class ScenarioSpec:
    """A scenario as the suite sees it: a versioned id, its env factories, and its default thresholds."""

    id: str
    """Versioned id such as ``sar-v0``: bump the version when behaviour changes, so baselines never go stale."""
    parallel_env: str
    """``"module:attr"`` of a callable ``(**params) -> pettingzoo.ParallelEnv``."""
    batched_env: str | None = None
    """``"module:attr"`` of a callable ``(num_envs, device="cpu", **params) -> torchrl EnvBase`` with agent groups."""
    params: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """Parameter overrides this id stands for (``sar-v0`` is the defaults; a variant id may fix a larger grid)."""
    thresholds: Mapping[str, str] = dataclasses.field(default_factory=dict)
    """Default thresholds of every case on this scenario, metric -> ``">= 0.5"``; cases override them in config."""
    description: str = ""
    """One line shown by ``pytest --marl-list``."""
    tags: tuple[str, ...] = ()
    """Capabilities that algorithms can require (for example ``sar``, ``discrete``). A scenario tagged ``example``
    is left out of the default selection: its cases run only when ``--marl-scenarios`` names it."""
    action_space: str = "discrete"
    """The kind of its agents' actions (``ACTION_SPACES``): ``discrete`` (each a Gymnasium ``Discrete``) or
    ``continuous`` (each a bounded ``Box``; the batched face's action entries are ``(envs, agents, size)`` float32
    within the bounds). Declared here so that cases are chosen without building the env; the batched face checks it
    against the env's spaces. Only algorithms whose ``action_spaces`` include it get cases on it."""
    team_reward: bool = True
    """True when every agent gets the same team reward: an episode's reward counts it once per step, not per agent.
    With ``teams``: every agent of a team gets its team's reward (counted once per step per team)."""
    teams: Mapping[str, Sequence[str]] = dataclasses.field(default_factory=dict)
    """Team name -> the agent groups on it (as the batched face names them: ``adversary``, ``agent``), for a
    general-sum or competitive env: each team's return is reported and gated (``return_<team>``, higher is better).
    Empty: every group is one team, whose return is the episode reward."""
    opponents: Mapping[str, str] = dataclasses.field(default_factory=dict)
    """Team -> the fixed policy that plays it, so that the learner plays the other teams against it: ``"random"``
    (uniform over each agent's actions, seeded with the episode) or ``"module:attr"`` of a callable ``(agent,
    observation, action_space, rng) -> action``. A team played so is reported, never gated, and the learners never
    see it; the episode reward (the HPO objective) is then the return of the teams the learner plays. Only for a
    scenario without ``batched_env`` (the suite's batched face plays the opponents)."""
    replay: str | None = None
    """``"module:attr"`` of a callable ``(scenario, policy, episodes, seed, write, start_ns) -> int`` that plays
    ``episodes`` episodes and writes them step by step as Foxglove messages (``write(topic, message, time_ns,
    schema)``) into the case log; returns the number of steps written. None: no step-by-step replay."""
    strategies: str | None = None
    """``"module:attr"`` of a ``pytest_marl.strategies.ScenarioStrategies``: Hypothesis strategies of valid parameter
    sets (conformance checks) and named variation families (robustness checks). None: only the defaults are checked."""
    metrics: Mapping[str, str] = dataclasses.field(default_factory=dict)
    """The metrics its cases gate, each with which way is better: ``{"mean_episode_reward": "higher",
    "mean_episode_length": "lower", "success_rate": "higher"}`` (sar-v0's). Empty: the episode reward alone, higher
    is better (``pytest_marl.core.metrics.UNDECLARED``); the other metrics are reported, not gated."""
    geometry: str | None = None
    """``"module:attr"`` of a callable ``(params) -> object``: what a scripted policy may read about the scenario
    under these parameters (``sar-v0``: its ``SARParams``, with the action meanings and footprint offsets), through
    ``Scenario.geometry()``. None: the scenario exposes nothing beyond its spaces."""

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not SCENARIO_ID.match(self.id):
            raise ValueError(
                f"scenario id {self.id!r} is not valid: use a lower-case name with a version suffix, "
                "for example 'sar-v0' or 'my-grid-v2'"
            )
        _check_reference("parallel_env", self.parallel_env, self.id)
        if self.action_space not in ACTION_SPACES:
            raise ValueError(
                f"action_space of {self.id!r} must be one of {', '.join(ACTION_SPACES)} (got {self.action_space!r})"
            )
        if self.batched_env is not None:
            _check_reference("batched_env", self.batched_env, self.id)
        for name in ("replay", "strategies", "geometry"):
            if getattr(self, name) is not None:
                _check_reference(name, getattr(self, name), self.id)
        object.__setattr__(self, "tags", tuple(self.tags))
        object.__setattr__(self, "params", dict(self.params))
        object.__setattr__(self, "thresholds", dict(self.thresholds))
        from .core.metrics import check_declaration  # a leaf module: names and directions only

        object.__setattr__(self, "teams", {str(team): tuple(groups) for team, groups in dict(self.teams).items()})
        object.__setattr__(self, "opponents", dict(self.opponents))
        self._check_teams()
        check_declaration(self.id, self.metrics, tuple(self.teams))
        object.__setattr__(self, "metrics", dict(self.metrics))

    def _check_teams(self) -> None:
        for team, groups in self.teams.items():
            if not TEAM_NAME.match(team) or not groups or not all(isinstance(g, str) and g for g in groups):
                raise ValueError(
                    f"teams of {self.id!r} must map team names (lower-case letters, digits, underscores) to the "
                    f"agent groups on them, for example {{'prey': ['agent'], 'predators': ['adversary']}}; got "
                    f"{team!r}: {groups!r}"
                )
        grouped = [g for groups in self.teams.values() for g in groups]
        if len(grouped) != len(set(grouped)):
            raise ValueError(f"teams of {self.id!r} put one agent group on two teams: {self.teams!r}")
        for team, policy in self.opponents.items():
            if team not in self.teams:
                raise ValueError(
                    f"opponents of {self.id!r} names team {team!r}, which its teams do not have "
                    f"(teams: {', '.join(self.teams) or 'none'})"
                )
            if policy != "random":
                _check_reference(f"opponents[{team!r}]", policy, self.id)
        if self.opponents and set(self.opponents) == set(self.teams):
            raise ValueError(f"opponents of {self.id!r} play every team: leave at least one team to the learner")
        if self.opponents and self.batched_env is not None:
            raise ValueError(
                f"opponents of {self.id!r} are played by the suite's batched face over parallel_env, but the "
                "scenario names its own batched_env: drop batched_env, or let that env play its opponents itself"
            )

    @property
    def learning_teams(self) -> tuple[str, ...]:
        """The teams the learner plays: every team that no fixed opponent plays."""
        return tuple(team for team in self.teams if team not in self.opponents)


@dataclasses.dataclass(frozen=True)
class HpoMethodSpec:
    """An HPO method: how an Optuna study of a learning case samples hyperparameters and (optionally) prunes trials.

    Registered like algorithms and scenarios (entry-point group ``pytest_marl.hpo_methods`` or the hook
    ``pytest_marl_register_hpo_methods``); ``random`` and ``basha`` are the built-ins (``pytest_marl.hpo_methods``).
    """

    name: str
    """Lower-case identifier used in case ids and ``--marl-hpo`` (for example ``basha``)."""
    sampler: str
    """``"module:attr"`` of a callable ``(seed: int) -> optuna.samplers.BaseSampler``, or ``(seed: int, trials: int)``
    for one that sizes itself to the study's trial count (BASHA's TPE sizes its random start-up so)."""
    pruner: str | None = None
    """``"module:attr"`` of a callable ``() -> optuna.pruners.BasePruner``; None: trials are never pruned."""
    description: str = ""
    """One line shown by ``pytest --marl-list``."""
    label: str = ""
    """The name of its rows in the paper report ("BASHA PPO"); default: the name capitalised."""
    searches: bool = True
    """False for a method that draws nothing (``defaults``): every trial trains the algorithm's defaults (with the
    budget's changes), so its trials are training runs of one configuration with seeds of their own. A method that
    does not search runs only where a budget (``Budget.hpo_methods``) or ``--marl-hpo`` names it."""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not HPO_METHOD_NAME.match(self.name):
            raise ValueError(
                f"HPO method name {self.name!r} is not valid: use lower-case letters, digits and underscores, "
                "starting with a letter (for example 'basha' or 'cma_es')"
            )
        _check_reference("sampler", self.sampler, self.name)
        if self.pruner is not None:
            _check_reference("pruner", self.pruner, self.name)
        if not self.label:
            object.__setattr__(self, "label", self.name.capitalize())

    def make_sampler(self, seed: int, trials: int | None = None) -> Any:
        """The method's sampler; ``trials`` (the study's trial count) is passed where the callable takes it."""
        import inspect

        factory = resolve(self.sampler, what=f"HPO method {self.name!r}")
        try:
            takes_trials = len(inspect.signature(factory).parameters) >= 2
        except (TypeError, ValueError):  # a builtin or C callable: the documented one-argument form
            takes_trials = False
        return factory(seed, trials) if takes_trials and trials is not None else factory(seed)

    def make_pruner(self) -> Any:
        """The study's pruner; Optuna's ``NopPruner`` when the method does not prune."""
        if self.pruner is None:
            import optuna

            return optuna.pruners.NopPruner()
        return resolve(self.pruner, what=f"HPO method {self.name!r}")()


def _check_reference(field: str, value: Any, owner: str) -> None:
    if not isinstance(value, str) or value.count(":") != 1 or not all(value.split(":")):
        raise ValueError(f"{field} of {owner!r} must be a 'package.module:attribute' string (got {value!r})")


def resolve(reference: str, what: str) -> Any:
    """Import ``"module:attr.attr"``; an ImportError names the thing and the distribution to install."""
    module_name, _, attr_path = reference.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        top = module_name.split(".")[0]
        missing = getattr(exc, "name", None)
        if missing and missing != top and module_name.startswith(missing) and _importable(top):
            # the package is there; a module of its own is not (a packaging slip, or a renamed module)
            raise ImportError(
                f"{what} needs module {module_name!r}, but the installed package {top!r} has no module {missing!r} "
                f"({exc}); the package's entry point names a module it does not ship"
            ) from exc
        raise ImportError(
            f"{what} needs module {module_name!r}, which failed to import ({exc}); is the package that provides "
            f"it installed (pip install {top.replace('_', '-')})?"
        ) from exc
    for part in attr_path.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ImportError(
                f"{what} points at {reference!r}, but {module_name!r} has no attribute {attr_path!r}"
            ) from None
    return obj


def _importable(module_name: str) -> bool:
    try:
        return importlib.util.find_spec(module_name) is not None
    except (ImportError, ValueError):
        return False
