"""Environment throughput of the SAR scenario (``sar-v0``, default parameters), in env steps per second.

Run it from the repository root::

    python benchmarks/env_throughput.py              # full run (under a minute)
    python benchmarks/env_throughput.py --quick      # shorter repeats
    python benchmarks/env_throughput.py --json out.json
    python benchmarks/env_throughput.py --examples   # the example scenarios: the suite's face beside the raw env

One env step is one environment advanced by one step, so a batched step at N environments counts N.
What it measures, each beside a "plain reference loop" timed in the same run (the ratio face / reference is printed):

- the batched face at N = 1, 64, 1024, 4096:
  (a) ``kernel``  -- ``SARBatch``: step + observations() + done() + reset(done) (partial reset of done envs);
  (b) ``_step``   -- ``SARTorchEnv._step`` called raw on a TensorDict of actions, as a collector's inner call
      (no reset: stepping a done environment is allowed by the kernel, its reward is just meaningless);
  (c) ``step_and_maybe_reset`` -- the full torchrl ``EnvBase`` path, auto-reset included, feeding the returned root
      TensorDict back with the next actions, as a collector does.
  Reference: a minimal torch loop doing the same kind of per-step tensor work on N envs (move by a delta table,
  clamp to the grid, compare with a target, reward, done, observation, masked reset): the floor of any torch version.
- the PettingZoo face ``SARParallelEnv``: ``step`` with dict actions, ``reset`` when ``env.agents`` is empty.
  Reference: a plain Python loop that moves two agents on the grid with ints and builds the same five dicts.

Random actions are generated before the timed loops. Each figure is the best of 3 repeats after a warm-up.
torch runs on one thread (``torch.set_num_threads(1)``), which is what the targets are stated for:
>= 10,000,000 env steps/s at N = 4096 (kernel and torchrl face checked separately), >= 50,000 steps/s PettingZoo.
"""

from __future__ import annotations

import argparse
import os
import platform
import random
import time
from collections.abc import Callable

import numpy as np
import torch
from pytest_marl_scenarios.sar.core import SARBatch
from pytest_marl_scenarios.sar.parallel_env import SARParallelEnv
from pytest_marl_scenarios.sar.params import SARParams
from pytest_marl_scenarios.sar.torchrl_env import SARTorchEnv

from pytest_marl.core.files import write_json_atomically

SIZES = (1, 64, 1024, 4096)
BATCHED_TARGET = 10_000_000  # env steps/s at N = 4096, one core
PARALLEL_TARGET = 50_000  # env steps/s, PettingZoo face
POOL = 64  # pre-generated action sets, cycled


def best_rate(run: Callable[[int], None], steps_per_call: int, seconds: float, repeats: int = 3) -> float:
    """Env steps/s of ``run(k)`` (k calls): warm up, size k to ``seconds``, return the best of ``repeats``."""
    k = 1
    while True:  # warm-up, which also sizes k
        start = time.perf_counter()
        run(k)
        elapsed = time.perf_counter() - start
        if elapsed >= 0.05:
            break
        k *= 4
    k = max(1, int(k * seconds / elapsed))
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        run(k)
        best = min(best, time.perf_counter() - start)
    return k * steps_per_call / best


# ---------------------------------------------------------------------------------------------------- batched face
def kernel_loop(params: SARParams, n: int) -> Callable[[int], None]:
    batch = SARBatch(params, n)
    batch.reset()
    actions = torch.randint(4, (POOL, params.n_agents, n))

    def run(k: int) -> None:
        for i in range(k):
            batch.step(actions[i % POOL])
            batch.observations()
            batch.reset(batch.done())

    return run


def torchrl_actions(env: SARTorchEnv) -> list[tuple[torch.Tensor, torch.Tensor]]:
    return [(env.action_spec.rand()["lr", "action"], env.action_spec.rand()["hr", "action"]) for _ in range(POOL)]


def torchrl_step_loop(params: SARParams, n: int) -> Callable[[int], None]:
    env = SARTorchEnv(params, num_envs=n)
    root = env.reset()
    tds = [root.clone().set(("lr", "action"), lr).set(("hr", "action"), hr) for lr, hr in torchrl_actions(env)]

    def run(k: int) -> None:
        for i in range(k):
            env._step(tds[i % POOL])

    return run


def torchrl_full_loop(params: SARParams, n: int) -> Callable[[int], None]:
    env = SARTorchEnv(params, num_envs=n)
    actions = torchrl_actions(env)
    state = {"root": env.reset()}

    def run(k: int) -> None:
        root = state["root"]
        for i in range(k):
            lr, hr = actions[i % POOL]
            root.set(("lr", "action"), lr)
            root.set(("hr", "action"), hr)
            _, root = env.step_and_maybe_reset(root)
        state["root"] = root

    return run


