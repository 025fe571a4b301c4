#!/usr/bin/env python3
"""PyTorch side of `bedpose bench convnet`: the paper's net (docs/original-code.md §4.1, direct head),
one training step at batch B (forward, loss, backward, Adam lr 2e-5 wd 5e-4) and one frame's
V-pass MC dropout (the frame replicated V times, dropout on, §4.5). Prints JSON, milliseconds.

--profile adds "profile": [[piece, ms], ...] with the same pieces and names as
`bedpose bench convnet --profile` (src/bench/convnet.rs): the real step split
(upload/download/masks have no PyTorch counterpart and are left out) and forward/backward of
each layer alone at the step's shapes, the backward on sum(y * g) for a fixed random g."""
import argparse, json, time
import torch
import torch.nn as nn

ap = argparse.ArgumentParser()
ap.add_argument("--steps", type=int, default=3)
ap.add_argument("--batch", type=int, default=128)
ap.add_argument("--passes", type=int, default=25)
ap.add_argument("--mc-reps", type=int, default=5)
ap.add_argument("--threads", type=int, default=0)
ap.add_argument("--profile", action="store_true")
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


def ms(t0):
    return (time.perf_counter() - t0) * 1000


def profile():
    import torch.nn.functional as F
    rows = []
    tf, tb, ta = [], [], []
    net.train()
    for s in range(a.steps + 1):
        opt.zero_grad()
        t0 = time.perf_counter()
        out = (net(x) + off).reshape(-1, 10, 3)
        loss = (out - y).pow(2).sum(2).sqrt().sum(1).mean()
        _ = float(loss.detach())
        f = ms(t0)
        t0 = time.perf_counter()
        loss.backward()
        _ = float(net[0].bias.grad[0])
        b = ms(t0)
        t0 = time.perf_counter()
        opt.step()
        _ = float(net[0].weight.detach()[0, 0, 0, 0])
        ad = ms(t0)
        if s > 0:
            tf.append(f); tb.append(b); ta.append(ad)
    rows += [["step: forward + loss (with masks)", median(tf)], ["step: backward", median(tb)],
             ["step: adam update (host)", median(ta)]]

    def fwd_bwd(name, fwd, g):
        f_, b_ = [], []
        for r in range(a.steps + 1):
            t0 = time.perf_counter()
            yv, sync = fwd()
            _ = float(yv.reshape(-1)[0])
            f = ms(t0)
            loss = (yv * g).sum()
            t0 = time.perf_counter()
            loss.backward()
            _ = float(sync.grad.reshape(-1)[0])
            b = ms(t0)
            if r > 0:
                f_.append(f); b_.append(b)
        rows.append([name + " fwd", median(f_)])
        rows.append([name + " bwd", median(b_)])

    convs = [net[0], net[4], net[7], net[10]]
    with torch.no_grad():
        a1 = F.relu(convs[0](x))
        a1p = F.max_pool2d(a1, 3, 2)
        a2 = F.relu(convs[1](a1p))
        a3 = F.relu(convs[2](a2))
        a4 = F.relu(convs[3](a3))
    spec = [("conv1 7x7/2 3->64", 0, x, a1, 2, 3, False), ("conv2 3x3 64->64", 1, a1p, a2, 1, 0, True),
            ("conv3 3x3 64->128", 2, a2, a3, 1, 0, True), ("conv4 3x3 128->128", 3, a3, a4, 1, 0, True)]
    for name, i, xin, ao, st, pad, xg in spec:
        g = torch.rand_like(ao) * 2 - 1

        def fwd(i=i, xin=xin, st=st, pad=pad, xg=xg):
            xi = xin.clone().requires_grad_(xg)
            wt = convs[i].weight.detach().clone().requires_grad_(True)
            bt = convs[i].bias.detach().clone().requires_grad_(True)
            return F.conv2d(xi, wt, bt, stride=st, padding=pad), wt
        fwd_bwd(name, fwd, g)

    g = torch.rand_like(a1p) * 2 - 1

    def fpool():
        xi = a1.clone().requires_grad_(True)
        return F.max_pool2d(xi, 3, 2), xi
    fwd_bwd("maxpool 3x3/2", fpool, g)
    m = (torch.rand_like(a1) >= 0.1).float() / 0.9
    g = torch.rand_like(a1) * 2 - 1

    def frelu():
        xi = a1.clone().requires_grad_(True)
        return F.relu(xi) * m, xi
    fwd_bwd("relu+dropout (conv1 out)", frelu, g)
    flat = a4.flatten(1)
    lin = net[14]
    g = torch.rand(a.batch, 30) * 2 - 1

    def flin():
        xi = flat.clone().requires_grad_(True)
        wt = lin.weight.detach().clone().requires_grad_(True)
        bt = lin.bias.detach().clone().requires_grad_(True)
        return F.linear(xi, wt, bt), wt
    fwd_bwd("linear 22400->30", flin, g)
    return rows


res = {"train_step_ms": median(times), "mc_ms": median(mc), "threads": torch.get_num_threads(), "torch": torch.__version__}
if a.profile:
    res["profile"] = profile()
print(json.dumps(res))
