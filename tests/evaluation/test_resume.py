"""Resumable evaluation (lrvq.evaluation.resume): a run killed after some batches and started
again with its progress file ends with exactly the numbers of an uninterrupted run, scores only
the batches it had not, and refuses a progress file of another evaluation."""

import copy

import pytest
import torch

import lrvq
from lrvq.evaluation.baselines import SampledConstantVelocity
from lrvq.evaluation.report import evaluate_predictor
from lrvq.evaluation.resume import weights_digest
from lrvq.models.lrvq import ForecastPredictor
from tests.synthetic import scenes

torch.set_num_threads(1)
SMALL = dict(k=4, samples=8, steps=2)


class Killed(RuntimeError):
    pass


class Dies:
    """A predictor that forwards to ``inner`` and dies at batch ``at`` (counting every call)."""

    def __init__(self, inner, at=None):
        self.inner, self.at, self.calls = inner, at, 0
        self.name, self.coherent = inner.name, getattr(inner, "coherent", False)

    def predict(self, batch, k, generator=None):
        self.calls += 1
        if self.calls == self.at:
            raise Killed
        return self.inner.predict(batch, k, generator=generator)


@pytest.fixture(scope="module")
def eth():
    return lrvq.load("ethucy-eth")


def test_a_killed_forecaster_run_resumes_to_the_uninterrupted_numbers(eth, tmp_path, monkeypatch):
    sset = scenes(12)
    whole = lrvq.evaluate_selections(eth, sset, selects=("kmeans", "uniform"), batch_size=3, **SMALL)

    real = ForecastPredictor.predict_modes
    calls = []

    def dies_at_third(self, batch, k, generator=None):
        calls.append(len(batch.scene_ids))
        if len(calls) == 3:
            raise Killed
        return real(self, batch, k, generator)

    progress = tmp_path / "p.pt"
    monkeypatch.setattr(ForecastPredictor, "predict_modes", dies_at_third)
    with pytest.raises(Killed):
        lrvq.evaluate_selections(eth, sset, selects=("kmeans", "uniform"), batch_size=3, resume=progress, **SMALL)
    assert progress.exists() and len(calls) == 3
    calls.clear()
    monkeypatch.setattr(ForecastPredictor, "predict_modes", lambda self, *a: (calls.append(1), real(self, *a))[1])
    resumed = lrvq.evaluate_selections(eth, sset, selects=("kmeans", "uniform"), batch_size=3, resume=progress,
                                       **SMALL)
    assert len(calls) == 2  # 12 scenes in batches of 3: batches 3 and 4 only
    for a, b in zip(whole, resumed):
        assert b.horizons == a.horizons  # same machine, per-scene generators: exactly equal
        assert (b.num_agents, b.num_scenes) == (a.num_agents, a.num_scenes) == (sset.num_agents, 12)
        assert b.extra["resumed"]["from_batch"] == 2 and "resumed" not in a.extra
    assert progress.exists()  # the caller removes it once the results are saved


def test_a_batch_order_generator_is_restored_with_the_sums(tmp_path):
    sset = scenes(10)
    cv = SampledConstantVelocity(0.3, 0.3)
    whole = evaluate_predictor(cv, sset, 5, batch_size=2, seed=7, progress=False)
    progress = tmp_path / "p.pt"
    with pytest.raises(Killed):
        evaluate_predictor(Dies(cv, at=4), sset, 5, batch_size=2, seed=7, progress=False, resume=progress)
    rest = Dies(cv)
    resumed = evaluate_predictor(rest, sset, 5, batch_size=2, seed=7, progress=False, resume=progress)
    assert rest.calls == 2 and resumed["horizons"] == whole["horizons"]
    again = evaluate_predictor(Dies(cv, at=1), sset, 5, batch_size=2, seed=7, progress=False, resume=progress)
    assert again["horizons"] == whole["horizons"]  # a finished file: nothing left to predict


def test_a_progress_file_of_another_evaluation_is_refused(eth, tmp_path):
    sset = scenes(6)
    progress = tmp_path / "p.pt"
    lrvq.evaluate(eth, sset, batch_size=3, resume=progress, **SMALL)
    with pytest.raises(ValueError, match=r"p\.pt: progress of another evaluation \(extra\.params: .*'steps': 2.*'steps': 3"):
        lrvq.evaluate(eth, sset, batch_size=3, resume=progress, **{**SMALL, "steps": 3})
    with pytest.raises(ValueError, match=r"another evaluation \(seed"):
        lrvq.evaluate(eth, sset, batch_size=3, seed=1, resume=progress, **SMALL)
    with pytest.raises(ValueError, match=r"another evaluation \(scenes"):
        lrvq.evaluate(eth, sset.subset([0, 2, 1, 3, 4, 5]), batch_size=3, resume=progress, **SMALL)
    with pytest.raises(ValueError, match=r"another evaluation \(scenes"):  # same ids, other tracks
        lrvq.evaluate(eth, scenes(6, seed=1), batch_size=3, resume=progress, **SMALL)
    other = copy.deepcopy(eth)
    with torch.no_grad():
        next(other.model.parameters()).add_(1e-3)
    with pytest.raises(ValueError, match=r"another evaluation \(weights"):
        lrvq.evaluate(other, sset, batch_size=3, resume=progress, **SMALL)
    progress.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not an lrvq evaluation progress file"):
        lrvq.evaluate(eth, sset, batch_size=3, resume=progress, **SMALL)


def test_weights_digest_sees_every_change():
    net = torch.nn.Linear(3, 2)
    d = weights_digest(net)
    assert d == weights_digest(copy.deepcopy(net))
    with torch.no_grad():
        net.bias[1] += 1e-6
    assert weights_digest(net) != d
