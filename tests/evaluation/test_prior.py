"""The stage-2 report: seeded prior loss and code accuracies."""

import torch

from lrvq.checkpoints import load_forecaster
from lrvq.evaluation.prior import prior_metrics

torch.set_num_threads(1)


def test_prior_metrics_are_deterministic(tiny_runs):
    model, _ = load_forecaster(tiny_runs.root / "prior" / "best.safetensors")
    val = tiny_runs.val
    model.train()
    a, b = prior_metrics(model, val), prior_metrics(model, val)
    assert a == b
    assert set(a) == {"loss", "acc", "acc_masked"}
    assert 0.0 <= a["acc"] <= 1.0 and 0.0 <= a["acc_masked"] <= 1.0 and a["loss"] > 0
    assert model.training  # the mode is restored
    assert prior_metrics(model, val, seed=1) != a  # the seed does fix the steps and noise
