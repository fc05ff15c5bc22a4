"""Learning curves where researchers already read them: ``--marl-logger csv|tensorboard|mlflow|wandb`` writes each
case's training runs, HPO trials and result through torchrl's loggers (``torchrl.record.loggers``), beside the MCAP
log, which stays the record that the gate and the report read.

What goes where, one logger run per case and training run, under ``<run folder>/<logger>/<case>/`` (in a named run,
``--marl-run``, which other processes may share or resume, ``<run folder>/<logger>/<host>-<pid>/<case>/``: each
process its own trials and seeds, so no two ever write one file):

- ``trial-<n>``: HPO trial n's checkpoint evaluations (``eval/<metric>`` against environment steps), its
  hyperparameters, its objective and state when it ends;
- ``retrain-<k>``: the best trial re-trained on fresh seed k, its checkpoint evaluations and its final evaluation's
  means (``final/mean_episode_length``, ``final/mean_episode_reward``: the gate's unit, one training run);
- ``case``: the case's result (every number of its results row) and what the case is (its metadata).

The messages are the case log's own (``core.topics``), handed to ``CaseLoggers.record`` by the same ``record`` call
that writes them into the MCAP log, so the two never disagree. The optional packages are extras (``pip install
'pytest-marl[tensorboard]'``); an unknown name or a missing package is one sentence (``check_loggers``). W&B writes
offline (``wandb sync`` uploads a run later) unless the user sets ``WANDB_MODE``; MLflow writes to a SQLite store in the
run folder unless ``MLFLOW_TRACKING_URI`` is set: nothing is sent anywhere that the user did not configure.
"""

from __future__ import annotations

import importlib.util
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from ..core import topics

LOGGERS: dict[str, str | None] = {"csv": None, "tensorboard": "tensorboard", "mlflow": "mlflow", "wandb": "wandb"}
"""Each ``--marl-logger`` name and the package it needs beyond the suite's own (its extra has the same name)."""


def parse_loggers(values: Iterable[str] | None) -> tuple[str, ...]:
    """The logger names of ``--marl-logger`` (repeated, or comma-separated), in order, each once."""
    names: list[str] = []
    for value in values or ():
        for name in value.split(","):
            name = name.strip().lower()
            if name and name not in names:
                names.append(name)
    return tuple(names)


def check_loggers(names: Iterable[str], option: str = "--marl-logger") -> None:
    """Raise ``ValueError`` with one sentence for an unknown logger name or a logger whose package is missing."""
    for name in names:
        if name not in LOGGERS:
            raise ValueError(
                f"{option} {name!r} is not a logger; choose from {', '.join(LOGGERS)} (several: csv,wandb)"
            )
        package = LOGGERS[name]
        if package is not None and importlib.util.find_spec(package) is None:
            raise ValueError(
                f"{option} {name} needs the {package} package, which is not installed: "
                f"pip install 'pytest-marl[{name}]'"
            )


def _make(name: str, case_id: str, experiment: str, folder: Path) -> Any:
    """One torchrl logger run, ``experiment`` of case ``case_id``, under ``folder`` (``<root>/<logger>/<case>``):
    CSV and TensorBoard a folder per run; MLflow an experiment per case with a run per training run (in a SQLite store
    in ``folder/mlflow.db``); W&B a run per training run, grouped by case (offline, in ``folder``)."""
    from torchrl.record import loggers

    folder.mkdir(parents=True, exist_ok=True)
    if name == "csv":
        return loggers.CSVLogger(exp_name=experiment, log_dir=str(folder))
    if name == "tensorboard":
        return loggers.TensorboardLogger(exp_name=experiment, log_dir=str(folder))
    if name == "mlflow":
        import mlflow

        # a SQLite store per case (MLflow 3 retired the file store; one file per case, so xdist workers never share
        # a database that locks on concurrent writes)
        uri = os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{(folder / 'mlflow.db').resolve()}"
        logger = loggers.MLFlowLogger(exp_name=case_id, tracking_uri=uri)
        mlflow.set_tag("mlflow.runName", experiment)  # the run torchrl's logger started is the active one
        return logger
    if name == "wandb":
        offline = "WANDB_MODE" not in os.environ  # the user's own setting wins; by default nothing leaves the machine
        return loggers.WandbLogger(
            exp_name=f"{case_id}/{experiment}",
            offline=offline,
            save_dir=str(folder),
            project=os.environ.get("WANDB_PROJECT", "pytest-marl"),
            group=case_id,
        )
    raise ValueError(f"unknown logger {name!r}")


