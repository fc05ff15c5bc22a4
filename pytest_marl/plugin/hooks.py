"""The pytest plugin (entry point ``pytest11: marl``): options and thin hook implementations.

Without ``--marl-suite`` (or ``--marl-list``) this module only adds options and hook specs: it imports nothing beyond
pytest and the standard library, builds no registry and adds no test items, so a project that merely has
pytest-marl installed pays nothing. With ``--marl-suite``, ``pytest_configure`` registers a ``MarlSession`` (in
``pytest_marl.plugin.session``) that generates the cases, runs them and prints the summary table. Option names live in
``pytest_marl.core.options``, so nothing else needs to import this module.
"""

from __future__ import annotations

import weakref

import pytest

from ..core.options import (
    ALGORITHMS_OPTION,
    BASELINES_OPTION,
    BUDGET_OPTION,
    EPISODES_OPTION,
    HEARTBEAT_OPTION,
    HEARTBEAT_SECONDS,
    HPO_OPTION,
    LIST_OPTION,
    LOG_DIR_OPTION,
    LOGGER_OPTION,
    OUTAGE_OPTION,
    OUTAGE_SECONDS,
    OUTPUT_OPTION,
    PROGRESS_OPTION,
    REPLAY_OPTION,
    RUN_OPTION,
    RUNNING,
    SAVE_BASELINES_OPTION,
    SCENARIOS_OPTION,
    SEED_OPTION,
    STORAGE_OPTION,
    STRICT_BASELINES_OPTION,
    SUITE_OPTION,
    THREADS_OPTION,
    VARIATION_OPTION,
    VARIATIONS_OPTION,
)

SESSION_PLUGIN_NAME = "marl-session"


def pytest_addhooks(pluginmanager: pytest.PytestPluginManager) -> None:
    from . import hookspecs

    pluginmanager.add_hookspecs(hookspecs)


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("marl", "pytest-marl: evaluation of multi-agent RL algorithms")
    group.addoption(
        SUITE_OPTION,
        action="store_true",
        default=False,
        help="add one evaluation case per (scenario, algorithm, HPO method); without it pytest-marl does nothing.",
    )
    group.addoption(
        LIST_OPTION,
        action="store_true",
        default=False,
        help="list the registered algorithms, scenarios, HPO methods and budgets (and any broken plugin), then exit.",
    )
    group.addoption(
        ALGORITHMS_OPTION,
        action="append",
        default=[],
        metavar="NAMES",
        help="comma-separated algorithms to evaluate (default: [tool.pytest_marl] algorithms, else all registered).",
    )
    group.addoption(
        SCENARIOS_OPTION,
        action="append",
        default=[],
        metavar="IDS",
        help="comma-separated scenario ids to evaluate on (default: [tool.pytest_marl] scenarios, else all registered "
        "but the example scenarios).",
    )
    group.addoption(
        HPO_OPTION,
        action="append",
        default=[],
        metavar="METHODS",
        help="comma-separated HPO methods for learning algorithms, e.g. random,basha (default: the budget's, ci's "
        "being defaults; else every registered method that searches).",
    )
    group.addoption(
        BUDGET_OPTION,
        default="ci",
        metavar="PROFILE",
        help="budget profile: ci (the gate that sees learning: each learner's defaults on a 5x5 sar-v0 over several "
        "seeds beside random), smoke (every learner and HPO method end to end on 20x20 in seconds), paper (the seed "
        "paper's protocol), long (where learning shows on 20x20) or one of the project's [tool.pytest_marl.budgets]; "
        "--marl-list shows each. Default: ci.",
    )
    group.addoption(
        EPISODES_OPTION,
        type=int,
        default=None,
        metavar="E",
        help="evaluation episodes per case, 1 to 100,000 (default: the budget profile's, 200 as in the paper).",
    )
    group.addoption(SEED_OPTION, type=int, default=0, metavar="SEED", help="base seed of every case (default 0).")
    group.addoption(
        OUTPUT_OPTION,
        default=None,
        metavar="DIR",
        help="folder for run outputs (Optuna journal, logs), one subfolder per run; write --marl-output=DIR (with "
        "'=': pytest takes a separate DIR for a test path when it picks its rootdir). Default: marl-runs/ at rootdir.",
    )
    group.addoption(
        STORAGE_OPTION,
        default=None,
        metavar="URL",
        help="Optuna RDB storage URL shared by processes or machines (e.g. postgresql://user@host/db). "
        "Default: a journal file in the run's folder, no server needed.",
    )
    group.addoption(
        RUN_OPTION,
        default=None,
        metavar="NAME",
        help="name this run, to share it: every process started with the same NAME (and --marl-storage, on other "
        "machines) draws trials from the same studies until each case's trials are done, and a later run of the "
        "same NAME resumes what is missing. Default: a new name per session.",
    )
    group.addoption(
        HEARTBEAT_OPTION,
        type=int,
        default=HEARTBEAT_SECONDS,
        metavar="SECONDS",
        help="seconds between a running trial's heartbeats in an RDB storage; a trial silent for twice that is taken "
        "for dead and retried by a live process (default %(default)s).",
    )
    group.addoption(
        OUTAGE_OPTION,
        type=float,
        default=OUTAGE_SECONDS,
        metavar="SECONDS",
        help="how long a case waits for an RDB storage that stopped answering (a database restart) before it fails "
        "with the command that resumes it; every storage call is retried until then (default %(default)s).",
    )
    group.addoption(
        PROGRESS_OPTION,
        default="auto",
        choices=("auto", "on", "off"),
        help="progress lines of long cases (trials done, best so far, time left), under xdist too; auto and on "
        "both show them, off hides them. Default: auto.",
    )
    group.addoption(
        LOG_DIR_OPTION,
        default=None,
        metavar="DIR",
        help="folder for the case logs, one MCAP file per case; write --marl-log-dir=DIR. Default: logs/ in the run's "
        "folder.",
    )
    group.addoption(
        LOGGER_OPTION,
        action="append",
        default=[],
        metavar="NAME",
        help="also write each case's learning curves, HPO trials and result through torchrl's loggers: csv, "
        "tensorboard, mlflow or wandb (repeat or comma-separate for several; W&B offline unless WANDB_MODE is set), "
        "one run per case and training run under <run folder>/<logger>/. The MCAP log is written either way.",
    )
    group.addoption(
        REPLAY_OPTION,
        type=int,
        default=3,
        metavar="N",
        help="evaluation episodes per case recorded step by step for Foxglove (default 3; 0: none).",
    )
    group.addoption(
        BASELINES_OPTION,
        default=None,
        metavar="DIR",
        help="folder of stored baselines, one JSON file per case and budget; write --marl-baselines=DIR. Default: "
        "baselines/ at rootdir.",
    )
    group.addoption(
        SAVE_BASELINES_OPTION,
        action="store_true",
        default=False,
        help="write this run's results as the baselines (review the diff, then commit them) instead of comparing.",
    )
    group.addoption(
        STRICT_BASELINES_OPTION,
        action="store_true",
        default=False,
        help="fail a case that has no baseline, or one recorded for another scenario version or budget (for CI).",
    )
    group.addoption(
        VARIATIONS_OPTION,
        type=int,
        default=None,
        metavar="K",
        help="scenario variations per case with a [tool.pytest_marl.robustness] entry (default: the entry's; 0: none).",
    )
    group.addoption(
        VARIATION_OPTION,
        action="append",
        default=[],
        metavar="JSON",
        help="evaluate the robustness of the selected cases on exactly this variation, e.g. "
        "'{\"grid_width\": 15}' (repeatable): how a failing variation is reproduced.",
    )
    group.addoption(
        THREADS_OPTION,
        type=int,
        default=1,
        metavar="N",
        help="torch threads per pytest process, a positive integer (default 1, so xdist workers do not compete for "
        "cores).",
    )


