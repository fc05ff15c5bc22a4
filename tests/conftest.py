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
    # Longest first, so that under xdist's work stealing (``--dist worksteal``, pyproject's addopts) the run ends on
    # short tests instead of one worker finishing a two-minute case while the other waits. A stable sort: the same
    # order on every worker.
    items.sort(key=lambda item: -expected_seconds(item))
    if config.getoption("--run-slow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --run-slow")
    for item in items:
        if item.get_closest_marker("slow") is not None:
            item.add_marker(skip)


def expected_seconds(item: pytest.Item) -> float:
    """A rough worker time, for ordering only: ``@pytest.mark.slow(seconds=N)`` where a test states it, a suite case
    (marker ``marl``) 60 s (30 to 130 s at the ci budget), another slow test 15 s, the rest nothing."""
    slow = item.get_closest_marker("slow")
    if slow is not None and "seconds" in slow.kwargs:
        return float(slow.kwargs["seconds"])
    if item.get_closest_marker("marl") is not None:
        return 60.0
    return 15.0 if slow is not None else 0.0
