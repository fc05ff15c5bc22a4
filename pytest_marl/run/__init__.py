"""Running a case: the runner, one training run, the robustness variations, and the HPO study (``run.hpo``)."""
