"""The modules that moved into layers keep their old paths (``pytest_marl/moved.py``): the same module object, with a
``DeprecationWarning`` naming the new path; ``pytest_marl.hpo`` is Table 2's regions and forwards the study's names."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from pytest_marl import moved


@pytest.mark.parametrize("old", sorted(moved.MOVED))
def test_an_old_path_is_the_module_at_its_new_path_with_a_warning(old: str) -> None:
    new = importlib.import_module(moved.MOVED[old])
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=rf"{old} moved to {moved.MOVED[old]}; import it from there"):
        module = importlib.import_module(old)
    assert module is new and module.__name__ == moved.MOVED[old]
    assert module.__spec__.name == moved.MOVED[old]  # the real module keeps its own spec


def test_every_new_path_exists_and_no_old_path_is_a_file() -> None:
    package = Path(moved.__file__).parent
    for old, new in moved.MOVED.items():
        assert importlib.util.find_spec(new) is not None, new
        leaf = old.removeprefix("pytest_marl.")
        assert not (package / f"{leaf}.py").exists(), f"{old} is a file again: remove it from MOVED"


def test_a_module_attr_string_of_an_old_path_still_resolves() -> None:
    from pytest_marl.run.hpo.methods import RANDOM
    from pytest_marl.spec import resolve

    sys.modules.pop("pytest_marl.hpo_methods", None)
    with pytest.warns(DeprecationWarning, match="pytest_marl.hpo_methods moved to pytest_marl.run.hpo.methods"):
        assert resolve("pytest_marl.hpo_methods:RANDOM", "an HPO method") is RANDOM


def test_hpo_is_table_2_alone_and_forwards_the_study_with_a_warning() -> None:
    code = (
        "import sys; from pytest_marl import hpo; "
        "assert hpo.suggest_common and hpo.CLIP_RANGE == (0.05, 1.0); "
        "assert 'optuna' not in sys.modules and 'pytest_marl.run.hpo.study' not in sys.modules, sorted(sys.modules)"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    from pytest_marl import hpo
    from pytest_marl.run.hpo.study import run_study

    with pytest.warns(DeprecationWarning, match=r"pytest_marl.hpo.run_study moved to pytest_marl.run.hpo.study"):
        assert hpo.run_study is run_study
    with pytest.raises(AttributeError, match="has no attribute 'nothing'"):
        hpo.nothing  # noqa: B018
