#!/usr/bin/env python3
"""Loads handoff's model.safetensors into the PyTorch networks of bench_torch.py (cpu preset
sizes) and compares eval-mode outputs with burn's on the same inputs.

  cargo run --profile dev -p handoff_learn --example torch_parity -- /tmp/handoff_parity
  python3 scripts/check_torch_parity.py /tmp/handoff_parity
"""
import sys
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file

sys.path.insert(0, str(Path(__file__).parent))
from bench_torch import PRESETS, BcPolicy, InverseModel  # noqa: E402


def load(model, path):
    state = load_file(str(path))
    result = model.load_state_dict(state, strict=False)
    missing = [k for k in result.missing_keys if not k.endswith("num_batches_tracked")]
    assert not missing and not result.unexpected_keys, (missing, result.unexpected_keys)
    return model.eval()


def main():
    d = Path(sys.argv[1] if len(sys.argv) > 1 else "/tmp/handoff_parity")
    (fi, si, hi, li), (fb, sb, hb, lb, head) = PRESETS["cpu"]
    idm = load(InverseModel(fi, si, hi, li), d / "idm/model.safetensors")
    x = torch.from_numpy(np.fromfile(d / "idm_input.f32", dtype="<f4").reshape(4, 6, 100, 100))
    want = np.fromfile(d / "idm_output_clamped.f32", dtype="<f4").reshape(4, 4)
    with torch.no_grad():
        got = idm(x).clamp(-1, 1).numpy()
    print("idm max abs diff", np.abs(got - want).max())
    bc = load(BcPolicy(fb, sb, hb, lb, head), d / "bc/model.safetensors")
    x = torch.from_numpy(np.fromfile(d / "bc_input.f32", dtype="<f4").reshape(4, 3, 100, 100))
    want = np.fromfile(d / "bc_mean.f32", dtype="<f4").reshape(4, 4)
    with torch.no_grad():
        got = bc(x, -torch.ones(4, 1))[0].numpy()
    print("bc mean max abs diff", np.abs(got - want).max())


if __name__ == "__main__":
    main()
