"""``python -m pytest_marl <command>``: tools that work on a run's files outside pytest.

python -m pytest_marl salvage PATH.mcap.part [-o OUT.mcap]   recover an interrupted case log
python -m pytest_marl report RUN_DIR [-o OUT_DIR] [--top N]  the paper's Table 3 and Figures 7-8 from a run's logs
                                                             (RUN_DIR, its logs/ folder or one .mcap; default
                                                             OUT_DIR: RUN_DIR/report)
python -m pytest_marl baselines RUN_DIR [--to DIR]           make the run's finished case logs the stored baselines
                                                             (default DIR: ./baselines), e.g. from a CI artifact
python -m pytest_marl topics                                 the reference of a case log's topics and records
python -m pytest_marl docs [--check]                         regenerate docs/reference/ from the code
python -m pytest_marl init --scenarios IDS [--algorithms N]  start a project: write [tool.pytest_marl] into
                                                             ./pyproject.toml, then record its baselines
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


def _count(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, not {value}")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pytest_marl", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    salvage = commands.add_parser("salvage", help="recover what an interrupted .mcap.part log holds")
    salvage.add_argument("path")
    salvage.add_argument("-o", "--output", default=None, help="where to write (default: the name without .part)")
    report = commands.add_parser("report", help="the paper's Table 3 and Figures 7-8 from a run's case logs")
    report.add_argument("run_dir", help="a run folder, its logs/ folder, or one .mcap case log")
    report.add_argument("-o", "--output", default=None, help="folder to write into (default: RUN_DIR/report)")
    report.add_argument(
        "--top", type=_count, default=None, help="bold the top N per column (default: 5 with 10+ rows, else 1)"
    )
    promote = commands.add_parser("baselines", help="write baselines from a run's finished case logs")
    promote.add_argument("run_dir", help="a run folder, its logs/ folder, or one .mcap case log")
    promote.add_argument("--to", default="baselines", help="the baselines folder (default: ./baselines)")
    commands.add_parser("topics", help="print what a case log holds: its topics, schemas and metadata records")
    docs = commands.add_parser("docs", help="regenerate docs/reference/ (options, log topics) from the code")
    docs.add_argument("--to", default="docs/reference", help="the folder (default: docs/reference)")
    docs.add_argument("--check", action="store_true", help="write nothing; fail when a page is stale")
    thresholds = commands.add_parser(
        "thresholds", help="the mean_episode_length threshold each learner's stored baseline at a budget supports"
    )
    thresholds.add_argument("--budget", default="ci", help="the budget of the baselines (default: ci)")
    thresholds.add_argument("--baselines", default="baselines", help="the baselines folder (default: ./baselines)")
    thresholds.add_argument(
        "--alpha", type=float, default=None, help="a working learner misses it with this probability (default 0.01)"
    )
    init = commands.add_parser("init", help="write a [tool.pytest_marl] table into ./pyproject.toml, record baselines")
    init.add_argument("--scenarios", required=True, help="comma-separated scenario ids the project's suite runs")
    init.add_argument("--algorithms", default="", help="comma-separated algorithms (default: every registered one)")
    init.add_argument(
        "--budget", default="ci", help="the budget whose baselines and thresholds to record (default: ci, CI's)"
    )
    init.add_argument("--no-record", action="store_true", help="write the table only; record no baselines")
    args = parser.parse_args(argv)
    if args.command == "docs":
        from .cli.docs import write

        stale = write(args.to, check=args.check)
        for path in stale:
            print(f"{'stale' if args.check else 'wrote'} {path}")
        return 1 if args.check and stale else 0
    if args.command == "init":
        return _init(args.scenarios, args.algorithms, args.budget, record=not args.no_record)
    if args.command == "thresholds":
        for case, value, why in suggested_thresholds(args.baselines, args.budget, args.alpha):
            verdict = f"mean_episode_length <= {value:g}" if value is not None else "no threshold"
            print(f"{case}@{args.budget}: {verdict} ({why})")
        return 0
    if args.command == "topics":
        from .core.topics import declarations, reference

        print("\n".join([*reference(), "", *declarations()]))
        return 0
    if args.command == "salvage":
        from .logs import salvage as recover

        try:
            log = recover(args.path, args.output)
        except (OSError, ValueError) as exc:
            print(f"cannot salvage {args.path}: {exc}", file=sys.stderr)
            return 1
        counts = ", ".join(f"{len(v)} on {k}" for k, v in sorted(log.messages.items())) or "no messages"
        print(f"salvaged {log.path}: {counts}")
    elif args.command == "report":
        from .evidence.paper_report import ReportError, build_report

        try:
            result = build_report(
                args.run_dir, args.output, args.top, warn=lambda message: print(f"warning: {message}", file=sys.stderr)
            )
        except ReportError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        except OSError as exc:
            print(f"error: cannot write the report: {exc}", file=sys.stderr)
            return 1
        print(result.text())
        for note in result.notes:
            print(note)
        print()
        for path in result.files:
            print(f"wrote {path}")
    elif args.command == "baselines":
        return _promote(args.run_dir, args.to)
    return 0


def _promote(run_dir: str, root: str) -> int:
    from .evidence import baselines
    from .logs import log_files, read_log

    try:
        files = [file for file in log_files(run_dir) if file.suffix == ".mcap"]
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if not files:
        print(f"error: no finished case logs (*.mcap) in {run_dir}", file=sys.stderr)
        return 1
    failed = 0
    for file in files:
        try:
            written = baselines.save(baselines.from_log(read_log(file)), root)
        except (OSError, ValueError, KeyError) as exc:
            print(f"skipped {file}: {exc}", file=sys.stderr)
            failed += 1
            continue
        print(f"wrote {written}")
    return 1 if failed else 0


def _init(scenarios: str, algorithms: str, budget: str, record: bool) -> int:
    """Append ``[tool.pytest_marl]`` (scenarios, algorithms) to ./pyproject.toml, then record the baselines of
    those cases with one run of the suite (``--marl-save-baselines``)."""
    import json
    import subprocess
    import tomllib
    from pathlib import Path

    from .core.files import write_bytes_atomically

    names = {
        key: [n.strip() for n in text.split(",") if n.strip()]
        for key, text in (("scenarios", scenarios), ("algorithms", algorithms))
    }
    path = Path("pyproject.toml")
    text = path.read_text(encoding="utf-8") if path.is_file() else ""
    try:
        existing = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        print(f"error: {path} is not valid TOML ({exc}); fix it first", file=sys.stderr)
        return 1
    if "pytest_marl" in existing.get("tool", {}):
        print(f"error: {path} already has a [tool.pytest_marl] table; edit it there", file=sys.stderr)
        return 1
    table = ["", "[tool.pytest_marl]", "# what pytest --marl-suite runs without --marl-scenarios / --marl-algorithms"]
    table += [
        f"{key} = {json.dumps(value)}"  # a JSON list of strings is a TOML array
        for key, value in names.items()
        if value
    ]
    write_bytes_atomically(path, (text.rstrip("\n") + "\n" + "\n".join(table) + "\n").lstrip("\n").encode())
    print(f"wrote [tool.pytest_marl] into {path.resolve()}")
    if not record:
        return 0
    command = [
        sys.executable,
        "-m",
        "pytest",
        "--marl-suite",
        "-m",
        "marl",
        "--marl-save-baselines",
        f"--marl-budget={budget}",
        "-p",
        "no:cacheprovider",
    ]
    print("recording the baselines: " + " ".join(command[2:]))
    status = subprocess.call(command)
    if status in (0, 1):  # 1: some case failed a check, and every finished case's baseline was still written
        written = _write_thresholds(path, budget)
        status = status or written
    return status


def suggested_thresholds(
    root: Any, budget: str, alpha: float | None = None, budgets: dict[str, Any] | None = None
) -> list[tuple[str, float | None, str]]:
    """(case, threshold or None, why) for every learner baseline at ``budget`` in ``root`` with re-training seeds
    beside a reference policy: ``thresholds.learning_threshold`` of its seeds against the reference's on the same
    episodes, as the bound of the mean of the ``retrain_seeds`` a later run gates (a baseline may hold more,
    ``Budget.baseline_seeds``); None where the two do not separate. ``budgets``: the built-ins and the project's."""
    from pathlib import Path

    from .core.budgets import BUDGETS
    from .core.thresholds import LEARNING_ALPHA, learning_threshold
    from .evidence import baselines

    known = budgets or BUDGETS
    out = []
    for file in sorted(Path(root).glob(f"*@{budget}.json")):
        record = baselines.load(file)
        lengths = record.final.get("lengths", [])
        reference = record.summary.get("reference_seeds_mean_episode_length")
        if record.unit != "trial" or len(lengths) < 2 or not reference:
            continue
        # the bound of the mean a later run gates: the budget's re-training seeds (a baseline may hold more)
        gated = known[budget].seeds(record.algorithm) if budget in known else len(lengths)
        value, why = learning_threshold(
            lengths, list(reference), seeds=gated, alpha=LEARNING_ALPHA if alpha is None else alpha
        )
        out.append((record.case, value, why))
    return out


