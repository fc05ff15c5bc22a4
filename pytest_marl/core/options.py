"""The names of pytest-marl's command-line options: one home, imported by the plugin that adds them and by every
module that reads them (so no module needs to import ``plugin`` back); and the pytest runs in progress in this
process, whose configs hold those options' values (``running_config``)."""

from __future__ import annotations

import weakref
from typing import Any

RUNNING: list[weakref.ref[Any]] = []
"""The configs of the pytest runs in progress in this process, innermost last (pytester nests them); the plugin's
``pytest_configure`` adds each, its ``pytest_unconfigure`` removes it."""


def running_config() -> Any:
    """The innermost pytest run in progress in this process (a ``pytest.Config``), or None outside pytest."""
    return RUNNING[-1]() if RUNNING else None


SUITE_OPTION = "--marl-suite"
LIST_OPTION = "--marl-list"
ALGORITHMS_OPTION = "--marl-algorithms"
SCENARIOS_OPTION = "--marl-scenarios"
HPO_OPTION = "--marl-hpo"
BUDGET_OPTION = "--marl-budget"
EPISODES_OPTION = "--marl-eval-episodes"
SEED_OPTION = "--marl-seed"
THREADS_OPTION = "--marl-torch-threads"
OUTPUT_OPTION = "--marl-output"
STORAGE_OPTION = "--marl-storage"
RUN_OPTION = "--marl-run"
HEARTBEAT_OPTION = "--marl-heartbeat"
HEARTBEAT_SECONDS = 20
"""``--marl-heartbeat``'s default."""
OUTAGE_OPTION = "--marl-storage-outage"
OUTAGE_SECONDS = 40.0
"""``--marl-storage-outage``'s default: how long a case waits for an RDB storage that stopped answering (a server
restart takes seconds; 40 s rides through one of up to 30 s)."""
PROGRESS_OPTION = "--marl-progress"
LOG_DIR_OPTION = "--marl-log-dir"
REPLAY_OPTION = "--marl-replay-episodes"
BASELINES_OPTION = "--marl-baselines"
SAVE_BASELINES_OPTION = "--marl-save-baselines"
STRICT_BASELINES_OPTION = "--marl-strict-baselines"
VARIATIONS_OPTION = "--marl-variations"
VARIATION_OPTION = "--marl-variation"
LOGGER_OPTION = "--marl-logger"

MAX_EVAL_EPISODES = 100_000
"""The most evaluation episodes a case (or a robustness variation) may ask for: an evaluation steps all of its
episodes side by side, so its memory grows with the count (a ``random`` case on sar-v0 at 100,000 episodes peaked
at 0.5 GB; 100,000,000 would need over 100 GB)."""
PATH_OPTIONS = (OUTPUT_OPTION, LOG_DIR_OPTION, BASELINES_OPTION)
"""Options whose value is a folder: written ``--opt DIR``, pytest takes DIR for a test path when it picks its
rootdir (before plugins' options are known), so the session insists on ``--opt=DIR`` when that changed anything."""