def torch_reference_loop(params: SARParams, n: int) -> Callable[[int], None]:
    """The floor: a dozen elementwise tensor ops per step on (n_agents, N) positions, masked reset included."""
    a, w, h, length = params.n_agents, params.grid_width, params.grid_height, params.episode_length
    delta = torch.tensor([[0, -1], [0, 1], [-1, 0], [1, 0]])
    high = torch.tensor([w - 1, h - 1])
    scale = 1.0 / high.float()
    pos = torch.zeros((a, n, 2), dtype=torch.int64)
    target = torch.randint(min(w, h), (1, n, 2))
    t = torch.zeros(n, dtype=torch.int64)
    actions = torch.randint(4, (POOL, a, n))

    def run(k: int) -> None:
        for i in range(k):
            pos.add_(delta.index_select(0, actions[i % POOL].view(-1)).view(a, n, 2))
            torch.minimum(pos.clamp_(min=0), high, out=pos)
            found = (pos == target).all(-1).any(0)
            t.add_(1)
            reward = found * (length - t)  # noqa: F841 -- the work is the point
            done = found | (t >= length)
            obs = pos.float().mul_(scale)  # noqa: F841
            t.masked_fill_(done, 0)
            pos.masked_fill_(done.view(1, n, 1), 0)

    return run


# ---------------------------------------------------------------------------------------------------- PettingZoo face
def parallel_loop(params: SARParams) -> Callable[[int], None]:
    env = SARParallelEnv(params)
    env.reset(seed=0)
    rng = random.Random(0)
    actions = [{agent: rng.randrange(4) for agent in env.possible_agents} for _ in range(4096)]

    def run(k: int) -> None:
        for i in range(k):
            if not env.agents:
                env.reset()
            env.step(actions[i % 4096])

    return run