def _scalars(values: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """The finite numbers of ``values`` (booleans and text left out), names prefixed."""
    return {
        f"{prefix}{key}": float(value)
        for key, value in values.items()
        if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    }


def _flat(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Hyperparameters as the loggers take them: nested tables flattened (``a.b``), sequences as text."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, Mapping):
            out.update(_flat(value, f"{prefix}{key}."))
        elif isinstance(value, bool | int | float | str) or value is None:
            out[f"{prefix}{key}"] = "None" if value is None else value
        else:
            out[f"{prefix}{key}"] = str(value)
    return out


class CaseLoggers:
    """The ``--marl-logger`` runs of one case: ``record(topic, message)`` takes every message the case log gets and
    writes the ones above through each logger; ``close()`` finishes the runs that need it (MLflow, W&B)."""

    def __init__(self, names: Iterable[str], root: Path, case_id: str, *, process: str | None = None) -> None:
        self.names = tuple(names)
        self.root = Path(root)
        self.case_id = case_id
        self.process = process
        """In a named run (``--marl-run``, which others may share or resume), this process's tag: its runs go under
        ``<logger>/<process>/<case>``, so two processes of one run never write the same file (TensorBoard reads the
        folders below the one it is given)."""
        self._runs: dict[tuple[str, str], Any] = {}
        self._info: dict[str, Any] = {}
        self._active_mlflow: tuple[str, str] | None = None
        """The one MLflow run active in this process (MLflow logs to the active run), if any."""
        self._episodes: dict[int, list[tuple[float, float]]] = {}
        """Re-training seed -> (length, reward) of each final evaluation episode its policy played."""

    def run(self, name: str, experiment: str) -> Any:
        """Logger ``name``'s run ``experiment`` of this case, opened on first use. MLflow logs to its one active run
        per process, so switching to another run ends the active one and resumes (or starts) the other."""
        key = (name, experiment)
        if name == "mlflow" and key != self._active_mlflow:
            import mlflow

            if self._active_mlflow is not None:
                mlflow.end_run()
            if key in self._runs:  # opened before: the same MLflow run again, not a second one of that name
                mlflow.start_run(run_id=self._runs[key].experiment.info.run_id)
            self._active_mlflow = key
        if key not in self._runs:
            folder = self.root / name / (self.process or "") / self.case_id
            self._runs[key] = _make(name, self.case_id, experiment, folder)
        return self._runs[key]

    def _each(self, experiment: str) -> list[Any]:
        return [self.run(name, experiment) for name in self.names]

    def _hparams(self, experiment: str, values: Mapping[str, Any]) -> None:
        flat = _flat(values)
        for name in self.names:
            if name == "mlflow":  # torchrl's MLFlowLogger.log_hparams needs omegaconf: MLflow's own call instead
                import mlflow

                self.run(name, experiment)  # the active run
                mlflow.log_params(flat)
            else:
                self.run(name, experiment).log_hparams(flat)

    def record(self, topic: str, message: Mapping[str, Any]) -> None:
        if not self.names:
            return
        if topic == topics.PROGRESS:
            experiment = (
                f"trial-{message['trial']}" if message.get("phase") == "hpo" else f"retrain-{message['retrain']}"
            )
            step = int(message.get("at", 0))
            for logger in self._each(experiment):
                for key, value in _scalars(message, "eval/").items():
                    if key not in ("eval/at", "eval/trial", "eval/retrain"):
                        logger.log_scalar(key, value, step=step)
        elif topic == topics.TRIAL:
            self._hparams(
                f"trial-{message['number']}", {**message.get("hyperparameters", {}), "state": message.get("state")}
            )
            for logger in self._each(f"trial-{message['number']}"):
                if message.get("value") is not None:
                    logger.log_scalar("trial/objective", float(message["value"]), step=int(message["number"]))
                for key, value in _scalars(message.get("summary", {}), "trial/").items():
                    logger.log_scalar(key, value, step=int(message["number"]))
        elif topic == topics.EPISODE and "retrain" in message:
            self._episodes.setdefault(int(message["retrain"]), []).append((message["length"], message["reward"]))
        elif topic == topics.SUMMARY:
            for index, episodes in sorted(self._episodes.items()):  # each training run's final evaluation: the unit
                for logger in self._each(f"retrain-{index}"):
                    logger.log_scalar("final/mean_episode_length", sum(e[0] for e in episodes) / len(episodes), step=0)
                    logger.log_scalar("final/mean_episode_reward", sum(e[1] for e in episodes) / len(episodes), step=0)
            if self._info:
                self._hparams("case", self._info)
            for logger in self._each("case"):
                for key, value in _scalars(message, "case/").items():
                    logger.log_scalar(key, value, step=0)

    def describe(self, info: Mapping[str, Any]) -> None:
        """What the case is (its log's ``case`` metadata): the ``case`` run's hyperparameters, written with its
        result."""
        self._info = dict(info)

    def close(self) -> None:
        """Finish every run opened: TensorBoard's event files flushed and closed, W&B's and MLflow's runs ended."""
        for (name, _), logger in self._runs.items():
            experiment = getattr(logger, "experiment", None)
            if name == "tensorboard" and experiment is not None:
                experiment.close()
            elif name == "wandb" and experiment is not None:
                experiment.finish()
        if self._active_mlflow is not None:
            import mlflow

            mlflow.end_run()
            self._active_mlflow = None
        self._runs.clear()
