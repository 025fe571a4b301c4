"""Write the small hand-made seeds of fuzz/corpus/pickle/ (run once; the outputs are committed).

Each is a pickle of the shape the original study's trainval_*.p files have (a dict of
per-image lists: images as flat lists or numpy arrays, marker lists, bed angles), in every
protocol, so that the fuzzer starts from each opcode family the reader supports.
"""
import pickle
import sys

import numpy as np

out = sys.argv[1] if len(sys.argv) > 1 else "corpus/pickle"
rng = np.random.default_rng(0)
img = [float(v) for v in rng.integers(0, 100, 64 * 27)]
markers = [float(v) for v in rng.normal(0.5, 0.2, 30)]
frame = {
    "images": [img, img],
    "markers_xyz_m": [markers, markers],
    "bed_angle_deg": [0.0, 30.0],
}
np_frame = {
    "images": [np.asarray(img, dtype=np.float64), np.asarray(img, dtype=np.float32)],
    "markers_xyz_m": [np.asarray(markers), np.asarray(markers, dtype=np.float32)],
    "bed_angle_deg": [np.float64(0.0), np.float32(30.0)],
}
for proto in range(0, pickle.HIGHEST_PROTOCOL + 1):
    with open(f"{out}/lists_p{proto}.p", "wb") as f:
        pickle.dump(frame, f, protocol=proto)
for proto in (2, 4):
    with open(f"{out}/numpy_p{proto}.p", "wb") as f:
        pickle.dump(np_frame, f, protocol=proto)
with open(f"{out}/scalars.p", "wb") as f:
    pickle.dump({"a": [1, 2**40, -3, 2**70, 1.5, True, None, "x", b"y", (1, 2), {1: 2}]}, f, 2)
