"""Training throughput: closed-form rollout vs the step-by-step loop, same model, same batches, same run.

Prints sequences per second (one sequence = one p-step training window, forward + backward + Adam step)
for the default DDK config (K = 16, p = 80, batch 256) on the device torch picks.

    python benchmarks/train.py [--steps 20] [--p 80] [--batch 256] [--device auto]
"""

from __future__ import annotations

import argparse
import time

import torch

from ddk.model import KoopmanNet, ModelConfig
from ddk.train import TrainConfig, pick_device, train_step


def throughput(stepwise: bool, steps: int, p: int, batch: int, device: torch.device, warmup: int = 3) -> float:
    torch.manual_seed(0)
    net = KoopmanNet(ModelConfig(), "ddk").to(device)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    g = torch.Generator().manual_seed(1)
    states = torch.randn(batch, p + 1, 6, generator=g).to(device)
    controls = torch.randn(batch, p, 2, generator=g).to(device)
    w = TrainConfig().weights
    for _ in range(warmup):
        train_step(net, opt, states, controls, w, stepwise=stepwise)
    if device.type == "cuda":
        torch.cuda.synchronize()
    t = time.perf_counter()
    for _ in range(steps):
        train_step(net, opt, states, controls, w, stepwise=stepwise)
    if device.type == "cuda":
        torch.cuda.synchronize()
    return steps * batch / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--p", type=int, default=80)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--device", default="auto")
    a = ap.parse_args()
    device = pick_device(a.device)
    # Interleaved repeats so that load from other processes hits both alike; best of each.
    closed, step = [], []
    for _ in range(3):
        closed.append(throughput(False, a.steps, a.p, a.batch, device))
        step.append(throughput(True, a.steps, a.p, a.batch, device))
    c, s = max(closed), max(step)
    print(f"device {device}, threads {torch.get_num_threads()}, K=16, p={a.p}, batch {a.batch}")
    print(f"closed-form rollout : {c:9.0f} sequences/s")
    print(f"step-by-step rollout: {s:9.0f} sequences/s")
    print(f"ratio closed/stepwise: {c / s:.2f}x")


if __name__ == "__main__":
    main()
