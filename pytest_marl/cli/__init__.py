"""``python -m pytest_marl`` and ``pytest-marl``: the command line beside pytest (reports, baselines, docs)."""
