"""Shared test set-up: one torch thread per process, as the suite itself runs (xdist workers must not compete), and
the marker ``slow`` (more than about 10 s: skipped unless ``--run-slow``, which CI gives). That every learner beats
the random policy over several training seeds is not a test here: the suite's ``ci`` cases gate it
(``pytest --marl-suite``, which CI runs).
"""

import pytest
import torch

torch.set_num_threads(1)


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--run-slow", action="store_true", default=False, help="also run tests marked slow (CI does)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # Longest first: the suite's cases (marker ``marl``) and the slow tests lead, so that under xdist's work stealing
    # (``--dist worksteal``, pyproject's addopts) the run ends on short tests instead of one worker finishing a
    # two-minute case while the other waits. A stable sort: the same order on every worker.
    items.sort(key=lambda item: 0 if item.get_closest_marker("marl") or item.get_closest_marker("slow") else 1)
    if config.getoption("--run-slow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --run-slow")
    for item in items:
        if item.get_closest_marker("slow") is not None:
            item.add_marker(skip)
