#!/usr/bin/env python3
# -*- coding: utf-8 -*-
"""Write the test fixtures of `bedpose import-original` (issue 3) into tests/fixtures/original/.

Run once, from the repository root:  python3 tools/make_original_fixtures.py
(numpy required). The output is committed; the tests never run this script.

What it writes follows docs/original-code.md §1.2 exactly: per participant
`subject_<S>/p_files/trainval_*.p`, each a dict of per-image lists under `images` (3948 numpy
float64 scalars: the 64x27 map zero-padded by 10 taxels to 84x47, row-major), `markers_xyz_m`
(numpy float64 arrays of 30, metres, padded mat frame), `pseudomarkers_xyz_m` (15),
`marker_bed_euclideans_m` (10), `bed_angle_deg` (numpy float64 scalars, whole degrees),
`joint_lengths_U_m` (9), `joint_angles_U_deg` (10), `joint_lengths_L_m` (8),
`joint_angles_L_deg` (8).

Encodings:
- "py2": the bytes Python 2.7's `cPickle.dump(d, f)` (protocol 0) writes with numpy 1.x:
  `numpy.core.multiarray.scalar` / `_reconstruct`, `numpy.dtype`, raw data as `S'...'` strings,
  memo ids from 1, temporaries not memoised, keys in Python 2's dict order. Python 3's pickle
  writes something else (`numpy._core`, `_codecs.encode` for bytes, `V` strings), so this
  script writes the Python-2 form itself. Checked: run under Python 2.7 + numpy 1.16
  (`python2 tools/make_original_fixtures.py --verify-py2`) it compares every py2-form file with
  what `cPickle.dumps` writes for the same objects, byte for byte.
- "py3p0" / "py3p2": Python 3's `pickle.dumps(d, protocol=0 / 2)` (a file a user re-saved).

To keep the fixtures small, the zero taxels of a file share one numpy.float64 object, so the
pickle stores them as memo references (the recorded files have one object per taxel, about
250 KB per image; the encoding of each object is the same). The last padded row of the first
image of each file uses distinct zero objects, as the recorded files do.

Next to the fixtures: expected/p<ID>_<array>.npy (what the dataset's p<ID>.npz must hold, in its
dtypes) and expected/expected.json (participants, source files, sha256).
"""
from __future__ import print_function

import hashlib
import json
import os
import sys

import numpy as np

PY2 = sys.version_info[0] == 2
ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "fixtures", "original")
PAD, ROWS, COLS = 10, 64, 27
PROWS, PCOLS = ROWS + 2 * PAD, COLS + 2 * PAD
# Per-image keys in the documented order (docs/original-code.md §1.2) and their lengths.
KEYS = [
    ("images", None),
    ("markers_xyz_m", 30),
    ("pseudomarkers_xyz_m", 15),
    ("marker_bed_euclideans_m", 10),
    ("bed_angle_deg", None),
    ("joint_lengths_U_m", 9),
    ("joint_angles_U_deg", 10),
    ("joint_lengths_L_m", 8),
    ("joint_angles_L_deg", 8),
]
# Python 2.7's iteration order of a dict built from KEYS in that order (checked by --verify-py2).
PY2_ORDER = [
    "markers_xyz_m", "joint_lengths_L_m", "pseudomarkers_xyz_m", "joint_angles_L_deg",
    "joint_angles_U_deg", "joint_lengths_U_m", "images", "marker_bed_euclideans_m", "bed_angle_deg",
]
PY2_ORDER_WRONG_KEY = [
    "markers_xyz_m", "bed_angle", "joint_lengths_L_m", "pseudomarkers_xyz_m", "joint_angles_L_deg",
    "joint_angles_U_deg", "joint_lengths_U_m", "images", "marker_bed_euclideans_m",
]

# The importer's motion ids: 2*movement + side (src/data/import_original/mod.rs).
ARM_SWEEP, ELBOW, ARM_RAISED, LEG_MAT, LEG_AIR, SEAT_ARM, SEAT_LEG = range(7)


def py2_repr(b):
    """Python 2's repr of a str (= Python 3's repr of bytes without the b)."""
    r = repr(b)
    return r[1:] if r.startswith("b") else r


