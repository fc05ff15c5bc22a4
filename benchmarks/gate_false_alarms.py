"""How often does the regression gate fire on an unchanged algorithm re-run with another seed, and how often does it
catch a sabotaged one? Prints the false-alarm rate and the detection rate. One subcommand per experiment:

    python benchmarks/gate_false_alarms.py references            # reference policies: 500 seed pairs, 200 episodes
    python benchmarks/gate_false_alarms.py learners 8            # 8 smoke runs of each learner case (minutes)
    python benchmarks/gate_false_alarms.py learners 6 --cases ppo-random,dqn-basha   # some of them
    python benchmarks/gate_false_alarms.py sabotage 6 --cases ppo-random   # sabotaged learners (~2 h)
    python benchmarks/gate_false_alarms.py ci 15 --sabotaged 8 --json ci.json   # the ci gate (~1 h)
    python benchmarks/gate_false_alarms.py replay-ci docs/explanation/ci-sabotage-runs.json   # its table again

Every run is built exactly as the suite builds its case (case seed from ``--marl-seed`` and the case id, evaluation
seed from the case seed), with base seeds 0, 1, 2, ... standing in for ``--marl-seed``. For a pair (baseline run,
current run) the gate compares the three gated metrics as ``pytest_marl.evidence.gate.check_case`` does
(``gate.compare_samples``, on the suite's sample unit: episodes for reference policies, HPO trials for learners);
the pair is a false alarm when any metric "regressed". For learners it also prints, from the same runs, what the
gate before issue 12 said (a Welch test over the trial means alone, blind to the evaluation episodes every trial of
a study shares), so the two rates come from one run. The sabotaged reference is ``sweep`` whose verifier (UAV_HR)
takes a uniformly random move half of the time, a realistic bug (a broken heuristic branch).

``sabotage RUNS`` measures the gate on a learner where it has something to lose: on a 6x6 grid (episodes of 20
steps), a budget of one trial (the learner's configuration: its defaults under ``SMALL_GRID_HYPERPARAMETERS``,
with which it beats random there) re-trained on ``--retrain-seeds`` seeds (default 5), RUNS clean runs and RUNS
sabotaged runs of each of ``--kinds``: ``lr``, the learner trains at 1/100 of its learning rate (a units bug);
``actions``, it trains as before but 30% of the actions of every policy it hands out (checkpoints, trial scores, the
final evaluation) are uniformly random, a bug in action selection. The gate compares what the suite compares:
the trials and the re-trained best's seeds (``gate.compare_case``). It prints the false alarms among (clean,
clean) pairs and the detections among (clean baseline, sabotaged current) pairs of different base seeds.

``ci RUNS`` measures the gate CI runs: the ``ci`` budget's case of every learner (``--learners`` for some),
built as the suite builds it (the 5x5 variation, the budget's changes to the defaults, its steps), as training runs
of the configuration: RUNS clean ones and ``--sabotaged`` of each of three planted bugs, each evaluated on its own
seeded episodes with the random policy on the same episodes. The bugs: ``lr``, it trains at 1/100 of its learning
rate (slows learning); ``detached``, the policy it hands out is an untrained copy of its network, so the evaluated
actions do not come from what was learnt; ``reward``, it trains on the reward with its sign flipped (a corrupt
learning signal; its evaluation scores the true reward). From the runs it draws, 2,000 times, k = ``retrain_seeds``
clean runs as the baseline against k other clean runs (a false alarm when the case would fail: a regression of its
re-trained seeds, or a threshold missed) and against k sabotaged runs of each kind (caught when it would fail), and
prints the table of learner x bug. ``replay-ci FILE [FILE ...]`` prints it again from the runs' JSON files.

A planted bug is a wrapper factory (``small_grid``, ``broken``: a ``Planted`` per learner and bug, handed to
the suite's ``run_case`` and ``train_once`` as any learner's factory is); nothing is set on a class at run time.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import statistics
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

warnings.simplefilter("ignore")

import torch  # noqa: E402

from pytest_marl import gate  # noqa: E402
from pytest_marl.api import Scenario  # noqa: E402
from pytest_marl.core.budgets import BUDGETS  # noqa: E402
from pytest_marl.core.case import Case, case_id, stable_seed  # noqa: E402
from pytest_marl.core.registry import default_registry  # noqa: E402
from pytest_marl.evaluation import evaluate  # noqa: E402
from pytest_marl.evidence.baselines import case_samples, episode_samples  # noqa: E402
from pytest_marl.spec import AlgorithmSpec  # noqa: E402


class HalfRandomVerifier:
    """Wraps a policy: each UAV_HR move is replaced by a uniformly random one with probability 1/2."""

    def __init__(self, policy, seed: int) -> None:
        self.policy = policy
        self.generator = torch.Generator().manual_seed(seed)

    def reset(self, num_envs: int) -> None:
        self.policy.reset(num_envs)

    def act(self, observations):
        actions = dict(self.policy.act(observations))
        hr = actions["hr"]
        noise = torch.randint(0, 4, hr.shape, generator=self.generator)
        flip = torch.rand(hr.shape, generator=self.generator) < 0.5
        actions["hr"] = torch.where(flip, noise, hr)
        return actions


def regressed(baseline: dict, current: dict) -> list[str]:
    return [c.metric for c in gate.compare_samples(baseline, current) if c.fails]


def regressed_trials_only(baseline: dict, current: dict) -> list[str]:
    """The gate before issue 12: the trial means as if independent (no shared evaluation episodes)."""
    means = ("rewards", "lengths", "successes")
    return regressed({k: baseline[k] for k in means}, {k: current[k] for k in means})


def reference_samples(spec, scenario: Scenario, base_seed: int, episodes: int, sabotage: bool) -> dict:
    seed = stable_seed(base_seed, case_id(scenario.id, spec.name, None))
    policy = spec.load()(scenario, {}, seed).policy()
    if sabotage:
        policy = HalfRandomVerifier(policy, seed)
    result = evaluate(policy, scenario, episodes, stable_seed(seed, "evaluation"))
    return episode_samples(result.rewards, result.lengths, result.successes)


def references(pairs: int, episodes: int) -> None:
    registry = default_registry()
    scenario = Scenario(registry.scenarios["sar-v0"])
    print(f"reference policies on sar-v0, {episodes} episodes per run, {pairs} pairs of seeds (2i, 2i+1):")
    for name in ("random", "sweep"):
        spec = registry.algorithms[name]
        started = time.perf_counter()
        alarms = caught = 0
        for i in range(pairs):
            baseline = reference_samples(spec, scenario, 2 * i, episodes, sabotage=False)
            alarms += bool(regressed(baseline, reference_samples(spec, scenario, 2 * i + 1, episodes, False)))
            if name == "sweep":
                caught += bool(regressed(baseline, reference_samples(spec, scenario, 2 * i + 1, episodes, True)))
        line = f"  {name:<7} false alarms {alarms}/{pairs} = {alarms / pairs:.1%}"
        if name == "sweep":
            line += f"; sabotaged sweep (verifier half random) caught {caught}/{pairs} = {caught / pairs:.1%}"
        print(line + f"  ({time.perf_counter() - started:.0f} s)")


def learners(runs: int, cases: list[tuple[str, str]]) -> None:
    from pytest_marl.run.runner import RunContext, run_case

    registry = default_registry()
    scenario_spec = registry.scenarios["sar-v0"]
    budget = BUDGETS["smoke"]
    print(f"learners at budget smoke ({budget.trials} trials each), {runs} runs per case, base seeds 0..{runs - 1},")
    print(f"every ordered pair of runs compared ({runs * (runs - 1)} comparisons per case, sharing runs):")
    with tempfile.TemporaryDirectory() as tmp:
        for name, hpo in cases:
            spec = registry.algorithms[name]
            cid = case_id(scenario_spec.id, name, hpo)
            started = time.perf_counter()
            samples = []
            for base_seed in range(runs):
                method = registry.hpo_methods[hpo]
                case = Case(
                    scenario=scenario_spec,
                    algorithm=spec,
                    hpo_method=method,
                    budget=budget,
                    eval_episodes=budget.eval_episodes,
                    seed=stable_seed(base_seed, cid),
                    thresholds=(),
                )
                context = RunContext(
                    run_dir=Path(tmp) / f"{cid}-{base_seed}",
                    run_id=f"bench-{base_seed}",
                    storage_url=None,
                    threads=1,
                    replay_episodes=0,
                )
                samples.append(case_samples(case, run_case(case, context, progress=lambda text: None))[1])
            pairs = [(a, b) for a, b in itertools.permutations(range(runs), 2)]
            alarms = sum(bool(regressed(samples[a], samples[b])) for a, b in pairs)
            before = sum(bool(regressed_trials_only(samples[a], samples[b])) for a, b in pairs)
            means = [sum(s["rewards"]) / len(s["rewards"]) for s in samples]
            print(
                f"  {cid:<22} false alarms {alarms}/{len(pairs)} = {alarms / len(pairs):.1%} "
                f"(trial means alone, the gate before issue 12: {before}/{len(pairs)} = {before / len(pairs):.1%}); "
                f"reward over trials per run {min(means):.2f}..{max(means):.2f}  "
                f"({time.perf_counter() - started:.0f} s)"
            )


SMALL = {"grid_width": 6, "grid_height": 6, "episode_length": 20}
"""The grid of the sabotage measurement: small enough that the learner's configuration learns within ``DETECT``."""
SMALL_GRID_HYPERPARAMETERS = {"ppo": {"num_envs": 32}}
"""Under every trial's hyperparameters on the small grid (the defaults are sized for 1.5M steps on 20x20): the
contract tests' settings (``tests/algorithms/test_contract.py``), with which the learner beats random there."""
SABOTAGE_RATE = 0.3
"""The share of a sabotaged learner's actions replaced by uniformly random ones (``sabotage --kinds actions``)."""
LR_FACTOR = 0.01
"""A sabotaged learner's learning rate, as a fraction of the configured one (``sabotage --kinds lr``)."""


