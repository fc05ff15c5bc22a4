"""Hyperparameter optimisation with Optuna, as in the seed paper (sections 2.6, 4.1.3 and 4.2): Table 2's search
regions (``regions``), the study of one case (``study``), its storage (``storage``), the slots that processes
sharing a study claim (``slots``) and the built-in methods (``methods``)."""
