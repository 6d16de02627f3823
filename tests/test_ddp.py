"""Distributed training: ``torchrun --nproc_per_node 2`` with the gloo backend on CPU, tiny config."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from prepared_fixture import write_tiny_prepared, write_tiny_prior

from psvnet.checkpoint import load_method

PROJECT = Path(__file__).resolve().parents[1]
SCRIPT = """
import sys
import torch
torch.set_num_threads(1)
from psvnet.train import TrainConfig, train
prepared, prior, out = sys.argv[1:4]
train(TrainConfig(steps=None, prepared=prepared, out=out, prior=prior, epochs=2, batch_size=2, input_size=(24, 80),
                  monitor_frames=0, params={"vertices": 8, "net1_base": 4, "net1_levels": 2, "net2_base": 2,
                                            "gcn_hidden": 8, "gcn_blocks": 1, "freeze_net1_at": 0.5}))
"""


@pytest.mark.slow
def test_torchrun_two_cpu_processes(tmp_path: Path) -> None:
    torchrun = shutil.which("torchrun", path=str(Path(sys.executable).parent)) or shutil.which("torchrun")
    if torchrun is None:
        pytest.skip("torchrun not found next to the Python interpreter")
    prepared = write_tiny_prepared(tmp_path / "p", n_train=8, n_test=1, size=(48, 160))
    prior = write_tiny_prior(prepared, tmp_path / "prior.npy")
    script = tmp_path / "run_ddp.py"
    script.write_text(SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(PROJECT), "OMP_NUM_THREADS": "1"}
    cmd = [torchrun, "--standalone", "--nproc_per_node", "2", str(script), str(prepared), str(prior),
           str(tmp_path / "run")]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["world_size"] == 2
    method, ckpt = load_method(tmp_path / "run" / "model.pt")
    assert ckpt["epoch"] == 2 and len(ckpt["history"]) == 2  # epoch 2 ran with Net-I frozen (DDP rebuilt)
    assert all(torch.isfinite(p).all() for p in method.parameters())
