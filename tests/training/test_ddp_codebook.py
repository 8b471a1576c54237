"""Under torchrun the ranks' codebooks stay equal: k-means initialisation and dead-code
re-seeding are computed on rank 0 and broadcast (two gloo processes on the CPU)."""

from __future__ import annotations

import os
import socket

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rank(rank: int, world: int, port: int, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=world)
    try:
        for mode in ("kmeans", "reseed"):
            _end_epoch(rank, mode, out)
    finally:
        dist.destroy_process_group()


def _end_epoch(rank: int, mode: str, out: str) -> None:
    from lrvq.training.vqvae_stage import VQVAEStage
    from tests.synthetic import INFO, tiny_config

    overrides = ["model.codebook_init=kmeans"] if mode == "kmeans" else ["model.reseed_dead=true"]
    stage = VQVAEStage(tiny_config(*overrides), INFO)
    C, D = stage.model.codebook_module.weight.shape
    g = torch.Generator().manual_seed(100 + rank)  # each rank sees other latents
    stage._latents = torch.randn(64, D, generator=g) * (rank + 1)
    stage._used = torch.zeros(C, dtype=torch.bool)
    stage._used[rank::2] = True  # together the ranks used every code but the last
    stage._used[-1] = False
    stage._pending_init = mode == "kmeans"
    torch.manual_seed(rank)  # and their global RNGs differ
    before = stage.model.codebook_module.weight.detach().clone()
    stage.end_epoch(stage.model)
    torch.save({"table": stage.model.codebook_module.weight.detach().clone(), "before": before},
               f"{out}/{mode}_rank{rank}.pt")


def test_codebook_init_and_reseeding_are_equal_on_every_rank(tmp_path):
    pytest.importorskip("sklearn")
    mp.spawn(_rank, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True)
    for mode in ("kmeans", "reseed"):
        r0, r1 = (torch.load(tmp_path / f"{mode}_rank{r}.pt") for r in (0, 1))
        assert torch.equal(r0["table"], r1["table"]), mode
        changed = (r0["table"] != r0["before"]).any(1)
        if mode == "kmeans":
            assert changed.all()
        else:  # only the code that no rank used was moved
            assert changed.tolist() == [False] * (len(changed) - 1) + [True]
