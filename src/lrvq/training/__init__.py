"""Training, and only training: the two stages and the one loop that runs them.

    from lrvq import Config, load_dataset
    from lrvq.training import PriorStage, VQVAEStage, train

    cfg = Config.load("configs/sdd-fast.yaml", ["train.epochs=5"])
    fit, val = load_dataset("sdd", "fit"), load_dataset("sdd", "val")
    s1 = VQVAEStage(cfg, fit.info)
    best = train(s1, s1.settings(), fit, val, "runs/x/vqvae")["best_path"]
    s2 = PriorStage(cfg, fit.info, best)
    train(s2, s2.settings(), fit, val, "runs/x/prior")   # then lrvq.load("runs/x/prior")

Using a trained model needs none of this: :func:`lrvq.load` reads checkpoints through
:mod:`lrvq.checkpoints`.
"""

from lrvq.training.loop import LoopSettings, train
from lrvq.training.prior_stage import PriorStage
from lrvq.training.vqvae_stage import VQVAEStage

__all__ = ["LoopSettings", "PriorStage", "VQVAEStage", "train"]
