"""Stage-1 report: how well the VQ-VAE reconstructs true futures, and how it uses its codebook.

Reconstruction: the true future is encoded, quantised and decoded (the past conditions every
part). ADE is the mean L2 over all future steps, FDE the L2 at the last step, both averaged
over all real agents of the split, in the dataset's unit. Codebook use is measured over every
step of every real agent: perplexity = exp(entropy of code frequencies), usage = fraction of
the C codewords chosen at least once.
"""

from __future__ import annotations

import torch

from lrvq.data.batch import SceneSet
from lrvq.evaluation.progress import agent_bar
from lrvq.models.codebooks import codebook_usage


@torch.no_grad()
def reconstruction_metrics(model, scenes: SceneSet, lambda_xi: float, batch_size: int = 512,
                           progress: bool = False) -> dict[str, float]:
    """``progress``: a bar on stderr (agents), so a long report is never silent."""
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    ade_sum = fde_sum = 0.0
    n = 0
    all_codes = []
    bar = agent_bar(scenes.num_agents, "reconstruction report", progress)
    for batch in scenes.batches(batch_size):
        batch = batch.to(device)
        out = model(batch, lambda_xi)
        err = (out["recon"] - batch.future).norm(dim=-1)  # (B, A, T)
        m = batch.agent_mask
        ade_sum += float(err.mean(-1)[m].sum())
        fde_sum += float(err[..., -1][m].sum())
        n += int(m.sum())
        all_codes.append(out["codes"][m].cpu())
        bar.update(int(m.sum()))
    bar.close()
    model.train(was_training)
    usage = codebook_usage(torch.cat(all_codes), None, model.codebook_size)
    return {
        "recon_ade": ade_sum / max(n, 1),
        "recon_fde": fde_sum / max(n, 1),
        "perplexity": float(usage["perplexity"]),
        "usage": float(usage["usage"]),
        "num_agents": n,
    }
