"""Data-parallel training of both stages under torchrun (2 CPU processes, gloo) keeps the ranks in step."""

import os
import subprocess
import sys
from pathlib import Path

import torch
from safetensors.torch import load_file

ROOT = Path(__file__).resolve().parents[2]


def test_two_process_torchrun_keeps_parameters_identical(tmp_path):
    # this tree's sources first, whatever copy of lrvq the interpreter has installed
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "src"), str(ROOT)]), OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           str(ROOT / "tests" / "training" / "ddp_worker.py"), str(tmp_path)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for stage, epochs in (("vqvae", 2), ("prior", 1)):
        a = load_file(tmp_path / f"{stage}_rank0.safetensors")
        b = load_file(tmp_path / f"{stage}_rank1.safetensors")
        assert a.keys() == b.keys()
        for k in a:
            assert torch.equal(a[k], b[k]), (stage, k)
        # rank 0 alone wrote the run's files
        assert (tmp_path / stage / "last.safetensors").exists()
        assert len((tmp_path / stage / "log.jsonl").read_text().splitlines()) == epochs