def pytest_configure(config: pytest.Config) -> None:
    RUNNING.append(weakref.ref(config))  # what get_scenario and check_scenario look a registered id up in
    if not (config.getoption(SUITE_OPTION) or config.getoption(LIST_OPTION)):
        return
    config.addinivalue_line("markers", "marl: an evaluation case generated by pytest-marl (--marl-suite)")
    from .session import MarlSession  # the only import of the suite machinery, and only when asked for

    config.pluginmanager.register(MarlSession(config), SESSION_PLUGIN_NAME)


@pytest.hookimpl(trylast=True)
def pytest_marl_register_algorithms(config: pytest.Config) -> list:
    """The built-in default: every ``pytest_marl.algorithms`` entry point (ours are registered the same way)."""
    from .registration import entry_point_registry

    return list(entry_point_registry(config).algorithms.values())


@pytest.hookimpl(trylast=True)
def pytest_marl_register_scenarios(config: pytest.Config) -> list:
    """The built-in default: every ``pytest_marl.scenarios`` entry point."""
    from .registration import entry_point_registry

    return list(entry_point_registry(config).scenarios.values())


@pytest.hookimpl(trylast=True)
def pytest_marl_register_hpo_methods(config: pytest.Config) -> list:
    """The built-in default: every ``pytest_marl.hpo_methods`` entry point (``random`` and ``basha`` among them)."""
    from .registration import entry_point_registry

    return list(entry_point_registry(config).hpo_methods.values())


def pytest_unconfigure(config: pytest.Config) -> None:
    RUNNING[:] = [ref for ref in RUNNING if ref() is not None and ref() is not config]


def pytest_cmdline_main(config: pytest.Config) -> int | None:
    if not config.getoption(LIST_OPTION):
        return None
    # As pytest's own --markers does: configure (conftests and plugins load), print, unconfigure. No public hook
    # or API configures a Config outside a session run (pytest's --markers and --fixtures use these same calls);
    # listing from pytest_collection instead would print the session header and report "no tests ran".
    config._do_configure()
    try:
        from .registration import list_registry

        writer = config.get_terminal_writer()
        for line in list_registry(config):
            writer.line(line)
    finally:
        config._ensure_unconfigure()
    return 0
