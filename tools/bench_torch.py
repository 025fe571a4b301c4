#!/usr/bin/env python3
"""PyTorch side of `bedpose bench convnet`: the paper's net (original-method.md §4.1, direct head),
one training step at batch B (forward, loss, backward, Adam lr 2e-5 wd 5e-4) and one frame's
V-pass MC dropout (the frame replicated V times, dropout on, §4.5). Prints JSON, milliseconds."""
import argparse, json, time
import torch
import torch.nn as nn

ap = argparse.ArgumentParser()
ap.add_argument("--steps", type=int, default=3)
ap.add_argument("--batch", type=int, default=128)
ap.add_argument("--passes", type=int, default=25)
ap.add_argument("--mc-reps", type=int, default=5)
ap.add_argument("--threads", type=int, default=0)
a = ap.parse_args()
if a.threads > 0:
    torch.set_num_threads(a.threads)
torch.manual_seed(0)

net = nn.Sequential(
    nn.Conv2d(3, 64, 7, stride=2, padding=3), nn.ReLU(), nn.Dropout(0.1),
    nn.MaxPool2d(3, stride=2),
    nn.Conv2d(64, 64, 3), nn.ReLU(), nn.Dropout(0.1),
    nn.Conv2d(64, 128, 3), nn.ReLU(), nn.Dropout(0.1),
    nn.Conv2d(128, 128, 3), nn.ReLU(), nn.Dropout(0.1),
    nn.Flatten(), nn.Linear(22400, 30),
)
opt = torch.optim.Adam(net.parameters(), lr=2e-5, weight_decay=5e-4)
x = torch.rand(a.batch, 3, 128, 54) * 50
y = torch.rand(a.batch, 10, 3) * 1.5
off = torch.tensor([0.6, 1.3, 0.1]).repeat(10)

def median(v):
    v = sorted(v)
    return v[len(v) // 2]

net.train()
times = []
for s in range(a.steps + 1):
    t0 = time.perf_counter()
    opt.zero_grad()
    out = (net(x) + off).reshape(-1, 10, 3)
    loss = (out - y).pow(2).sum(2).sqrt().sum(1).mean()
    loss.backward()
    opt.step()
    _ = float(net[0].weight.detach()[0, 0, 0, 0])
    if s > 0:
        times.append((time.perf_counter() - t0) * 1000)

x1 = torch.rand(1, 3, 128, 54) * 50
mc = []
with torch.no_grad():
    for r in range(a.mc_reps + 1):
        t0 = time.perf_counter()
        out = (net(x1.repeat(a.passes, 1, 1, 1)) + off).reshape(-1, 10, 3) * 1000
        m = out.mean(0)
        sd = out.std(0, unbiased=False).norm(dim=1)
        _ = float(m[0, 0]) + float(sd[0])
        if r > 0:
            mc.append((time.perf_counter() - t0) * 1000)

print(json.dumps({"train_step_ms": median(times), "mc_ms": median(mc), "threads": torch.get_num_threads(), "torch": torch.__version__}))