def _write_thresholds(path: Any, budget: str) -> int:
    """After the baselines are recorded: a ``mean_episode_length`` threshold per learner case whose baseline has
    re-training seeds beside a reference policy (the ``ci`` budget's random), appended to ``[tool.pytest_marl.
    thresholds]`` of ``path``; a learner that does not separate from the reference gets none, and is named."""
    import json
    import tomllib

    from .core.files import write_bytes_atomically

    settings = tomllib.loads(path.read_text(encoding="utf-8")).get("tool", {}).get("pytest_marl", {})
    lines = []
    from .core.budgets import project_budgets

    known = project_budgets(settings.get("budgets", {}))
    for case, value, why in suggested_thresholds(settings.get("baselines", "baselines"), budget, budgets=known):
        if value is None:
            print(
                f"no threshold for {case}@{budget}: {why}; its CI holds it to its baseline and to beating the "
                "reference over its training runs (the reference gate: [tool.pytest_marl.gate] reference_exempt "
                "spares it)"
            )
            continue
        print(f"threshold {case}@{budget}: mean_episode_length <= {value:g} ({why})")
        lines.append(f'{json.dumps(case + "@" + budget)} = {{ mean_episode_length = "<= {value:g}" }}')
    if lines:
        header = ["", "[tool.pytest_marl.thresholds]", f"# written by python -m pytest_marl init at {budget!r}"]
        text = path.read_text(encoding="utf-8").rstrip("\n") + "\n" + "\n".join(header + lines) + "\n"
        write_bytes_atomically(path, text.encode())
        print(f"wrote {len(lines)} threshold(s) into {path.resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
