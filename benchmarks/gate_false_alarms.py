"""How often does the regression gate fire on an unchanged algorithm re-run with another seed, and how often does it
catch a sabotaged one? Prints the false-alarm rate and the detection rate.

    python benchmarks/gate_false_alarms.py                       # reference policies: 500 seed pairs, 200 episodes
    python benchmarks/gate_false_alarms.py --learners 8          # also 8 smoke runs of each learner case (minutes)
    python benchmarks/gate_false_alarms.py --pairs 0 --learners 6 --cases ppo-random,dqn-basha   # some of them
    python benchmarks/gate_false_alarms.py --pairs 0 --sabotage 6 --cases ppo-random   # sabotaged learners (~2 h)

Every run is built exactly as the suite builds its case (case seed from ``--marl-seed`` and the case id, evaluation
seed from the case seed), with base seeds 0, 1, 2, ... standing in for ``--marl-seed``. For a pair (baseline run,
current run) the gate compares the three gated metrics as ``pytest_marl.gate.check_case`` does
(``gate.compare_samples``, on the suite's sample unit: episodes for reference policies, HPO trials for learners);
the pair is a false alarm when any metric "regressed". For learners it also prints, from the same runs, what the
gate before issue 12 said (a Welch test over the trial means alone, blind to the evaluation episodes every trial of
a study shares), so the two rates come from one run. The sabotaged reference is ``sweep`` whose verifier (UAV_HR)
takes a uniformly random move half of the time, a realistic bug (a broken heuristic branch).

``--sabotage RUNS`` measures the gate on a learner where it has something to lose: on a 6x6 grid (episodes of 20
steps), a budget of one trial (the learner's configuration: its defaults under ``SMALL_GRID_HYPERPARAMETERS``,
with which it beats random there) re-trained on ``--retrain-seeds`` seeds (default 5), RUNS clean runs and RUNS
sabotaged runs of each ``--sabotage-kind``: ``lr``, the learner trains at 1/100 of its learning rate (a units bug);
``actions``, it trains as before but 30% of the actions of every policy it hands out (checkpoints, trial scores, the
final evaluation) are uniformly random, a bug in action selection. The gate compares what the suite compares:
the trials and the re-trained best's seeds (``gate.compare_case``). It prints the false alarms among (clean,
clean) pairs and the detections among (clean baseline, sabotaged current) pairs of different base seeds.
"""

from __future__ import annotations

import argparse
import itertools
import json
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
from pytest_marl.baselines import episode_samples  # noqa: E402
from pytest_marl.budgets import BUDGETS  # noqa: E402
from pytest_marl.case import Case, case_id, case_samples, stable_seed  # noqa: E402
from pytest_marl.evaluation import evaluate  # noqa: E402
from pytest_marl.registry import default_registry  # noqa: E402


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
    from pytest_marl.runner import RunContext, run_case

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
                case = Case(scenario_spec, spec, method, budget, budget.eval_episodes, stable_seed(base_seed, cid), ())
                context = RunContext(Path(tmp) / f"{cid}-{base_seed}", f"bench-{base_seed}", None, 1, 0)
                samples.append(case_samples(case, run_case(case, context, lambda text: None))[1])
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
"""The share of a sabotaged learner's actions replaced by uniformly random ones (``--sabotage-kind actions``)."""
LR_FACTOR = 0.01
"""A sabotaged learner's learning rate, as a fraction of the configured one (``--sabotage-kind lr``)."""


def detect_budget(retrain_seeds: int) -> Any:
    from pytest_marl.budgets import Budget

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


