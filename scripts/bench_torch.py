#!/usr/bin/env python3
"""PyTorch side-by-side of crates/handoff_learn/benches/train_speed.rs.

Builds the SAME two networks as handoff_learn (paper sizes from configs/*/paper.toml, or the cpu
presets): conv(k3, p0, strides [2,1,1,1]) + BatchNorm(momentum 0.1) + ReLU blocks, two
feed-forward layers with BatchNorm + ReLU, the inverse model's linear output (L1 loss) and the
policy's grasp-state concat + two 64-wide head layers + Gaussian (mean, clamped log-std, NLL).
Adam with eps 1e-8. Times forward+backward+Adam at batch 64 (--batch) (fp32, CPU) and batch-1 policy
inference. Random-shift augmentation is not timed on either side's critical path here: the
handoff bench includes its batch preparation (mask, shift, normalize), this one includes a
torch replicate-pad + crop of the batch, so both time a full training step.

Usage: bench_torch.py [--steps N] [--preset paper|cpu|both] [--threads N]
"""
import argparse
import math
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

PRESETS = {
    # preset: (idm filters, strides, hidden, latent), (bc filters, strides, hidden, latent, head)
    "paper": ((128, [2, 1, 1, 1], 200, 200), (32, [2, 1, 1, 1], 50, 50, 64)),
    "cpu": ((16, [2, 2, 1, 1], 64, 64), (16, [2, 2, 1, 1], 50, 50, 64)),
}
LOG_STD_RANGE = (-5.0, 2.0)


def conv_out(n, strides):
    for s in strides:
        n = (n - 3) // s + 1
    return n


class Encoder(nn.Module):
    def __init__(self, in_channels, filters, strides, hidden, latent, size=100):
        super().__init__()
        self.convs = nn.ModuleList()
        self.conv_norms = nn.ModuleList()
        c = in_channels
        for s in strides:
            self.convs.append(nn.Conv2d(c, filters, 3, stride=s, padding=0))
            self.conv_norms.append(nn.BatchNorm2d(filters, momentum=0.1))
            c = filters
        flat = filters * conv_out(size, strides) ** 2
        self.fc1 = nn.Linear(flat, hidden)
        self.fc1_norm = nn.BatchNorm1d(hidden, momentum=0.1)
        self.fc2 = nn.Linear(hidden, latent)
        self.fc2_norm = nn.BatchNorm1d(latent, momentum=0.1)

    def forward(self, x):
        for conv, norm in zip(self.convs, self.conv_norms):
            x = F.relu(norm(conv(x)))
        x = x.flatten(1)
        x = F.relu(self.fc1_norm(self.fc1(x)))
        return F.relu(self.fc2_norm(self.fc2(x)))


class InverseModel(nn.Module):
    def __init__(self, filters, strides, hidden, latent, action_dim=4):
        super().__init__()
        self.encoder = Encoder(6, filters, strides, hidden, latent)
        self.output = nn.Linear(latent, action_dim)

    def forward(self, pairs):
        return self.output(self.encoder(pairs))


class BcPolicy(nn.Module):
    def __init__(self, filters, strides, hidden, latent, head, action_dim=4, grasp_state=True):
        super().__init__()
        self.encoder = Encoder(3, filters, strides, hidden, latent)
        self.grasp_state = grasp_state
        self.head1 = nn.Linear(latent + int(grasp_state), head)
        self.head1_norm = nn.BatchNorm1d(head, momentum=0.1)
        self.head2 = nn.Linear(head, head)
        self.head2_norm = nn.BatchNorm1d(head, momentum=0.1)
        self.output = nn.Linear(head, 2 * action_dim)
        self.action_dim = action_dim

    def forward(self, images, grasp):
        x = self.encoder(images)
        if self.grasp_state:
            x = torch.cat([x, grasp], 1)
        x = F.relu(self.head1_norm(self.head1(x)))
        x = F.relu(self.head2_norm(self.head2(x)))
        out = self.output(x)
        mean, log_std = out[:, : self.action_dim], out[:, self.action_dim :]
        return mean, log_std.clamp(*LOG_STD_RANGE)


def nll(mean, log_std, actions):
    z = (actions - mean) / log_std.exp()
    return (0.5 * z * z + log_std + 0.5 * math.log(2 * math.pi)).sum(1).mean()


def random_shift(x, pad=4):
    b, _, h, w = x.shape
    padded = F.pad(x, (pad, pad, pad, pad), mode="replicate")
    out = torch.empty_like(x)
    offsets = torch.randint(0, 2 * pad + 1, (b, 2))
    for i in range(b):
        dx, dy = offsets[i].tolist()
        out[i] = padded[i, :, dy : dy + h, dx : dx + w]
    return out


def time_train(model, make_loss, steps, batch):
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, eps=1e-8)
    model.train()

    def step():
        opt.zero_grad(set_to_none=True)
        loss = make_loss()
        loss.backward()
        opt.step()

    step()  # warm-up
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return steps * batch / (time.perf_counter() - start)


def bench(preset, steps, batch):
    (fi, si, hi, li), (fb, sb, hb, lb, head) = PRESETS[preset]
    frames = torch.randint(0, 256, (batch + 1, 3, 100, 100), dtype=torch.uint8)
    mask_rows = round(0.36 * 100)

    def prep(x):
        x = x.float() / 255.0 - 0.5
        x[:, :, :mask_rows] = -0.5
        return random_shift(x)

    actions = torch.tensor([[0.1, -0.2, 0.3, 1.0]]).repeat(batch, 1)
    idm = InverseModel(fi, si, hi, li)
    rate = time_train(idm, lambda: (idm(prep(torch.cat([frames[:-1], frames[1:]], 1))) - actions).abs().mean(), steps, batch)
    print(f"torch {preset} idm train samples_per_s {rate:.2f}")

    bc = BcPolicy(fb, sb, hb, lb, head)
    grasp = torch.ones(batch, 1)
    rate = time_train(bc, lambda: nll(*bc(prep(frames[:-1]), grasp), actions), steps, batch)
    print(f"torch {preset} bc train samples_per_s {rate:.2f}")

    bc.eval()
    with torch.no_grad():
        one, g1 = frames[:1], grasp[:1]
        bc(prep(one), g1)
        n = 20
        start = time.perf_counter()
        for _ in range(n):
            bc((one.float() / 255.0 - 0.5), g1)
        print(f"torch {preset} bc infer_batch1_ms {(time.perf_counter() - start) * 1000 / n:.2f}")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=3)
    p.add_argument("--preset", default="both", choices=["paper", "cpu", "both"])
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--threads", type=int, default=0, help="torch.set_num_threads (0: torch default)")
    a = p.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    print(f"# torch {torch.__version__}, threads {torch.get_num_threads()}")
    for preset in (["cpu", "paper"] if a.preset == "both" else [a.preset]):
        bench(preset, a.steps, a.batch)


if __name__ == "__main__":
    main()
