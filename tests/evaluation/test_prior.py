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


def _oracle(model, val, shift):
    """Make the denoiser predict the posterior codes (+ shift) with certainty."""
    batch = next(iter(val.batches(10_000)))
    target = model.encode(batch.past, batch.future, batch.agent_mask)["codes"]
    C = model.vqvae.codebook_size

    def certain(x, t, folded, rep):  # S = 1: the chain's rows are the layout's packed agents
        return torch.nn.functional.one_hot((rep.pack(target) + shift) % C, C).float() * 50.0

    model.denoiser.forward_samples = certain


def test_chain_accuracy_is_one_for_a_certain_prior_and_zero_for_a_wrong_one(tiny_runs):
    from lrvq.evaluation.prior import chain_accuracy

    model, _ = load_forecaster(tiny_runs.root / "prior" / "best.safetensors")
    val = tiny_runs.val
    real = chain_accuracy(model, val, batch_size=10_000)
    assert 0.0 <= real <= 1.0 and real == chain_accuracy(model, val, batch_size=10_000)
    _oracle(model, val, shift=0)
    assert chain_accuracy(model, val, batch_size=10_000) == 1.0
    _oracle(model, val, shift=1)
    assert chain_accuracy(model, val, batch_size=10_000) == 0.0


def test_prior_metrics_with_chain_adds_the_authors_accuracy(tiny_runs):
    model, _ = load_forecaster(tiny_runs.root / "prior" / "best.safetensors")
    out = prior_metrics(model, tiny_runs.val, chain=True)
    assert set(out) == {"loss", "acc", "acc_masked", "acc_chain"} and 0.0 <= out["acc_chain"] <= 1.0


def test_chain_accuracy_measures_the_prior_at_temperature_one(tiny_runs):
    """The authors' measure is of the prior itself: a model set to sample sharper gets the same
    figure as at T = 1, and keeps its own temperature afterwards."""
    from lrvq.evaluation.prior import chain_accuracy

    model, _ = load_forecaster(tiny_runs.root / "prior" / "best.safetensors")
    val = tiny_runs.val
    at_one = chain_accuracy(model, val, batch_size=10_000)
    model.sample_temperature = 0.3
    assert chain_accuracy(model, val, batch_size=10_000) == at_one
    assert model.sample_temperature == 0.3