def detect_budget(retrain_seeds: int) -> Any:
    from pytest_marl.core.budgets import Budget

    return Budget(
        "detect",
        "the learner's configuration re-trained on several seeds, on the 6x6 grid",
        trials=1,
        steps_per_trial=80_000,
        episodes_per_trial=None,
        trial_eval_episodes=50,
        checkpoint_eval_episodes=20,
        eval_episodes=200,
        retrain_seeds=retrain_seeds,
        gate_learners=True,
        first_trial_defaults=True,
    )


class RandomActions:
    """Wraps a policy: every action is replaced by a uniformly random one with probability ``rate``."""

    def __init__(self, policy: Any, n_actions: dict[str, int], rate: float, seed: int) -> None:
        self.policy, self.n_actions, self.rate = policy, n_actions, rate
        self.generator = torch.Generator().manual_seed(seed)

    def reset(self, num_envs: int) -> None:
        self.policy.reset(num_envs)

    def act(self, observations):
        actions = dict(self.policy.act(observations))
        for group, action in actions.items():
            noise = torch.randint(0, self.n_actions[group], action.shape, generator=self.generator)
            actions[group] = torch.where(torch.rand(action.shape, generator=self.generator) < self.rate, noise, action)
        return actions


class SmallGrid:
    """One run of ``learner`` on the small grid: ``SMALL_GRID_HYPERPARAMETERS`` under each trial's own; with ``kind``,
    a bug: ``"actions"``, the policies it hands out (checkpoints, trial scores, the final evaluation) take
    ``SABOTAGE_RATE`` of their actions at random; ``"lr"``, it trains at ``LR_FACTOR`` of its learning rate. Built by
    ``small_grid`` (a factory per learner and bug): nothing is set on a class at run time."""

    def __init__(self, learner: Any, name: str, kind: str | None, scenario: Scenario, hyperparameters: dict, seed: int):
        hyperparameters = {**SMALL_GRID_HYPERPARAMETERS.get(name, {}), **hyperparameters}
        self.inner = learner(scenario, hyperparameters, seed)
        if kind == "lr":
            rate = self.inner.config.learning_rate * LR_FACTOR
            self.inner = learner(scenario, {**hyperparameters, "learning_rate": rate}, seed)
        if kind == "actions":
            n_actions = {g.name: g.n_actions for g in self.inner.groups}
            clean = self.inner.policy
            # the learner's own loop reports checkpoints with self.policy(): so the bug is planted on this run's
            # learner object (the one instance built here), where the learner's loop reads it
            self.inner.policy = lambda: RandomActions(clean(), n_actions, SABOTAGE_RATE, seed)

    def train(self, run: Any) -> None:
        self.inner.train(run)

    def policy(self) -> Any:
        return self.inner.policy()


@dataclasses.dataclass(frozen=True)
class Planted:
    """A learner factory, ``(scenario, hyperparameters, seed) -> algorithm``, that builds ``wrapper(learner, *args,
    scenario, hyperparameters, seed)``: ``learner`` with a bug planted (or none), which the gate is not told. Its
    ``suggest`` is the learner's, so an HPO study draws what the learner's would."""

    wrapper: Any
    learner: Any
    args: tuple = ()

    def __call__(self, scenario: Scenario, hyperparameters: dict, seed: int) -> Any:
        return self.wrapper(self.learner, *self.args, scenario, hyperparameters, seed)

    def suggest(self, trial: Any) -> dict:
        return self.learner.suggest(trial)


def dataclass_fields(spec: Any) -> dict[str, Any]:
    """The fields of a dataclass instance, one level deep (``dataclasses.asdict`` would copy nested values)."""
    return {field.name: getattr(spec, field.name) for field in dataclasses.fields(spec)}