class Py2Writer(object):
    """cPickle (Python 2.7) protocol 0 of dicts, lists, str keys and numpy float64 values."""

    def __init__(self):
        self.parts = []
        self.memo = {}

    def w(self, s):
        self.parts.append(s if isinstance(s, bytes) else s.encode("latin-1"))

    def put(self, key):
        n = len(self.memo) + 1
        self.memo[key] = n
        self.w("p%d\n" % n)

    def get(self, key):
        if key in self.memo:
            self.w("g%d\n" % self.memo[key])
            return True
        return False

    def string(self, b):
        self.w(b"S" + py2_repr(b).encode("latin-1") + b"\n")

    def glob(self, module, name):
        key = ("global", module, name)
        if not self.get(key):
            self.w("c%s\n%s\n" % (module, name))
            self.put(key)

    def dtype(self, dt):
        key = ("dtype", dt.str)
        if self.get(key):
            return
        self.glob("numpy", "dtype")
        self.w("(")
        self.string(("%s%d" % (dt.kind, dt.itemsize)).encode("ascii"))
        self.w("I0\nI1\ntR")
        self.put(key)
        self.w("(I3\n")
        self.string(dt.byteorder.encode("ascii") if dt.byteorder != "=" else b"<")
        self.w("NNNI-1\nI-1\nI0\ntb")

    def value(self, v):
        if isinstance(v, np.ndarray):
            key = ("obj", id(v))
            if self.get(key):
                return
            self.glob("numpy.core.multiarray", "_reconstruct")
            self.w("(")
            self.glob("numpy", "ndarray")
            self.w("(I0\nt")
            self.string(b"b")
            self.w("tR")
            self.put(key)
            self.w("(I1\n(" + "".join("I%d\n" % d for d in v.shape) + "t")
            self.dtype(v.dtype)
            self.w("I00\n")
            self.string(v.tobytes())
            self.w("tb")
        elif isinstance(v, np.generic):
            key = ("obj", id(v))
            if self.get(key):
                return
            self.glob("numpy.core.multiarray", "scalar")
            self.w("(")
            self.dtype(v.dtype)
            self.string(v.tobytes())
            self.w("tR")
            self.put(key)
        elif isinstance(v, list):
            self.w("(l")
            self.put(("obj", id(v)))
            for x in v:
                self.value(x)
                self.w("a")
        elif isinstance(v, float):
            self.w("F%s\n" % ("%.17g" % v))
        elif isinstance(v, bool):
            self.w("I01\n" if v else "I00\n")
        elif isinstance(v, int):
            self.w("I%d\n" % v)
        else:
            raise TypeError(type(v))

    def dict_(self, pairs):
        self.w("(d")
        self.put(("obj", "top dict"))
        for i, (k, v) in enumerate(pairs):
            self.string(k.encode("ascii"))
            self.put(("key", i))
            self.value(v)
            self.w("s")
        self.w(".")
        return b"".join(self.parts)


def make_frames(rng, n, bed_angles, zero):
    """n frames of every key; pressure blobs of ~60 taxels inside the unpadded map."""
    frames = []
    for i in range(n):
        img = np.zeros((PROWS, PCOLS))
        r0, c0 = rng.randint(PAD, PAD + ROWS - 8), rng.randint(PAD, PAD + COLS - 8)
        blob = rng.uniform(0.5, 99.0, size=(8, 8)) * (rng.uniform(size=(8, 8)) < 0.9)
        img[r0:r0 + 8, c0:c0 + 8] = np.round(blob, 3)
        img[PAD + i, PAD + 3] = 100.0  # the ceiling, allowed
        img[PAD + ROWS - 1, PAD + COLS - 1] = 0.125  # the last unpadded taxel
        flat = img.reshape(-1)
        images = []
        for j, x in enumerate(flat):
            if x == 0.0:
                # Distinct objects in the last padded row of frame 0, the shared zero elsewhere.
                images.append(np.float64(0.0) if (i == 0 and j >= (PROWS - 1) * PCOLS) else zero)
            else:
                images.append(np.float64(x))
        mk = np.empty((10, 3))
        mk[:, 0] = rng.uniform(0.35, 0.95, 10)
        mk[:, 1] = rng.uniform(0.35, 2.05, 10)
        mk[:, 2] = rng.uniform(0.0, 0.45, 10)
        f = {
            "images": images,
            "markers_xyz_m": mk.reshape(-1),
            "bed_angle_deg": np.float64(bed_angles[i]),
            "_img": img,
        }
        for k, ln in KEYS:
            if ln is not None and k not in f:
                f[k] = rng.uniform(-1.0, 1.0, ln) * (100.0 if k.endswith("deg") else 0.5)
        frames.append(f)
    return frames