def python_reference_loop(params: SARParams) -> Callable[[int], None]:
    """The floor: two agents moved with ints on the grid, the same five dicts (observations as float32 arrays)."""
    w, h, length = params.grid_width, params.grid_height, params.episode_length
    agents = list(params.agent_names)
    moves = ((0, -1), (0, 1), (-1, 0), (1, 0))
    rng = random.Random(0)
    actions = [{agent: rng.randrange(4) for agent in agents} for _ in range(4096)]
    state = {"t": 0, "xy": [[0, 0] for _ in agents], "target": (w // 2, h // 2)}

    def run(k: int) -> None:
        xy, target = state["xy"], state["target"]
        t = state["t"]
        for i in range(k):
            act = actions[i % 4096]
            found = False
            for a, agent in enumerate(agents):
                dx, dy = moves[act[agent]]
                p = xy[a]
                p[0] = min(max(p[0] + dx, 0), w - 1)
                p[1] = min(max(p[1] + dy, 0), h - 1)
                found = found or (p[0], p[1]) == target
            t += 1
            features = [(p[0] / (w - 1), p[1] / (h - 1), float(found)) for p in xy]
            observations = {
                agent: np.array([v for f in features[a:] + features[:a] for v in f], dtype=np.float32)
                for a, agent in enumerate(agents)
            }
            rewards = dict.fromkeys(agents, float(found) * (length - t))
            terminations = dict.fromkeys(agents, found)
            truncations = dict.fromkeys(agents, t >= length and not found)
            infos = {ag: {"t": t, "position": tuple(xy[a]), "verified": int(found)} for a, ag in enumerate(agents)}
            del observations, rewards, terminations, truncations, infos
            if found or t >= length:
                t = 0
                for p in xy:
                    p[0] = p[1] = 0
        state["t"] = t

    return run


# ---------------------------------------------------------------------------------------------------- examples


def raw_pettingzoo_loop(scenario) -> Callable[[int], None]:
    """The scenario's own PettingZoo env stepped with random actions drawn beforehand, reset when it ends."""
    env = scenario.make_parallel_env()
    env.reset(seed=0)
    rng = torch.Generator().manual_seed(0)
    n_actions = {a: int(env.action_space(a).n) for a in env.possible_agents}
    table = {a: torch.randint(n, (4096,), generator=rng).tolist() for a, n in n_actions.items()}
    t = [0]

    def run(k: int) -> None:
        for _ in range(k):
            if not env.agents:
                env.reset()
            i = t[0] = (t[0] + 1) % 4096
            env.step({a: table[a][i] for a in env.agents})

    return run


def suite_face_loop(scenario, n: int) -> Callable[[int], None]:
    """The batched face the suite builds over it (``VectorParallelEnv``), as a collector drives it."""
    env = scenario.make_batched_env(num_envs=n)
    td = env.reset()
    actions = [env.rand_action(td.clone()) for _ in range(16)]

    def run(k: int) -> None:
        nonlocal td
        for i in range(k):
            for key in env.full_action_spec.keys(True, True):
                td.set(key, actions[i % 16].get(key))
            _, td = env.step_and_maybe_reset(td)

    return run


def examples(seconds: float, results: dict) -> None:
    import warnings

    from pytest_marl.core.registry import default_registry

    warnings.simplefilter("ignore")
    from pytest_marl.api import Scenario

    specs = [s for s in default_registry().scenarios.values() if "example" in s.tags]
    print("\nExample scenarios: the suite's batched face over a PettingZoo env (env steps/s; ratio = face / raw env)")
    print(
        f"{'scenario':<16} {'raw env':>10} {'N=1':>10} {'ratio':>6} {'N=16':>10} {'ratio':>6} {'N=64':>10} {'ratio':>6}"
    )
    results["examples"] = {}
    for spec in sorted(specs, key=lambda s: s.id):
        scenario = Scenario(spec)
        raw = best_rate(raw_pettingzoo_loop(scenario), 1, seconds)
        rates = {n: best_rate(suite_face_loop(scenario, n), n, seconds) for n in (1, 16, 64)}
        results["examples"][spec.id] = {"raw": raw, **{f"face_{n}": r for n, r in rates.items()}}
        cells = " ".join(f"{r:>10,.0f} {r / raw:>6.2f}" for r in rates.values())
        print(f"{spec.id:<16} {raw:>10,.0f} {cells}")


# ---------------------------------------------------------------------------------------------------- report
def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="shorter repeats (~0.15 s) for a smoke run")
    parser.add_argument("--json", metavar="PATH", help="also write the numbers as JSON to PATH")
    parser.add_argument("--examples", action="store_true", help="only the example scenarios, beside their raw envs")
    args = parser.parse_args()
    seconds = 0.15 if args.quick else 0.6
    torch.set_num_threads(1)
    torch.manual_seed(0)
    params = SARParams()
    print(
        f"SAR env throughput -- torch {torch.__version__}, python {platform.python_version()}, "
        f"{platform.machine()}, torch threads {torch.get_num_threads()}, os cpus {os.cpu_count()}, "
        f"best of 3 x ~{seconds} s"
    )
    results: dict = {"threads": torch.get_num_threads(), "seconds_per_repeat": seconds, "batched": {}, "parallel": {}}
    if args.examples:
        examples(seconds, results)
        if args.json:
            print(f"\nwrote {write_json_atomically(args.json, results)}")
        return

    print("\nBatched face (env steps/s; ratio = face / plain torch reference loop)")
    print(
        f"{'N':>6} {'reference':>12} {'kernel':>12} {'ratio':>6} {'_step':>12} {'ratio':>6} "
        f"{'step_and_maybe_reset':>21} {'ratio':>6}"
    )
    for n in SIZES:
        ref = best_rate(torch_reference_loop(params, n), n, seconds)
        kernel = best_rate(kernel_loop(params, n), n, seconds)
        step = best_rate(torchrl_step_loop(params, n), n, seconds)
        full = best_rate(torchrl_full_loop(params, n), n, seconds)
        row = dict(reference=ref, kernel=kernel, torchrl_step=step, torchrl_step_and_maybe_reset=full)
        results["batched"][str(n)] = row
        print(
            f"{n:>6} {ref:>12,.0f} {kernel:>12,.0f} {kernel / ref:>6.2f} {step:>12,.0f} {step / ref:>6.2f} "
            f"{full:>21,.0f} {full / ref:>6.2f}"
        )

    print("\nPettingZoo face (env steps/s; ratio = face / plain Python reference loop)")
    ref = best_rate(python_reference_loop(params), 1, seconds)
    face = best_rate(parallel_loop(params), 1, seconds)
    results["parallel"] = {"reference": ref, "face": face}
    print(f"{'reference':>12} {'SARParallelEnv':>15} {'ratio':>6}\n{ref:>12,.0f} {face:>15,.0f} {face / ref:>6.2f}")

    big = results["batched"][str(SIZES[-1])]
    checks = {
        f"kernel N={SIZES[-1]} >= 10M/s": (big["kernel"], BATCHED_TARGET),
        f"torchrl _step N={SIZES[-1]} >= 10M/s": (big["torchrl_step"], BATCHED_TARGET),
        f"torchrl step_and_maybe_reset N={SIZES[-1]} >= 10M/s": (big["torchrl_step_and_maybe_reset"], BATCHED_TARGET),
        "PettingZoo face >= 50k/s": (face, PARALLEL_TARGET),
    }
    print(f"\nTargets (one torch thread: {torch.get_num_threads() == 1})")
    for name, (rate, target) in checks.items():
        print(f"  {name:<46} {'PASS' if rate >= target else 'MISS'} ({rate / target:.1%} of {target:,.0f}/s)")
    results["targets"] = {name: {"rate": r, "target": t, "pass": r >= t} for name, (r, t) in checks.items()}

    if args.json:
        print(f"\nwrote {write_json_atomically(args.json, results)}")


if __name__ == "__main__":
    main()