def small_grid(learner: Any, name: str, kind: str | None) -> Planted:
    """The factory of ``learner``'s runs on the small grid with the bug ``kind`` of ``BUGS`` (None: clean)."""
    return Planted(SmallGrid, learner, (name, kind))


@dataclasses.dataclass(frozen=True)
class PlantedSpec(AlgorithmSpec):
    """An algorithm spec whose factory is an object (a ``Planted``), not a ``"module:attr"`` string: what the
    sabotage runs hand ``run_case`` so that the suite builds every case of theirs as it builds its own."""

    planted: Any = None

    def load(self) -> Any:
        return self.planted


SEED_COUNTS = (3, 5, 8, 10)
"""Re-training seeds per side for which ``by_seed_count`` estimates the gate's rates."""
BUGS = {"actions": f"{SABOTAGE_RATE:.0%} of its actions random", "lr": f"its learning rate x {LR_FACTOR:g}"}


def gate_finds(base: dict, cur: dict) -> list[str]:
    """What the suite's gate fails a (baseline, current) pair of learner runs for (each ``{"samples", "final"}``): its
    trials and its re-trained best's seeds, as ``gate.check_case`` compares them."""
    comparisons = gate.compare_case(
        base["samples"], cur["samples"], baseline_final=base["final"], current_final=cur["final"], unit="trial"
    )
    return [f"{c.family} {c.metric}" for c in comparisons if c.fails]


def by_seed_count(runs_of: dict[str, list[dict]], draws: int = 2000) -> None:
    """The gate's rates against the number of re-training seeds per side, from the training runs already made: every
    re-training seed of every run is one training run of the configuration with a seed of its own, so a run with k
    seeds is k of them. For each k, ``draws`` times: k clean runs as the baseline against k other clean runs (a
    false alarm if the gate fails it) and against k sabotaged runs of each kind (caught if it fails it), compared as
    the gate compares a re-trained best (``gate.compare_case``; with one trial per run only this family is tested)."""
    import random

    pools = {
        kind: [
            {key: [values[i]] for key, values in run["final"].items()}
            for run in runs
            for i in range(len(run["final"]["lengths"]))
        ]
        for kind, runs in runs_of.items()
    }

    def fails(base: list[dict], cur: list[dict]) -> bool:
        joined = [{key: [v for s in side for v in s[key]] for key in side[0]} for side in (base, cur)]
        return bool(gate_finds({"samples": {}, "final": joined[0]}, {"samples": {}, "final": joined[1]}))

    rng = random.Random(0)
    clean = pools["clean"]
    print(f"    by re-training seeds per side ({len(clean)} clean training runs pooled, {draws} draws each):")
    for k in SEED_COUNTS:
        if 2 * k > len(clean):
            break
        alarms = 0
        hits = dict.fromkeys(pools, 0)
        for _ in range(draws):
            drawn = rng.sample(clean, 2 * k)
            alarms += fails(drawn[:k], drawn[k:])
            for kind in pools:
                if kind != "clean" and len(pools[kind]) >= k:
                    hits[kind] += fails(drawn[:k], rng.sample(pools[kind], k))
        parts = [f"false alarms {alarms / draws:.1%}"]
        parts += [
            f"caught ({BUGS[kind]}) {hits[kind] / draws:.1%}" if len(pools[kind]) >= k else f"({kind}: too few runs)"
            for kind in pools
            if kind != "clean"
        ]
        print(f"      {k:>2} seeds: " + "; ".join(parts), flush=True)


def sabotage(
    runs: int, cases: list[tuple[str, str]], kinds: list[str], retrain_seeds: int, json_path: str | None = None
) -> None:
    from pytest_marl.run.runner import RunContext, run_case

    registry = default_registry()
    scenario_spec = dataclasses.replace(registry.scenarios["sar-v0"], params={**SMALL})
    budget = detect_budget(retrain_seeds)
    bugs = BUGS
    print(
        f"sabotaged learners on sar-v0 at {SMALL}, budget {budget.trials} trial (the configuration) x "
        f"{budget.training()}, its best re-trained on {budget.retrain_seeds} seeds; {runs} clean runs and {runs} "
        f"sabotaged runs of each kind ({'; '.join(bugs[k] for k in kinds)}), base seeds 0..{runs - 1}:"
    )

    with tempfile.TemporaryDirectory() as tmp:
        for name, hpo in cases:
            spec = registry.algorithms[name]
            cid = case_id(scenario_spec.id, name, hpo)
            started = time.perf_counter()
            runs_of: dict[str, list[dict]] = {}
            pairs = list(itertools.permutations(range(runs), 2))
            for kind in ("clean", *kinds):
                planted = small_grid(spec.load(), name, None if kind == "clean" else kind)
                configured = PlantedSpec(**dataclass_fields(spec), planted=planted)
                runs_of[kind] = []
                for base_seed in range(runs):
                    method = registry.hpo_methods[hpo]
                    seed = stable_seed(base_seed, cid)  # the same seeds for every kind: only the bug differs
                    case = Case(
                        scenario=scenario_spec,
                        algorithm=configured,
                        hpo_method=method,
                        budget=budget,
                        eval_episodes=budget.eval_episodes,
                        seed=seed,
                        thresholds=(),
                    )
                    folder = Path(tmp) / f"{cid}-{kind}-{base_seed}"
                    context = RunContext(
                        run_dir=folder,
                        run_id=f"bench-{kind}-{base_seed}",
                        storage_url=None,
                        threads=1,
                        replay_episodes=0,
                    )
                    outcome = run_case(case, context, progress=lambda text: None)
                    runs_of[kind].append({"samples": case_samples(case, outcome)[1], "final": outcome.final})
                clean, lengths = runs_of["clean"], [m for run in runs_of[kind] for m in run["final"]["lengths"]]
                spread = (
                    f"re-trained lengths {min(lengths):.2f}..{max(lengths):.2f} (mean {statistics.fmean(lengths):.2f})"
                )
                if kind == "clean":
                    alarms = sum(bool(gate_finds(clean[a], clean[b])) for a, b in pairs)
                    line = f"  {cid:<22} false alarms {alarms}/{len(pairs)} = {alarms / len(pairs):.1%}; clean {spread}"
                else:
                    # a sabotaged run is never compared with the clean run of its own seed: the baseline is another's
                    caught = sum(bool(gate_finds(clean[a], runs_of[kind][b])) for a, b in pairs)
                    rate = f"{caught}/{len(pairs)} = {caught / len(pairs):.1%}"
                    line = f"    sabotaged ({bugs[kind]}): caught {rate}; {spread}"
                print(f"{line}  ({time.perf_counter() - started:.0f} s)", flush=True)
                if json_path:
                    Path(json_path).write_text(json.dumps({"case": cid, "runs": runs_of}, indent=1))
            by_seed_count(runs_of)


