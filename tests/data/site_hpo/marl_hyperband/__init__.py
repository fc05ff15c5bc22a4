"""A third-party HPO method package, as a user would write one: Optuna's TPE with its Hyperband pruner.

"Installed" by the ``marl_hyperband-0.1.dist-info`` folder beside it, whose ``entry_points.txt`` registers
``HYPERBAND`` in the ``pytest_marl.hpo_methods`` group. Tests put this folder on sys.path.
"""

from pytest_marl.spec import HpoMethodSpec

HYPERBAND = HpoMethodSpec(
    name="hyperband",
    sampler="marl_hyperband:tpe",
    pruner="marl_hyperband:hyperband",
    description="third-party test method: TPE with Optuna's HyperbandPruner",
    label="Hyperband",
)

MADE = []
"""What the suite built through this spec (the sampler and the pruner), for the tests."""


def tpe(seed):
    import optuna

    MADE.append("sampler")
    return optuna.samplers.TPESampler(seed=seed)


def hyperband():
    import optuna

    MADE.append("pruner")
    return optuna.pruners.HyperbandPruner(min_resource=1, max_resource=60, reduction_factor=2)
