"""What a case's numbers mean: baselines kept as JSON, the gate that compares a run with them, the ranking of
learners and the paper-style report. Reads ``core`` and the case logs; runs nothing."""