CI_BUGS = {
    "lr": "learning rate / 100",
    "detached": "evaluated actions from an untrained copy",
    "reward": "training reward sign flipped",
    "lr0.3": "learning rate x 0.3",
}
"""The planted bugs of ``ci``: one that slows learning, one that cuts the policy off from what was learnt, one that
corrupts the learning signal, and a partial one (a worse default step size: the learner still learns, slower)."""

NOISE_RATES = (0.2, 0.4, 0.7)
"""The partial breakage of our choosing, at several strengths: the trained policy of a clean run, evaluated with
this fraction of its actions replaced by uniformly random ones (a bug in action selection, e.g. an exploration
rate left on at evaluation). One training run gives every strength, on the same episodes as its clean evaluation;
each strength costs the learner a fraction of its lead over random that the power table measures."""


def flipped_batched_env(num_envs: int, device: str = "cpu", **params: Any) -> Any:
    """``sar-v0``'s batched face with every reward negated: the ``reward`` bug's training environment (a module-level
    function, so that actor processes resolve it by name as they resolve any scenario factory)."""
    import torch
    from torchrl.envs import TransformedEnv, UnaryTransform

    from pytest_marl.core.registry import default_registry

    spec = default_registry().scenarios["sar-v0"]
    env = Scenario(spec).make_batched_env(num_envs, device, **params)
    keys = list(env.reward_keys)
    # not RewardScaling(scale=-1): torchrl clamps its scale at 1e-6, which makes every reward ~0 instead (and a
    # learner whose optimiser is scale-invariant, Adam without an entropy term, learns on as before)
    return TransformedEnv(env, UnaryTransform(in_keys=keys, out_keys=keys, fn=torch.neg))


class Broken:
    """One run of ``learner`` with the ``kind`` bug of ``CI_BUGS`` planted (None: clean); built by ``broken`` (a
    factory per learner and bug), the gate is not told."""

    def __init__(self, learner: Any, kind: str | None, scenario: Scenario, hyperparameters: dict, seed: int) -> None:
        hyperparameters = dict(hyperparameters)
        if kind in ("lr", "lr0.3"):
            rate = learner(scenario, hyperparameters, seed).config.learning_rate
            hyperparameters["learning_rate"] = rate / 100 if kind == "lr" else rate * 0.3
        if kind == "reward":
            flipped = dataclasses.replace(scenario.spec, batched_env=f"{Path(__file__).stem}:flipped_batched_env")
            scenario = Scenario(flipped, scenario.params)
        self.inner = learner(scenario, hyperparameters, seed)
        self.untrained = learner(scenario, hyperparameters, seed) if kind == "detached" else None

    def train(self, run: Any) -> None:
        if self.untrained is not None:
            # the policy handed out is the untrained copy, whose actions training cannot change: the run's result
            # is the same without it, at none of its cost
            return
        self.inner.train(run)

    def policy(self) -> Any:
        return (self.untrained or self.inner).policy()


def broken(learner: Any, kind: str | None) -> Planted:
    """The factory of ``learner``'s ci runs with the bug ``kind`` of ``CI_BUGS`` (None: clean)."""
    return Planted(Broken, learner, (kind,))


def ci_runs(
    names: list[str],
    clean: int,
    sabotaged: int,
    json_path: str | None,
    steps: int | None = None,
    changes: dict[str, dict[str, Any]] | None = None,
) -> dict[str, dict[str, list]]:
    """Training runs of each learner's ``ci`` configuration, clean and with each bug: one dict per run with its seed
    means (``rewards``, ``lengths``, ``successes``), the random policy's on the same episodes (``reference``) and
    its wall time."""
    from pytest_marl.core.budgets import BUDGETS
    from pytest_marl.run.training import train_once

    registry = default_registry()
    budget = BUDGETS["ci"]
    if steps is not None:  # a quicker, rougher look: not the budget CI gates
        budget = dataclasses.replace(budget, steps_per_trial=steps)
    spec = budget.scenario(registry.scenarios["sar-v0"])
    scenario = Scenario(spec)
    random_policy = registry.algorithms["random"].load()(scenario, {}, 0).policy()
    out: dict[str, dict[str, list]] = {}
    if json_path and Path(json_path).is_file():  # resume: every run already made is kept
        out = json.loads(Path(json_path).read_text())["runs"]  # (other learners' runs in the file are kept too)
    print(
        f"ci budget: {spec.id} at {budget.scenario_params['sar-v0']}, {budget.training()} per training run, "
        f"{clean} clean runs and {sabotaged} of each bug per learner ({', '.join(CI_BUGS.values())})",
        flush=True,
    )
    for name in names:
        learner = registry.algorithms[name].load()
        cid = case_id(spec.id, name, "defaults")
        hyperparameters = {**budget.hyperparameters.get(name, {}), **(changes or {}).get(name, {})}
        out.setdefault(name, {})
        for kind in ("clean", *CI_BUGS):
            factory = broken(learner, None if kind == "clean" else kind)
            wanted = clean if kind == "clean" else sabotaged
            runs = list(out[name].get(kind, []))  # resume: the runs already made are kept, in seed order
            for index in range(len(runs), wanted):
                seed = stable_seed(index, cid, "retrain")  # the same seeds for every kind: only the bug differs
                started = time.perf_counter()
                trained = train_once(
                    factory,
                    name=name,
                    scenario=scenario,
                    hyperparameters=hyperparameters,
                    seed=seed,
                    **budget.run_limits(),
                    checkpoint_seed=stable_seed(seed, "checkpoint"),
                )
                episodes = stable_seed(seed, "evaluation")
                mine = evaluate(trained.policy, scenario, budget.eval_episodes, episodes).summary()
                theirs = evaluate(random_policy, scenario, budget.eval_episodes, episodes).summary()
                runs.append(
                    {
                        **{m.sample_key: mine[m.name] for m in gate.GATED},
                        "reference": {m.sample_key: theirs[m.name] for m in gate.GATED},
                        "seconds": round(time.perf_counter() - started, 1),
                    }
                )
                if kind == "clean":  # the partial breakage at each strength, on the same episodes
                    runs[-1]["noisy"] = {
                        f"{rate:g}": {
                            m.sample_key: summary[m.name]
                            for m in gate.GATED
                            for summary in [noisy_evaluation(trained.policy, scenario, rate, seed, episodes, budget)]
                        }
                        for rate in NOISE_RATES
                    }
                print(
                    f"  {name} {kind} run {index}: length {mine['mean_episode_length']:.2f} (random "
                    f"{theirs['mean_episode_length']:.2f}), {runs[-1]['seconds']:.0f} s",
                    flush=True,
                )
                out[name][kind] = runs
                if json_path:  # each run as it ends: a crash or Ctrl-C loses the run in progress alone
                    payload = {"budget": dataclasses.asdict(budget), "changes": changes or {}, "runs": out}
                    write_json_atomically(Path(json_path), payload)
            out[name][kind] = runs
    return out


