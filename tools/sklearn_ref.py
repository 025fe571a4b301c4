#!/usr/bin/env python3
"""scikit-learn side of bedpose's baseline parity tests and of `bedpose bench baselines`
(docs/original-code.md §6).

    sklearn_ref.py MODEL X.npy Y.npy Q.npy OUT.npy [--threads N]

MODEL is knn | ridge | kernel_ridge, with the paper's settings:
KNeighborsRegressor(n_neighbors=10, weights='distance'), Ridge(alpha=0.7),
KernelRidge(alpha=0.4, kernel='rbf') (gamma=None: 1/n_features). Fits on X (n×d) / Y (n×m),
predicts Q, saves the predictions to OUT.npy and prints one JSON line
{"model", "fit_s", "predict_s"}. Run with OPENBLAS_CORETYPE=Haswell.
"""
import json
import os
import sys
import time


def main(argv):
    if len(argv) < 6:
        print(__doc__, file=sys.stderr)
        return 2
    model, xp, yp, qp, outp = argv[1:6]
    if "--threads" in argv:
        n = argv[argv.index("--threads") + 1]
        for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[k] = n
    import numpy as np
    from sklearn.kernel_ridge import KernelRidge
    from sklearn.linear_model import Ridge
    from sklearn.neighbors import KNeighborsRegressor

    x, y, q = np.load(xp), np.load(yp), np.load(qp)
    if model == "knn":
        est = KNeighborsRegressor(n_neighbors=10, weights="distance", metric="minkowski", p=2)
    elif model == "ridge":
        est = Ridge(alpha=0.7)
    elif model == "kernel_ridge":
        est = KernelRidge(alpha=0.4, kernel="rbf")
    else:
        print(f"unknown model {model!r}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    est.fit(x, y)
    t1 = time.perf_counter()
    pred = est.predict(q)
    t2 = time.perf_counter()
    np.save(outp, np.asarray(pred, dtype=np.float64))
    print(json.dumps({"model": model, "fit_s": t1 - t0, "predict_s": t2 - t1}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