class Configured:
    """``LEARNER`` on the small grid: ``SMALL_GRID_HYPERPARAMETERS`` under each trial's own; with ``KIND`` set, a
    bug: ``"actions"``, the policies it hands out (checkpoints, trial scores, the final evaluation) take
    ``SABOTAGE_RATE`` of their actions at random; ``"lr"``, it trains at ``LR_FACTOR`` of its learning rate."""

    LEARNER: Any = None
    NAME = ""
    KIND: str | None = None

    def __init__(self, scenario: Scenario, hyperparameters: dict, seed: int) -> None:
        hyperparameters = {**SMALL_GRID_HYPERPARAMETERS.get(self.NAME, {}), **hyperparameters}
        self.inner = self.LEARNER(scenario, hyperparameters, seed)
        if self.KIND == "lr":
            rate = self.inner.config.learning_rate * LR_FACTOR
            self.inner = self.LEARNER(scenario, {**hyperparameters, "learning_rate": rate}, seed)
        if self.KIND == "actions":
            n_actions = {g.name: g.n_actions for g in self.inner.groups}
            clean = self.inner.policy
            # the learner's own loop reports checkpoints with self.policy(): patch it there too
            self.inner.policy = lambda: RandomActions(clean(), n_actions, SABOTAGE_RATE, seed)

    @staticmethod
    def suggest(trial: Any) -> dict:
        return Configured.LEARNER.suggest(trial)

    def train(self, run: Any) -> None:
        self.inner.train(run)

    def policy(self) -> Any:
        return self.inner.policy()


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
    import dataclasses

    from pytest_marl.runner import RunContext, run_case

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
            Configured.LEARNER, Configured.NAME = spec.load(), name
            cid = case_id(scenario_spec.id, name, hpo)
            configured = dataclasses.replace(spec, factory=f"{__name__}:Configured")
            started = time.perf_counter()
            runs_of: dict[str, list[dict]] = {}
            pairs = list(itertools.permutations(range(runs), 2))
            for kind in ("clean", *kinds):
                Configured.KIND = None if kind == "clean" else kind
                runs_of[kind] = []
                for base_seed in range(runs):
                    method = registry.hpo_methods[hpo]
                    seed = stable_seed(base_seed, cid)  # the same seeds for every kind: only the bug differs
                    case = Case(scenario_spec, configured, method, budget, budget.eval_episodes, seed, ())
                    folder = Path(tmp) / f"{cid}-{kind}-{base_seed}"
                    context = RunContext(folder, f"bench-{kind}-{base_seed}", None, 1, 0)
                    outcome = run_case(case, context, lambda text: None)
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=500, help="seed pairs per reference policy (default 500)")
    parser.add_argument("--episodes", type=int, default=200, help="evaluation episodes per run (default 200)")
    parser.add_argument("--learners", type=int, default=0, metavar="RUNS", help="smoke runs per learner case")
    parser.add_argument(
        "--sabotage", type=int, default=0, metavar="RUNS", help="clean and sabotaged runs per case on the 6x6 grid"
    )
    parser.add_argument(
        "--sabotage-kind",
        default="lr,actions",
        metavar="KINDS",
        help="the bugs to plant, comma-separated: lr (learning rate x 0.01), actions (30%% random actions)",
    )
    parser.add_argument(
        "--retrain-seeds", type=int, default=5, metavar="N", help="re-training seeds per sabotage run (default 5)"
    )
    parser.add_argument("--json", metavar="PATH", help="with --sabotage: write every run's samples here as they come")
    parser.add_argument(
        "--replay", metavar="PATH", help="print the sabotage rates by seed count from a --json file (no training)"
    )
    parser.add_argument(
        "--cases",
        default="",
        metavar="ALGO-HPO,...",
        help="learner cases to run, e.g. ppo-random,dqn-basha (default: every registered learner x random, basha)",
    )
    args = parser.parse_args()
    if args.replay:
        saved = json.loads(Path(args.replay).read_text(encoding="utf-8"))
        print(
            f"{saved['case']}: {', '.join(f'{len(v)} {k} runs' for k, v in saved['runs'].items())} from {args.replay}"
        )
        by_seed_count(saved["runs"])
        return
    torch.set_num_threads(1)
    print(f"gate: one-sided Welch, alpha {gate.DEFAULT_ALPHA}, minimum effects {gate.DEFAULT_MIN_EFFECT}")
    if args.pairs:
        references(args.pairs, args.episodes)
    if args.learners or args.sabotage:
        registry = default_registry()
        every = [
            (name, hpo)
            for name, spec in sorted(registry.algorithms.items())
            if spec.learns
            for hpo in ("random", "basha")
        ]
        asked = [tuple(case.rsplit("-", 1)) for case in args.cases.split(",") if case]
        unknown = [f"{n}-{h}" for n, h in asked if (n, h) not in every]
        if unknown:
            parser.error(f"--cases: unknown {', '.join(unknown)}; known: {', '.join(f'{n}-{h}' for n, h in every)}")
        if args.learners:
            learners(args.learners, asked or every)
        if args.sabotage:
            kinds = [k for k in args.sabotage_kind.split(",") if k]
            if not kinds or set(kinds) - {"lr", "actions"}:
                parser.error(f"--sabotage-kind: {args.sabotage_kind!r}; give lr, actions or both (lr,actions)")
            sabotage(args.sabotage, asked or [("ppo", "random")], kinds, args.retrain_seeds, args.json)


if __name__ == "__main__":
    main()
