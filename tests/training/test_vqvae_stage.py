"""Stage 1's schedules and codebook care (lambda_xi hold and ramp, VQ weight, dead codes)."""

import pytest
import torch

from lrvq.training.vqvae_stage import VQVAEStage
from tests.synthetic import INFO, scenes, tiny_config


def test_lambda_xi_is_held_at_zero_then_ramps_to_one():
    stage = VQVAEStage(tiny_config("model.lambda_hold=0.3", "model.lambda_ramp=0.4"), INFO)
    assert stage.lambda_at(0.0) == 0.0 and stage.lambda_at(0.3) == 0.0
    assert stage.lambda_at(0.5) == pytest.approx(0.5)
    assert stage.lambda_at(0.7) == pytest.approx(1.0) and stage.lambda_at(1.0) == 1.0


def test_vq_weight_ramps_linearly():
    stage = VQVAEStage(tiny_config("model.vq_warmup=0.5"), INFO)
    assert [stage.vq_weight_at(p) for p in (0.0, 0.25, 0.5, 0.9)] == [0.0, 0.5, 1.0, 1.0]
    assert VQVAEStage(tiny_config(), INFO).vq_weight_at(0.0) == 1.0


def test_dead_codewords_are_moved_onto_latents_and_used_ones_kept():
    stage = VQVAEStage(tiny_config("model.reseed_dead=true", "model.codebook=static", "model.static_l2=false"), INFO)
    with torch.no_grad():
        stage.model.codebook_module.weight[:2] = 1e4  # far from every latent: never chosen
    batch = scenes(6).scenes
    stage.train_loss(stage.model, batch, progress=0.5)
    used = stage._used.clone()
    table = stage.model.codebook_module.weight
    before = table.detach().clone()
    stage.end_epoch(stage.model)
    z = stage._latents
    assert not used[:2].any()
    for row in (~used).nonzero().flatten():
        assert any(torch.equal(table[row], z[i]) for i in range(len(z)))  # moved onto a latent
    assert torch.equal(table[used], before[used])
    assert stage._used is None  # usage is counted afresh each epoch


def test_kmeans_init_places_codewords_at_latent_clusters():
    stage = VQVAEStage(tiny_config("model.codebook_init=kmeans", "model.codebook_size=4"), INFO)
    stage.train_loss(stage.model, scenes(20).scenes, progress=0.0)
    stage.end_epoch(stage.model)
    table, z = stage.model.codebook_module.weight.detach(), stage._latents
    # every latent is closer to its nearest codeword than to the mean latent, on average
    nearest = torch.cdist(z, table).min(1).values.mean()
    assert nearest < (z - z.mean(0)).norm(dim=1).mean()


def test_a_run_started_from_trained_weights_keeps_them_and_skips_the_fresh_model_schedules(tmp_path):
    """``init``: the VQ-VAE starts as the trained one (not the seed's random weights), lambda_xi
    is the trained model's from the first step, the VQ weight is full and k-means leaves the
    trained codebook alone."""
    from lrvq.checkpoints import write_tensors

    cfg = ("model.codebook_init=kmeans", "model.codebook_size=4", "model.lambda_hold=0.3", "model.vq_warmup=0.5")
    trained = VQVAEStage(tiny_config(*cfg, "train.seed=7"), INFO)
    path = tmp_path / "s1.safetensors"
    write_tensors(path, {f"model.{k}": v for k, v in trained.model.state_dict().items()},
                  {**trained.meta(), "lambda_xi": 1.0})
    fresh = VQVAEStage(tiny_config(*cfg), INFO)
    warm = VQVAEStage(tiny_config(*cfg), INFO, init=path)
    same = lambda a, b: all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))  # noqa: E731
    assert same(warm.model, trained.model) and not same(fresh.model, trained.model)
    assert (fresh.lambda_at(0.0), warm.lambda_at(0.0)) == (0.0, 1.0)
    assert (fresh.vq_weight_at(0.0), warm.vq_weight_at(0.0)) == (0.0, 1.0)
    table = warm.model.codebook_module.weight.detach().clone()
    warm.train_loss(warm.model, scenes(20).scenes, progress=0.0)
    warm.end_epoch(warm.model)
    assert torch.equal(warm.model.codebook_module.weight, table) and warm.meta()["init"] == str(path)
    with pytest.raises(ValueError, match="do not fit the model"):  # another architecture: a clear error
        VQVAEStage(tiny_config(*cfg, "model.d_model=24", "model.mlp_dim=48"), INFO, init=path)
