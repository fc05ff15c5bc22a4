"""The bottom layer: plain data and helpers every other layer reads (budgets, cases, metrics, thresholds, the
registry, the log's topics, statistics, files, tables, the shell). Nothing here imports pytest, torch or Optuna
at import time, nor any module of a layer above (``tests/test_structure.py``)."""
