"""Shared test set-up: one torch thread per process, as the suite itself runs (xdist workers must not compete)."""

import torch

torch.set_num_threads(1)