def noisy_evaluation(policy: Any, scenario: Scenario, rate: float, seed: int, episodes: int, budget: Any) -> dict:
    """The summary of ``policy`` with ``rate`` of its actions uniformly random (``RandomActions``), on the seeded
    episodes ``episodes`` of the clean evaluation."""
    from pytest_marl.core.groups import groups_of

    n_actions = {group.name: group.n_actions for group in groups_of(scenario.make_batched_env(1))}
    noisy = RandomActions(policy, n_actions, rate, stable_seed(seed, "noise", rate))
    return evaluate(noisy, scenario, budget.eval_episodes, episodes).summary()


def write_json_atomically(path: Path, payload: Any) -> None:
    from pytest_marl.core.files import write_bytes_atomically

    write_bytes_atomically(path, (json.dumps(payload, indent=1) + "\n").encode())


CI_THRESHOLD_ALPHA = 0.001
"""The built-in learners' ci thresholds are 99.9% prediction bounds (``init`` writes 99% ones): nine of them gate
every CI run, and the asynchronous learners' seeds in the suite ran up to 0.8 steps longer than in this benchmark
(a3c, appo, impala; their actors' pace against the learner's moves with the machine's load)."""


def baseline_runs(name: str, root: Path = Path("baselines")) -> list[dict]:
    """The seeds of ``name``'s recorded ci baseline as clean runs (the suite's own training runs of the same
    configuration, with random on the same episodes), or none where it has no baseline."""
    from pytest_marl.evidence import baselines

    path = root / f"{case_id('sar-v0', name, 'defaults')}@ci.json"
    if not path.is_file():
        return []
    record = baselines.load(path)
    keys = [m.sample_key for m in gate.GATED]
    reference = {m.sample_key: record.summary.get(f"reference_seeds_{m.name}", []) for m in gate.GATED}
    return [
        {
            **{key: record.final[key][i] for key in keys},
            "reference": {key: reference[key][i] for key in keys},
            "seconds": math.nan,
            "source": "baseline",
        }
        for i in range(len(record.final.get("lengths", [])))
    ]


def beats_random(runs: list[dict]) -> float:
    """The one-sided Welch p-value over training runs that these runs are shorter than the random policy's on the same
    episodes (``pytest_marl.core.stats.worse_p_value``, as the ci case's ``reference_p_mean_episode_length``)."""
    from pytest_marl.core.stats import worse_p_value

    return worse_p_value(
        [r["lengths"] for r in runs], [r["reference"]["lengths"] for r in runs], higher_is_better=False
    )


def ci_thresholds(name: str) -> list:
    """The thresholds ``name``'s ``ci`` case on sar-v0 is held to: the budget's and the scenario's, resolved as the
    suite resolves them (``resolve_thresholds``), with no project overrides."""
    from pytest_marl.core.budgets import BUDGETS
    from pytest_marl.core.registry import default_registry
    from pytest_marl.core.thresholds import resolve_thresholds

    budget = BUDGETS["ci"]
    return resolve_thresholds(
        case_id("sar-v0", name, "defaults"),
        scenario_defaults=default_registry().scenarios["sar-v0"].thresholds,
        scenario_id="sar-v0",
        overrides={},
        budget=budget.name,
        budget_thresholds=budget.thresholds,
    )


def ci_rates(runs: dict[str, dict[str, list]], draws: int = 2000, pool: bool = True) -> list[dict[str, Any]]:
    """The gate's false alarms and catches per learner and bug from the training runs (see ``ci``), as the suite
    decides a ``ci`` case: a regression of the re-trained seeds (``gate.compare_case``, this family alone: one trial
    per case) or a threshold of the case missed (the budget's and the scenario's, ``resolve_thresholds``)."""
    import random

    from pytest_marl.core.budgets import BUDGETS
    from pytest_marl.core.thresholds import learning_threshold

    budget = BUDGETS["ci"]
    k = budget.retrain_seeds
    rng = random.Random(0)
    rows = []
    for name, pools in sorted(runs.items()):
        thresholds = ci_thresholds(name)

        def fails(base: list[dict], cur: list[dict], thresholds: list = thresholds) -> bool:
            joined = [{m.sample_key: [r[m.sample_key] for r in side] for m in gate.GATED} for side in (base, cur)]
            if any(
                c.fails
                for c in gate.compare_case({}, {}, baseline_final=joined[0], current_final=joined[1], unit="trial")
            ):
                return True
            summary = {m.name: statistics.fmean(joined[1][m.sample_key]) for m in gate.GATED}
            return any(t.fails(summary) for t in thresholds)

        # the suite's own seeds (its ci baseline) join the benchmark's; not for a probe of another configuration
        clean = pools["clean"] + (baseline_runs(name) if pool else [])
        alarms = 0
        for _ in range(draws if len(clean) >= 2 * k else 0):  # a false alarm needs two disjoint sets of k clean runs
            drawn = rng.sample(clean, 2 * k)
            alarms += fails(drawn[:k], drawn[k:])
        row = {
            "learner": name,
            "thresholds": [str(t) for t in thresholds],
            "clean_runs": len(clean),
            "clean_length": statistics.fmean(r["lengths"] for r in clean),
            "clean_sd": statistics.stdev(r["lengths"] for r in clean),
            "random_length": statistics.fmean(r["reference"]["lengths"] for r in clean),
            "seconds": statistics.fmean(r["seconds"] for r in pools["clean"]),
            "false_alarms": alarms / draws if len(clean) >= 2 * k else math.nan,
            "draws": draws,
            "suggested": learning_threshold(
                [r["lengths"] for r in clean],
                [r["reference"]["lengths"] for r in clean],
                seeds=k,
                alpha=CI_THRESHOLD_ALPHA,
            ),
            # the ci case's own test, beside random on the same episodes: over every clean run, and how often a
            # case of k clean runs drawn from them shows p < 0.01
            "p_all": beats_random(clean),
            "learns": sum(beats_random(rng.sample(clean, k)) < 0.01 for _ in range(draws)) / draws,
        }
        for kind in CI_BUGS:
            broken = pools.get(kind, [])
            if len(broken) < k:
                continue
            caught = sum(fails(rng.sample(clean, k), rng.sample(broken, k)) for _ in range(draws))
            row[kind] = {
                "caught": caught / draws,
                "runs": len(broken),
                "length": statistics.fmean(r["lengths"] for r in broken),
            }
        rows.append(row)
    return rows


