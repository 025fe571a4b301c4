#!/usr/bin/env python3
"""A PyTorch model from outside bedpose, with the same contract as ridge_numpy.py
(docs/external.md): read $BEDPOSE_TRAIN / $BEDPOSE_TEST, write $BEDPOSE_PREDICTIONS.

A small ConvNet on the pressure image (plus the bed angle) regressing the ten markers, trained
with Adam on the fold's training frames. Documented, not run by CI (which installs no PyTorch).
"""

import argparse
import os
import sys

import numpy as np
import torch
from torch import nn


class Net(nn.Module):
    def __init__(self, rows, cols):
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(1, 32, 5, padding=2), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(32, 64, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Flatten(),
        )
        n = 64 * (rows // 4) * (cols // 4)
        self.head = nn.Sequential(nn.Dropout(0.1), nn.Linear(n + 1, 256), nn.ReLU(), nn.Linear(256, 30))

    def forward(self, image, angle):
        return self.head(torch.cat([self.conv(image), angle], dim=1))


def tensors(z):
    image = torch.from_numpy(z["pressure"].astype(np.float32) / 100.0).unsqueeze(1)
    angle = torch.from_numpy(z["bed_angle_deg"].astype(np.float32) / 90.0).unsqueeze(1)
    return image, angle


def main(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--lr", type=float, default=1e-3)
    args = ap.parse_args(argv)
    torch.manual_seed(int(os.environ.get("BEDPOSE_SEED", "0")))
    torch.set_num_threads(int(os.environ.get("BEDPOSE_THREADS", "1")))
    train, test = np.load(os.environ["BEDPOSE_TRAIN"]), np.load(os.environ["BEDPOSE_TEST"])
    with open(os.path.join(os.environ["BEDPOSE_FOLD_DIR"], "joints.txt")) as f:
        joints = [line.strip() for line in f if line.strip()]
    x, a = tensors(train)
    y = torch.from_numpy(train["markers_m"].reshape(len(x), -1).astype(np.float32))
    net = Net(x.shape[2], x.shape[3])
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    for epoch in range(args.epochs):
        perm = torch.randperm(len(x))
        total = 0.0
        for k in range(0, len(x), args.batch):
            i = perm[k:k + args.batch]
            loss = nn.functional.l1_loss(net(x[i], a[i]), y[i])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss) * len(i)
        print(f"epoch {epoch + 1}: L1 {total / len(x):.4f} m", flush=True)
    net.eval()
    xt, at = tensors(test)
    with torch.no_grad():
        pred = (net(xt, at).numpy().astype(np.float64) * 1000.0).reshape(len(xt), len(joints), 3)
    out = os.environ["BEDPOSE_PREDICTIONS"]
    with open(out + ".tmp", "w") as f:
        f.write("participant,frame,joint,pred_x_mm,pred_y_mm,pred_z_mm\n")
        for n in range(len(pred)):
            for j, name in enumerate(joints):
                v = ",".join(repr(float(c)) for c in pred[n, j])
                f.write(f"{int(test['participant'][n])},{int(test['frame'][n])},{name},{v}\n")
    os.replace(out + ".tmp", out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
