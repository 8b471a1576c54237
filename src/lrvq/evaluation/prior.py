"""Stage-2 report: how well the code prior predicts the posterior codes of true futures.

Code accuracy comes in two forms: ``acc`` (argmax of the predicted x0 equals the posterior
code, averaged over uniformly drawn diffusion steps) and ``acc_masked`` (the same from fully
masked tokens, i.e. from the context alone: the prior's single best guess of each code; this is
the accuracy of Table 2 as we read it). ``loss`` is the diffusion loss at those steps, the
stage-2 model-selection score. ``acc_chain`` (with ``chain=True``) is the accuracy the authors'
code reports: how often one fully sampled reverse chain (all Psi steps, categorical draws)
reproduces the posterior code; it is lower than ``acc_masked``, which takes the argmax of a
single prediction.
"""

from __future__ import annotations

import torch

from lrvq.data.batch import SceneSet
from lrvq.evaluation.progress import agent_bar
from lrvq.models.lrvq import LRVQ


@torch.no_grad()
def prior_metrics(model: LRVQ, scenes: SceneSet, batch_size: int = 256, seed: int = 0,
                  chain: bool = False, progress: bool = False) -> dict[str, float]:
    """Validation loss and code accuracies, with seeded steps and noise (comparable over time);
    ``chain=True`` adds ``acc_chain`` (a full reverse chain per agent: costlier). ``progress``:
    a bar on stderr for each pass."""
    was = model.training
    model.eval()
    device = next(model.parameters()).device
    gen = torch.Generator(device=device).manual_seed(seed)
    loss_sum = acc_sum = masked_sum = weight_sum = 0.0
    bar = agent_bar(scenes.num_agents, "prior accuracy", progress)
    for batch in scenes.batches(batch_size):
        batch = batch.to(device)
        B, n = batch.num_scenes, float(batch.num_agents)
        t = torch.randint(1, model.diffusion.steps + 1, (B,), generator=gen, device=device)
        out = model(batch, t=t, generator=gen)
        full = torch.full((B,), model.diffusion.steps, dtype=torch.long, device=device)
        masked = model(batch, t=full, generator=gen)
        loss_sum += float(out["loss"]) * n
        acc_sum += float(out["acc"]) * n
        masked_sum += float(masked["acc"]) * n
        weight_sum += n
        bar.update(batch.num_agents)
    bar.close()
    model.train(was)
    w = max(weight_sum, 1.0)
    out = {"loss": loss_sum / w, "acc": acc_sum / w, "acc_masked": masked_sum / w}
    if chain:
        out["acc_chain"] = chain_accuracy(model, scenes, batch_size=batch_size, seed=seed, progress=progress)
    return out


@torch.no_grad()
def chain_accuracy(model: LRVQ, scenes: SceneSet, steps: int | None = None, batch_size: int = 256,
                   seed: int = 0, progress: bool = False) -> float:
    """Fraction of the codes of real agents (every future step) that one sampled reverse chain
    of ``steps`` steps (None: all Psi, the authors' protocol) reproduces exactly. The chain
    samples at temperature 1 and without guidance whatever the model's sampling settings: this
    measures the prior itself, as the authors' code does."""
    was, temperature, guidance = model.training, model.sample_temperature, model.guidance
    model.eval()
    model.sample_temperature, model.guidance = 1.0, 1.0
    device = next(model.parameters()).device
    gen = torch.Generator(device=device).manual_seed(seed)
    hits = total = 0
    bar = agent_bar(scenes.num_agents, "prior accuracy, sampled chains", progress)
    try:
        for batch in scenes.batches(batch_size):
            batch = batch.to(device)
            target = model.encode(batch.past, batch.future, batch.agent_mask)["codes"]  # (B, A, T)
            drawn = model.sample_codes(batch.past, batch.agent_mask, 1, steps or model.diffusion.steps, gen)[0][:, 0]
            real = batch.agent_mask
            hits += int((drawn == target)[real].sum())
            total += int(real.sum()) * target.shape[-1]
            bar.update(batch.num_agents)
    finally:
        bar.close()
        model.train(was)
        model.sample_temperature, model.guidance = temperature, guidance
    return hits / max(total, 1)