def file_dict(frames, keys=None, rename=None):
    """The per-key lists, as (key, list) pairs in the documented order."""
    out = []
    for k, _ in KEYS:
        name = rename.get(k, k) if rename else k
        out.append((name, [f[k] for f in frames]))
    return out


def ordered(pairs, order):
    d = dict(pairs)
    assert sorted(d) == sorted(order), (sorted(d), sorted(order))
    return [(k, d[k]) for k in order]


PY2_CHECKS = []  # (pairs, order, bytes) of every py2-form file, for --verify-py2


def encode(pairs, form, order=PY2_ORDER):
    if form == "py2":
        b = Py2Writer().dict_(ordered(pairs, order))
        PY2_CHECKS.append((pairs, order, b))
        return b
    import pickle
    proto = {"py3p0": 0, "py3p2": 2}[form]
    return pickle.dumps(dict(pairs), protocol=proto)


def frame_labels(spec):
    """(posture, motion, subset) per frame for a file-name layout: [(count, movement, posture, subset, total)]."""
    lab = []
    for count, mov, posture, subset, total in spec:
        r, l = (count - count // 2, count // 2) if total else (count, count)
        lab += [(posture, 2 * mov, subset)] * r + [(posture, 2 * mov + 1, subset)] * l
    return lab


def main():
    verify = "--verify-py2" in sys.argv
    if verify and not PY2:
        sys.exit("--verify-py2 must run under Python 2.7 with numpy")
    rng = np.random.RandomState(20180427)
    zero = np.float64(0.0)
    files = []  # (relative path, bytes, form)
    expected = {}  # participant id -> list of (frames, labels)

    def add(pid, name, spec, form, angles, sink=True):
        labels = frame_labels(spec)
        fr = make_frames(rng, len(labels), angles, zero)
        if pid == 2 and name.startswith("trainval_1rll_sit"):
            fr[0]["images"][3] = np.float64(0.5)  # non-zero padding: warned about, cropped away
        pairs = file_dict(fr)
        files.append(("good/subject_%d/p_files/%s" % (pid, name), pairs, form))
        if sink:
            expected.setdefault(pid, []).append((fr, labels))
        return fr, pairs

    S, T = 0, 1  # supine, seated
    # Participant 2 (design): supine and seated in one file, as for 2-8.
    add(2, "trainval_1rll_sit1rlh.p", [(1, LEG_MAT, S, 0, False), (1, SEAT_ARM, T, 0, False)], "py2", [0, 0, 45, 45])
    # Participant 9 (cv): supine and seated files, the leg-on-mat test set, and a HOG file.
    add(9, "trainval_1rlh1_1rllair.p", [(1, ARM_SWEEP, S, 0, False), (1, LEG_AIR, S, 0, False)], "py2", [0, 0, 1, 0])
    add(9, "trainval_sit1rll.p", [(1, SEAT_LEG, T, 0, False)], "py3p0", [50, 50])
    add(9, "trainval_2rllsnow.p", [(2, LEG_MAT, S, 2, True)], "py3p2", [0, 0])
    hog = [("features", [np.arange(4, dtype=np.float32)])]
    # Participant 10 (cv): the leg-in-air test set only, re-saved with protocol 0 of Python 3.
    add(10, "trainval_2rllair.p", [(2, LEG_AIR, S, 1, True)], "py3p0", [0, 0])

    blobs = {}
    for rel, pairs, form in files:
        blobs[rel] = encode(pairs, form)
    blobs["good/subject_9/p_files/trainval_1rlh1_1rllair_HOGshift.p"] = Py2Writer().dict_(hog)

    # Broken inputs (each folder on its own; tests/import_original.rs says what each must report).
    # One frame each (the name's counts would not add up, but each fails before that matters).
    good2 = make_frames(rng, 2, [0, 0], zero)
    good2_bytes = encode(file_dict(good2), "py2")
    # truncated: a good participant 2 first, then participant 9's file cut in the middle.
    bad = encode(file_dict(make_frames(rng, 1, [0], zero)), "py2")
    blobs["broken/truncated/subject_2/p_files/trainval_1rlh1.p"] = good2_bytes
    blobs["broken/truncated/subject_9/p_files/trainval_1rlh1.p"] = bad[: len(bad) // 2]
    # wrong_key: `bed_angle` instead of `bed_angle_deg`.
    fr = make_frames(rng, 1, [0], zero)
    blobs["broken/wrong_key/subject_9/p_files/trainval_1rlh1.p"] = encode(
        file_dict(fr, rename={"bed_angle_deg": "bed_angle"}), "py2", PY2_ORDER_WRONG_KEY)
    # wrong_length: the image has 3900 values.
    fr = make_frames(rng, 1, [0], zero)
    fr[0]["images"] = fr[0]["images"][:3900]
    blobs["broken/wrong_length/subject_9/p_files/trainval_1rlh1.p"] = encode(file_dict(fr), "py2")
    # wrong_marker_length: the marker array has 27 values.
    fr = make_frames(rng, 1, [0], zero)
    fr[0]["markers_xyz_m"] = fr[0]["markers_xyz_m"][:27]
    blobs["broken/wrong_marker_length/subject_9/p_files/trainval_1rlh1.p"] = encode(file_dict(fr), "py2")
    # forbidden_global: a protocol-0 dict whose first marker entry asks for os.system(...).
    evil = b"(dp1\nS'markers_xyz_m'\np2\n(lp3\ncos\nsystem\np4\n(S'echo pwned > /tmp/bedpose-pwned'\ntRp5\nas."
    blobs["broken/forbidden_global/subject_9/p_files/trainval_1rlh1.p"] = evil

    if verify:
        import cPickle
        for pairs, order, b in PY2_CHECKS:
            d = dict(pairs)
            assert list(d.keys()) == order, list(d.keys())
            real = cPickle.dumps(d)
            if real != b:
                i = next((i for i in range(min(len(real), len(b))) if real[i] != b[i]), min(len(real), len(b)))
                sys.exit("differs from cPickle.dumps at byte %d: %r vs %r" % (i, real[i - 40:i + 40], b[i - 40:i + 40]))
        for rel, b in sorted(blobs.items()):
            print(hashlib.sha256(b).hexdigest(), rel)
        print("verified %d py2-form files byte for byte against cPickle.dumps" % len(PY2_CHECKS))
        return

    # Write everything.
    for rel, b in sorted(blobs.items()):
        path = os.path.join(ROOT, rel)
        if not os.path.isdir(os.path.dirname(path)):
            os.makedirs(os.path.dirname(path))
        with open(path, "wb") as f:
            f.write(b)
    exp_dir = os.path.join(ROOT, "expected")
    if not os.path.isdir(exp_dir):
        os.makedirs(exp_dir)
    roles = {2: "design", 9: "cv", 10: "cv"}
    summary = {"participants": [], "files": [], "numpy": np.__version__, "python": sys.version.split()[0]}
    for pid in sorted(expected):
        parts = expected[pid]
        # Main-set files first (by name), then the test sets: the importer's order. Here the
        # call order above is already that order.
        fr = [f for frs, _ in parts for f in frs]
        lab = [l for _, ls in parts for l in ls]
        arrays = {
            "pressure": np.array([f["_img"][PAD:PAD + ROWS, PAD:PAD + COLS] for f in fr], dtype=np.float32),
            "markers": np.array([f["markers_xyz_m"].reshape(10, 3) for f in fr], dtype=np.float32),
            "bed_angle_deg": np.array([float(f["bed_angle_deg"]) for f in fr], dtype=np.float32),
            "posture": np.array([l[0] for l in lab], dtype=np.uint8),
            "motion": np.array([l[1] for l in lab], dtype=np.uint8),
            "subset": np.array([l[2] for l in lab], dtype=np.uint8),
        }
        for k, a in arrays.items():
            np.save(os.path.join(exp_dir, "p%d_%s.npy" % (pid, k)), a)
        summary["participants"].append({"id": pid, "role": roles[pid], "frames": len(fr)})
    for rel, b in sorted(blobs.items()):
        if rel.startswith("good/"):
            summary["files"].append({"path": rel[len("good/"):], "sha256": hashlib.sha256(b).hexdigest(), "bytes": len(b)})
    with open(os.path.join(exp_dir, "expected.json"), "w") as f:
        json.dump(summary, f, indent=1, sort_keys=True)
        f.write("\n")
    total = sum(len(b) for b in blobs.values())
    print("wrote %d fixture files (%d bytes) under %s" % (len(blobs), total, os.path.normpath(ROOT)))


if __name__ == "__main__":
    main()