POWER_DESIGNS = {
    "5 / 5, min_effect": (5, 5, 0, False),
    "5 / 5": (5, 5, 0, True),
    "15 / 5": (15, 5, 0, True),
    "30 / 5": (30, 5, 0, True),
    "30 / 5+5 sequential": (30, 5, 5, True),
    "30 / 10": (30, 10, 0, True),
    "30 / 15": (30, 15, 0, True),
}
"""The gate designs the power table compares, as (baseline seeds, CI seeds, seeds added when the first are
undecided, floor from the lead), each decided by the suite's gate (``gate.compare_case``: Welch below
``gate.PREDICTION_MIN_SEEDS`` baseline seeds, the prediction test from there; the lead metric at
``gate.LEAD_ALPHA_SHARE`` of alpha): "min_effect" keeps every metric's own minimum effect (1 step: the gate before
``gate.MIN_EFFECT_LEAD``), the others cap it at that share of the baseline's lead over random; "sequential" adds
seeds only when the first 5 are undecided (``gate.sequential_decision``, the suite's first look). Beside them,
``ci_power`` decides each learner as ``ci`` runs it now (``CI_NOW``: its ``seeds``, ``more_seeds`` and
``baseline_seeds``)."""
CI_NOW = "as ci runs it"
SEQUENTIAL = tuple(share * gate.DEFAULT_ALPHA for share in gate.SEQUENTIAL_SHARES)
"""The sequential design's levels, the suite's (``gate.SEQUENTIAL_SHARES`` of alpha): fail at the first look when
p < 0.002 (or a threshold is missed), pass when every p is above ``gate.SEQUENTIAL_FUTILITY``, else train more
seeds and fail when p < 0.008 over all of them; the two looks' levels sum to the gate's 0.01 (Bonferroni over
looks), so its false alarms stay at most 1%."""
LEAD_FRACTIONS = (0.25, 0.5, 1.0)


def interpolated(points: list[tuple[float, float]], at: float, reach: float = 0.15) -> float:
    """Detection at ``at`` of the lead lost, from measured (fraction of lead lost, detection) points: linear between
    the two that bracket it when both lie within ``2 * reach`` of it, else the nearest within ``reach``; nan where
    nothing was measured near it (never a line drawn across a gap)."""
    points = sorted(points)
    for (x0, y0), (x1, y1) in zip(points, points[1:]):
        if x0 <= at <= x1 and at - x0 <= 2 * reach and x1 - at <= 2 * reach:
            return y0 if x1 == x0 else y0 + (y1 - y0) * (at - x0) / (x1 - x0)
    near = [(abs(x - at), y) for x, y in points if abs(x - at) <= reach]
    return min(near)[1] if near else math.nan


def repeats_under_a_seed(name: str) -> bool:
    """Whether the built-in learner ``name`` repeats under a seed as ``ci`` runs it (``Case.repeatable``: it is
    deterministic, or ``ci``'s changes to its defaults set its ``repeatable_with``, as for the asynchronous four): the
    suite then caps its re-trained seeds' minimum effects at a share of its lead (``gate.judge_baseline``)."""
    return default_registry().algorithms[name].repeats_with(BUDGETS["ci"].hyperparameters.get(name, {}))


def ci_power(runs: dict[str, dict[str, list]], draws: int = 1000) -> list[dict[str, Any]]:
    """Per learner and design (``POWER_DESIGNS``): the false alarms (a baseline and a CI run of disjoint clean
    runs) and the detection of every breakage (the planted bugs, and ``NOISE_RATES`` on clean runs that are not in
    the baseline drawn), each with the fraction of the learner's lead over random it costs, deciding a case as the
    suite does (``gate.compare_case`` on the re-trained seeds, which picks its test from the baseline's size, and the
    budget's thresholds). Out of sample: the thresholds were fitted to earlier runs (``CI_THRESHOLDS``), the baseline
    and the CI run never share a run."""
    import random

    rng = random.Random(0)
    keys = [m.sample_key for m in gate.GATED]
    rows = []
    for name, pools in sorted(runs.items()):
        thresholds = ci_thresholds(name)

        def verdict(
            base: list[dict], cur: list[dict], alpha: float, floor: bool, thresholds: list = thresholds
        ) -> tuple[bool, list]:
            """(fails, its comparisons): the suite's decision at ``alpha``; ``floor``: the minimum effects capped at
            a share of the baseline's lead over random (``judge_baseline`` does so for a learner that repeats under
            a seed)."""
            joined = [{key: [r[key] for r in side] for key in keys} for side in (base, cur)]
            reference = {key: [r["reference"][key] for r in base] for key in keys}
            comparisons = gate.compare_case(
                {},
                {},
                baseline_final=joined[0],
                current_final=joined[1],
                unit="trial",
                alpha=alpha,
                final_leads=gate.leads_over_reference(joined[0], reference, gate.GATED) if floor else None,
            )
            summary = {m.name: statistics.fmean(joined[1][m.sample_key]) for m in gate.GATED}
            failed = any(c.fails for c in comparisons) or any(t.fails(summary) for t in thresholds)
            return failed, comparisons

        def fails(base: list[dict], cur: list[dict], more: list[dict] | None, floor: bool) -> tuple[bool, int]:
            """(fails, CI seeds used); ``more``: the sequential design's further seeds, trained only when the first
            look (``gate.sequential_decision``, after a threshold missed fails at once) is undecided."""
            if more is None:
                return verdict(base, cur, gate.DEFAULT_ALPHA, floor)[0], len(cur)
            first, second = SEQUENTIAL
            failed, comparisons = verdict(base, cur, first, floor)
            if failed or gate.sequential_decision(comparisons, first) != gate.MORE:
                return failed, len(cur)
            return verdict(base, cur + more, second, floor)[0], len(cur) + len(more)

        clean = pools["clean"] + baseline_runs(name)
        mean = statistics.fmean(r["lengths"] for r in clean)
        lead = statistics.fmean(r["reference"]["lengths"] for r in clean) - mean
        broken = {CI_BUGS[kind]: [(None, r) for r in pools.get(kind, [])] for kind in CI_BUGS}
        for rate in NOISE_RATES:
            broken[f"{rate:.0%} of actions random"] = [
                (index, {**run["noisy"][f"{rate:g}"], "reference": run["reference"]})
                for index, run in enumerate(clean)
                if "noisy" in run
            ]
        row: dict[str, Any] = {
            "learner": name,
            "clean_runs": len(clean),
            "clean_length": mean,
            "clean_sd": statistics.stdev(r["lengths"] for r in clean),
            "lead": lead,
            "seconds": statistics.fmean(r["seconds"] for r in pools["clean"]),
            "breakages": {},
            "designs": {},
        }
        for label, sabotaged in broken.items():
            if sabotaged:
                lost = (statistics.fmean(r["lengths"] for _, r in sabotaged) - mean) / lead
                row["breakages"][label] = {"runs": len(sabotaged), "lead_lost": lost}
        budget = BUDGETS["ci"]
        designs = {
            **POWER_DESIGNS,
            CI_NOW: (
                budget.seeds(name, recording=True),
                budget.seeds(name),
                budget.more_seeds(name),
                repeats_under_a_seed(name),
            ),
        }
        for design, (m, n, extra, floor) in designs.items():
            if len(clean) < m + n + extra:
                continue
            cell: dict[str, Any] = {"baseline_seeds": m, "ci_seeds": f"{n}+{extra}" if extra else str(n)}
            alarms, used_seeds = 0, 0
            for _ in range(draws):
                drawn = rng.sample(clean, m + n + extra)
                failed, seeds = fails(drawn[:m], drawn[m : m + n], drawn[m + n :] if extra else None, floor)
                alarms += failed
                used_seeds += seeds
            cell["false_alarms"] = alarms / draws
            cell["mean_ci_seeds"] = used_seeds / draws
            for label, sabotaged in broken.items():
                if len(sabotaged) <= n:
                    continue  # no runs to spare: every draw would be the same set, one experiment and not a rate
                # a complete breakage has 6 runs: a sequential design's draw takes 5 of them, and where its first
                # look asks for more (rare: such a breakage fails at once), its second look has those 5 alone
                short = len(sabotaged) <= n + extra
                if short and label not in CI_BUGS.values():
                    continue
                caught = 0
                for _ in range(draws):
                    cur = rng.sample(sabotaged, n if short else n + extra)
                    used = {index for index, _ in cur if index is not None}
                    rest = [run for index, run in enumerate(clean) if index not in used]
                    if len(rest) < m:
                        break
                    now = [r for _, r in cur]
                    more = None if not extra else now[n:]
                    caught += fails(rng.sample(rest, m), now[:n], more, floor)[0]
                cell[label] = caught / draws
            points = [(row["breakages"][label]["lead_lost"], cell[label]) for label in broken if label in cell]
            cell["at"] = {f"{f:.0%}": interpolated(points, f) for f in LEAD_FRACTIONS}
            row["designs"][design] = cell
        rows.append(row)
    return rows


