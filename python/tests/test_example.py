"""The end-to-end example, on a small budget: PyTorch SF-DQN on the Gymnasium reacher → blob →
the blob decides as PyTorch within the certified margin → bit-exact on the M0 under QEMU."""

import json
import os
import subprocess
import sys

from conftest import ROOT


def test_torch_to_blob_to_m0(sf_train, tmp_path):
    out = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, str(ROOT / "python" / "examples" / "torch_sfdqn.py"), "--out", str(out),
         "--steps-per-task", "1500", "--eval-every", "1500", "--eval-episodes", "1",
         "--calib", "512", "--held-out", "256", "--episodes", "2", "--hil", "--sf-train", sf_train],
        capture_output=True, text=True, env={**os.environ, "SF_TRAIN": sf_train},
    )
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    c = s["python_check"]
    assert c["decisions"] == 256 * 8
    assert c["within_2eps"] == 1.0 and c["regret_max"] <= 2 * s["eps_calib"]
    assert c["agreement_margin_over_2eps"] in (None, 1.0)
    assert s["hil"]["board"] == "microbit"
    assert s["hil"]["bit_exact"] and s["hil"]["mismatches"] == 0
    assert s["hil"]["golden_checked"] == 10 * 32 * 2 and s["hil"]["golden_mismatches"] == 0
    assert len(json.loads((out / "returns.json").read_text())) == 4
    assert (out / "reacher-torch.sfb").stat().st_size == s["blob_bytes"]
