#!/usr/bin/env python3
"""A model from outside bedpose, run by it once per fold (`kind = "command"`).

Ridge regression from a 2x2-downsampled pressure image and the bed angle to the ten markers,
in numpy only. It follows the contract of docs/external.md:

- reads $BEDPOSE_TRAIN and $BEDPOSE_TEST (NPZ: `pressure` N x rows x cols in sensor units,
  `bed_angle_deg`, `participant`, `frame`, `posture`; training also `markers_m`, N x 10 x 3 in
  metres) and $BEDPOSE_FOLD_DIR/joints.txt (the marker order);
- writes $BEDPOSE_PREDICTIONS (CSV, one row per test frame and joint, millimetres);
- uses $BEDPOSE_SEED for anything random (nothing here) and $BEDPOSE_THREADS threads.

Usage outside bedpose: the same environment variables, or
    python3 ridge_numpy.py --train train.npz --test test.npz --out predictions.csv
"""

import argparse
import os
import sys

import numpy as np


def features(pressure, bed_angle_deg):
    """Mean over 2x2 blocks of the image (odd rows/columns dropped), the bed angle, a bias."""
    n, rows, cols = pressure.shape
    r, c = rows // 2 * 2, cols // 2 * 2
    p = pressure[:, :r, :c].astype(np.float64)
    p = p.reshape(n, r // 2, 2, c // 2, 2).mean(axis=(2, 4)).reshape(n, -1)
    angle = np.asarray(bed_angle_deg, dtype=np.float64).reshape(n, 1) / 90.0
    return np.hstack([p / 100.0, angle, np.ones((n, 1))])


def fit_ridge(x, y, alpha):
    """Closed-form ridge (the bias column is penalised too: simple and harmless here)."""
    a = x.T @ x + alpha * np.eye(x.shape[1])
    return np.linalg.solve(a, x.T @ y)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", default=os.environ.get("BEDPOSE_TRAIN"))
    ap.add_argument("--test", default=os.environ.get("BEDPOSE_TEST"))
    ap.add_argument("--out", default=os.environ.get("BEDPOSE_PREDICTIONS"))
    ap.add_argument("--alpha", type=float, default=1.0)
    ap.add_argument("--tag", default="", help="free text, ignored (kept in the log)")
    args = ap.parse_args(argv)
    if not (args.train and args.test and args.out):
        ap.error("give --train, --test and --out (or run it from bedpose)")
    fold_dir = os.path.dirname(os.path.abspath(args.test))
    joints_file = os.path.join(fold_dir, "joints.txt")
    if os.path.exists(joints_file):
        with open(joints_file) as f:
            joints = [line.strip() for line in f if line.strip()]
    else:
        joints = ["head", "chest", "r_elbow", "l_elbow", "r_wrist", "l_wrist",
                  "r_knee", "l_knee", "r_ankle", "l_ankle"]
    train = np.load(args.train)
    test = np.load(args.test)
    y = train["markers_m"].reshape(len(train["markers_m"]), -1).astype(np.float64) * 1000.0
    w = fit_ridge(features(train["pressure"], train["bed_angle_deg"]), y, args.alpha)
    pred = (features(test["pressure"], test["bed_angle_deg"]) @ w).reshape(-1, len(joints), 3)
    print(f"ridge: {len(y)} training frames, {len(pred)} test frames, tag {args.tag!r}")
    tmp = args.out + ".tmp"
    with open(tmp, "w") as f:
        f.write("participant,frame,joint,pred_x_mm,pred_y_mm,pred_z_mm\n")
        for i in range(len(pred)):
            for j, name in enumerate(joints):
                x, yy, z = (float(v) for v in pred[i, j])
                f.write(f"{int(test['participant'][i])},{int(test['frame'][i])},{name},{x!r},{yy!r},{z!r}\n")
    os.replace(tmp, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