def print_power_summary(rows: list[dict[str, Any]]) -> None:
    """Per learner, the gate as ``ci`` runs it (``CI_NOW``) beside the first design (the 1-step floor at 5 / 5):
    detection at 25%, 50% and 100% of the lead lost, false alarms, seeds, and whether it clears the bar (90% of half
    the lead at <= 1% false alarms)."""
    first = next(iter(POWER_DESIGNS))
    print(f"\nthe ci gate as it runs now, beside {first!r}: detection of a quarter, half and all of the lead lost")
    head = (
        "| learner | lead over random (seed sd) | seeds: baseline / CI | false alarms | 25% | 50% | 100% "
        f"| 50% with {first} | 90% of half at <= 1% false alarms | wall s/seed |"
    )
    print(head)
    print("|" + " --- |" * (head.count("|") - 1))
    for row in rows:
        now, before = row["designs"].get(CI_NOW), row["designs"].get(first)
        if now is None:
            continue
        at = [now["at"][f"{f:.0%}"] for f in LEAD_FRACTIONS]
        half = now["at"]["50%"]
        cleared = "yes" if half == half and half >= 0.9 and now["false_alarms"] <= 0.01 else "no"
        cells = [*at, before["at"]["50%"] if before else math.nan]
        print(
            f"| {row['learner']} | {row['lead']:.2f} ({row['clean_sd']:.2f}) | {now['baseline_seeds']} / "
            f"{now['ci_seeds']} | {now['false_alarms']:.1%} | "
            + " | ".join(f"{v:.0%}" if v == v else "-" for v in cells)
            + f" | {cleared} | {row['seconds']:.0f} |"
        )


def print_power_table(rows: list[dict[str, Any]]) -> None:
    """The power table: per learner and design, detection at 25%, 50% and 100% of the lead lost (interpolated
    between the breakages measured), false alarms, seeds, and each breakage's measured cost and detection."""
    print("\npower of the ci gate: detection against the fraction of the lead over random lost (interpolated between")
    print("the breakages measured), false alarms among clean runs; a case fails as the suite decides it")
    head = (
        "| learner | lead (clean sd) | design | seeds: baseline / CI (mean when clean) | false alarms | 25% | 50% "
        "| 100% | wall s/seed |"
    )
    print(head)
    print("|" + " --- |" * (head.count("|") - 1))
    for row in rows:
        for design, cell in row["designs"].items():
            at = " | ".join(f"{v:.0%}" if v == v else "-" for v in cell["at"].values())
            print(
                f"| {row['learner']} | {row['lead']:.2f} ({row['clean_sd']:.2f}) | {design} | "
                f"{cell['baseline_seeds']} / {cell['ci_seeds']} ({cell['mean_ci_seeds']:.1f}) | "
                f"{cell['false_alarms']:.1%} | {at} | "
                f"{row['seconds']:.0f} |"
            )
    print("\neach breakage: the fraction of the lead it cost (runs), and its detection by design")
    for row in rows:
        parts = []
        for label, info in row["breakages"].items():
            found = ", ".join(f"{cell[label]:.0%}" for cell in row["designs"].values() if label in cell)
            parts.append(f"{label}: {info['lead_lost']:.0%} of the lead ({info['runs']} runs) -> {found}")
        print(f"  {row['learner']}: " + "; ".join(parts))


def print_ci_table(rows: list[dict[str, Any]]) -> None:
    from pytest_marl.core.budgets import BUDGETS

    k = BUDGETS["ci"].retrain_seeds
    print(f"\n{k} re-training seeds per side; rates over draws of training runs from the runs made")
    head = (
        "| learner | clean: length (sd) vs random | p over the clean runs | p < 0.01 at "
        + f"{k} seeds | length threshold | false alarms | "
        + " | ".join(f"caught: {text}" for text in CI_BUGS.values())
        + " | runs (clean / each bug) |"
    )
    print(head)
    print("|" + " --- |" * (head.count("|") - 1))
    for row in rows:
        cells = [f"{row[kind]['caught']:.1%} ({row[kind]['length']:.2f})" if kind in row else "-" for kind in CI_BUGS]
        sabotaged = max((row[kind]["runs"] for kind in CI_BUGS if kind in row), default=0)
        threshold = ", ".join(t.split(" ", 1)[1] for t in row["thresholds"] if t.startswith("mean_episode_length "))
        print(
            f"| {row['learner']} | {row['clean_length']:.2f} ({row['clean_sd']:.2f}) vs {row['random_length']:.2f} "
            f"| {row['p_all']:.2g} | {row['learns']:.1%} | {threshold} | {row['false_alarms']:.1%} | "
            + " | ".join(cells)
            + f" | {row['clean_runs']} / {sabotaged} |"
        )
    print("\nthresholds the clean runs suggest (pytest_marl.core.thresholds.learning_threshold):")
    for row in rows:
        value, why = row["suggested"]
        print(f"  {row['learner']}: {'none' if value is None else f'<= {value:g}'} ({why})")


