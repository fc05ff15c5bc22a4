"""Plugin tests run pytest in-process through pytester, which deletes from sys.modules what each inner run imported.

A C extension such as torch cannot be imported twice in one process (the second import crashes in the garbage
collector), so the heavy modules are imported here, once, before any inner run: pytester then leaves them alone.
"""

# optuna: a second import breaks its distribution classes ("Unexpected distribution")
import optuna.storages
import pytest_marl_algorithms.random_policy
import pytest_marl_algorithms.sweep  # noqa: F401
import pytest_marl_scenarios.sar.parallel_env
import pytest_marl_scenarios.sar.replay
import pytest_marl_scenarios.sar.strategies
import pytest_marl_scenarios.sar.torchrl_env  # noqa: F401
import scipy.stats  # noqa: F401
import torch  # noqa: F401
import torchrl.envs  # noqa: F401

# Optuna imports SQLAlchemy and Alembic only when an RDB storage is first made; an in-process inner run (a bad
# --marl-storage URL) would then be the one to import them and pytester would delete them again, leaving Optuna's
# storage module bound to a dead copy ("No such event 'connect' for target QueuePool" in the next test that makes one).
optuna.storages.RDBStorage("sqlite:///:memory:")
