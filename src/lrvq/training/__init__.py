"""Training, and only training: the three stages and the one loop that runs them.

    from lrvq import Config, load_dataset
    from lrvq.training import PriorStage, VQVAEStage, train

    cfg = Config.load("configs/sdd-fast.yaml", ["train.epochs=5"])
    fit, val = load_dataset("sdd", "fit"), load_dataset("sdd", "val")
    s1 = VQVAEStage(cfg, fit.info)
    best = train(s1, s1.settings(), fit, val, "runs/x/vqvae")["best_path"]
    s2 = PriorStage(cfg, fit.info, best)
    train(s2, s2.settings(), fit, val, "runs/x/prior")   # then lrvq.load("runs/x/prior")
    s3 = ReducerStage(cfg, "runs/x/prior/best.safetensors")   # optional: the learned N -> K
    fit3, val3 = s3.prepare(fit, val, "runs/x/reducer")         # draws the guesses it learns from
    train(s3, s3.settings(), fit3, val3, "runs/x/reducer")     # --select learned

Using a trained model needs none of this: :func:`lrvq.load` reads checkpoints through
:mod:`lrvq.checkpoints`.
"""

from lrvq.training.loop import LoopSettings, train
from lrvq.training.prior_stage import PriorStage
from lrvq.training.reducer_stage import ReducerStage
from lrvq.training.vqvae_stage import VQVAEStage

__all__ = ["LoopSettings", "PriorStage", "ReducerStage", "VQVAEStage", "train"]