def learner_cases(asked: str, parser: argparse.ArgumentParser) -> list[tuple[str, str]]:
    """``--cases`` as (algorithm, HPO method) pairs; every registered learner x random, basha when empty."""
    every = [
        (name, hpo)
        for name, spec in sorted(default_registry().algorithms.items())
        if spec.learns and spec.variant_of is None
        for hpo in ("random", "basha")
    ]
    cases = [tuple(case.rsplit("-", 1)) for case in asked.split(",") if case]
    unknown = [f"{n}-{h}" for n, h in cases if (n, h) not in every]
    if unknown:
        parser.error(f"--cases: unknown {', '.join(unknown)}; known: {', '.join(f'{n}-{h}' for n, h in every)}")
    return cases or every


def run_references(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    print(f"gate: one-sided Welch, alpha {gate.DEFAULT_ALPHA}, minimum effects {gate.DEFAULT_MIN_EFFECT}")
    references(args.pairs, args.episodes)


def run_learners(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    cases = learner_cases(args.cases, parser)
    print(f"gate: one-sided Welch, alpha {gate.DEFAULT_ALPHA}, minimum effects {gate.DEFAULT_MIN_EFFECT}")
    learners(args.runs, cases)


def run_sabotage(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    cases = learner_cases(args.cases, parser) if args.cases else [("ppo", "random")]
    kinds = [k for k in args.kinds.split(",") if k]
    if not kinds or set(kinds) - set(BUGS):
        parser.error(f"--kinds: {args.kinds!r}; give lr, actions or both (lr,actions)")
    sabotage(args.runs, cases, kinds, args.retrain_seeds, args.json)


def run_replay_sabotage(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    saved = json.loads(Path(args.file).read_text(encoding="utf-8"))
    print(f"{saved['case']}: {', '.join(f'{len(v)} {k} runs' for k, v in saved['runs'].items())} from {args.file}")
    by_seed_count(saved["runs"])


def run_ci(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    learning = sorted(n for n, s in default_registry().algorithms.items() if s.learns and s.variant_of is None)
    names = [n for n in args.learners.split(",") if n] or learning
    unknown = sorted(set(names) - set(learning))
    if unknown:
        parser.error(f"--learners: unknown {', '.join(unknown)}; known: {', '.join(learning)}")
    runs = ci_runs(names, args.runs, args.sabotaged, args.json, args.steps, args.changes)
    print_ci_table(ci_rates(runs, pool=not (args.changes or args.steps)))
    if args.power:
        power = ci_power(runs)
        print_power_summary(power)
        print_power_table(power)


def run_replay_ci(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    merged: dict[str, dict[str, list]] = {}
    probe = False
    for file in args.files:
        saved = json.loads(Path(file).read_text(encoding="utf-8"))
        merged.update(saved["runs"])
        probe = probe or bool(saved.get("changes"))
    if args.draws < 1:
        parser.error(f"--draws must be a positive number of draws per cell, such as 1000 (got {args.draws})")
    names = [n for n in args.learners.split(",") if n] or sorted(merged)
    unknown = sorted(set(names) - set(merged))
    if unknown:
        parser.error(f"--learners: {', '.join(unknown)} not in the files; they hold {', '.join(sorted(merged))}")
    merged = {name: merged[name] for name in names}
    print_ci_table(ci_rates(merged, pool=not probe))
    if args.power:
        power = ci_power(merged, draws=args.draws)
        print_power_summary(power)
        print_power_table(power)


def parser_of() -> argparse.ArgumentParser:
    """The benchmark's command line: one subcommand per experiment."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True, metavar="EXPERIMENT")

    def command(name: str, run: Any, text: str) -> argparse.ArgumentParser:
        sub = commands.add_parser(name, help=text, description=text)
        sub.set_defaults(run=run)
        return sub

    def cases_option(sub: argparse.ArgumentParser, default: str) -> None:
        sub.add_argument("--cases", default="", metavar="ALGO-HPO,...", help=f"e.g. ppo-random,dqn-basha ({default})")

    sub = command("references", run_references, "false alarms on the reference policies, and a sabotaged sweep")
    sub.add_argument("--pairs", type=int, default=500, help="seed pairs per reference policy (default 500)")
    sub.add_argument("--episodes", type=int, default=200, help="evaluation episodes per run (default 200)")

    sub = command("learners", run_learners, "false alarms on smoke runs of each learner case (minutes)")
    sub.add_argument("runs", type=int, metavar="RUNS", help="smoke runs per learner case")
    cases_option(sub, "default: every registered learner x random, basha")

    sub = command("sabotage", run_sabotage, "clean and sabotaged learners on the 6x6 grid (about 2 h a case)")
    sub.add_argument("runs", type=int, metavar="RUNS", help="clean and sabotaged runs per case")
    cases_option(sub, "default: ppo-random")
    sub.add_argument(
        "--kinds",
        default="lr,actions",
        metavar="KINDS",
        help="the bugs to plant, comma-separated: lr (learning rate x 0.01), actions (30%% random actions)",
    )
    sub.add_argument("--retrain-seeds", type=int, default=5, metavar="N", help="re-training seeds per run (5)")
    sub.add_argument("--json", metavar="PATH", help="write every run's samples here as they come")

    sub = command("replay-sabotage", run_replay_sabotage, "the sabotage rates by seed count from a sabotage --json")
    sub.add_argument("file", metavar="PATH")

    sub = command("ci", run_ci, "the ci gate: every learner's ci case, clean and with each planted bug (about 1 h)")
    sub.add_argument("runs", type=int, metavar="RUNS", help="clean training runs per learner")
    sub.add_argument("--sabotaged", type=int, default=8, metavar="RUNS", help="training runs per learner and bug (8)")
    sub.add_argument("--learners", default="", metavar="NAMES", help="these learners (default: all)")
    sub.add_argument("--steps", type=int, default=None, metavar="N", help="steps per run instead of the budget's")
    sub.add_argument(
        "--changes",
        type=json.loads,
        default=None,
        metavar="JSON",
        help='a probe of other configurations, e.g. \'{"impala": {"learning_rate": 3e-3}}\' (applied over the '
        "budget's changes to the defaults; not the budget CI gates)",
    )
    sub.add_argument("--json", metavar="PATH", help="write every run here as it ends; the same command resumes")
    sub.add_argument("--power", action="store_true", help="also the power table (detection against lead lost)")

    sub = command("replay-ci", run_replay_ci, "the ci table again from ci --json files (no training)")
    sub.add_argument("files", nargs="+", metavar="FILE")
    sub.add_argument("--power", action="store_true", help="also the power table (detection against lead lost)")
    sub.add_argument("--learners", default="", metavar="NAMES", help="these learners of the files (default: all)")
    sub.add_argument("--draws", type=int, default=1000, metavar="N", help="draws per cell of the power table (1000)")
    return parser


def main(argv: list[str] | None = None) -> None:
    parser = parser_of()
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    args.run(args, parser)


if __name__ == "__main__":
    main()
