"""The bundled configs sdd.yaml, nba.yaml and nfl.yaml claim the authors' settings: check that they hold
them (paper Sec. 4 "Implementation Details" and ../shared/METHOD.md)."""


import pytest

from lrvq import resources
from lrvq.config import Config

CONFIGS = resources.package_dir() / "configs"  # the bundled configs

# dataset -> (epochs, batch, rank, milestones in epochs, prior epochs, prior lr)
AUTHORS = {
    "sdd": (7000, 256, 8, (1500, 3000, 4000), 3000, 1e-3),
    "nba": (700, 64, 8, (500, 600, 650), 1000, 5e-4),
    "nfl": (700, 32, 4, (500, 600, 650), 700, 5e-4),
}


@pytest.mark.parametrize("name", sorted(AUTHORS))
def test_authors_config_holds_the_papers_settings(name):
    cfg = Config.load(CONFIGS / f"{name}.yaml")
    epochs, batch, rank, milestones, prior_epochs, prior_lr = AUTHORS[name]
    m, t, p = cfg.model, cfg.train, cfg.prior
    assert (m.d_model, m.heads, m.mlp_dim, m.dropout, m.layers) == (64, 8, 128, 0.01, 1)
    assert (m.codebook, m.codebook_size, m.code_dim, m.rank, m.beta) == ("low_rank", 16, 8, rank, 0.25)
    assert m.decoder_context is False  # the paper's G(z_q, Z_q) does not see the past
    assert (t.epochs, t.batch_size, t.lr, tuple(t.betas), t.lr_gamma) == (epochs, batch, 5e-4, (0.5, 0.9), 0.6)
    assert tuple(round(f * epochs) for f in t.lr_milestones) == milestones
    assert t.rotation_deg == 180.0 and p.rotation_deg == 5.0
    assert (p.layers, p.epochs, p.lr, p.steps) == (1, prior_epochs, prior_lr, 100)
    assert (p.aux_weight, p.adaptive_aux) == (1e-3, True)
    assert (p.samples, p.k, p.select) == (200, 20, "kmeans")
