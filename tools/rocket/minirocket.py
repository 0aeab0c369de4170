"""MiniRocket (aeon 1.6.0) on gestured's own splits, as issue #48's table measured it.

Each take is resampled by linear interpolation to the data set's median length in readings
(at most 200 points), with each channel z-normalised within the take ("z") or left as
recorded ("raw"); then aeon's MiniRocketClassifier: 10,000 kernels, features scaled, a ridge
classifier with its alpha chosen by cross-validation among 10^-3..10^3. The splits are the
ones `gestured eval --write-splits` writes, so the two are compared take for take.

    python minirocket.py DATA_DIR SPLITS.json

Prints one JSON object: per variant and k, the accuracy of each split, with the median
seconds to fit and to predict one take.
"""
import csv
import json
import os
import sys
import time

import numpy as np
from aeon.classification.convolution_based import MiniRocketClassifier

MAX_LENGTH = 200


def read(path):
    rows = list(csv.reader(open(path)))[1:]
    a = np.array(rows, dtype=float)
    return a[:, 0], a[:, 1:]


def resample(t, x, n):
    grid = np.linspace(t[0], t[-1], n)
    return np.stack([np.interp(grid, t, x[:, c]) for c in range(x.shape[1])], 0)


def main():
    data_dir, splits_path = sys.argv[1], sys.argv[2]
    doc = json.load(open(splits_path))
    names = sorted(f[:-4] for f in os.listdir(data_dir) if f.endswith(".csv") and "__" in f)
    takes = {n: read(os.path.join(data_dir, n + ".csv")) for n in names}
    length = min(MAX_LENGTH, int(np.median([len(t) for t, _ in takes.values()])))
    raw = {n: resample(t, x, length) for n, (t, x) in takes.items()}
    z = {n: (r - r.mean(1, keepdims=True)) / np.maximum(r.std(1, keepdims=True), 1e-9) for n, r in raw.items()}
    out = {"dataset": os.path.basename(os.path.normpath(data_dir)), "length": length, "variants": {}}
    for variant, series in (("z", z), ("raw", raw)):
        per_k, fits, predicts = {}, [], []
        for i, split in enumerate(doc["splits"]):
            label = lambda n: n.split("__")[0]
            train, test = split["train"], split["test"]
            clf = MiniRocketClassifier(n_kernels=10_000, random_state=i)
            t0 = time.perf_counter()
            clf.fit(np.stack([series[n] for n in train]), np.array([label(n) for n in train]))
            fits.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            guess = clf.predict(np.stack([series[n] for n in test]))
            predicts.append((time.perf_counter() - t0) / len(test))
            right = np.mean([g == label(n) for g, n in zip(guess, test)])
            per_k.setdefault(str(split["k"]), []).append(float(right))
        out["variants"][variant] = {"accuracy": per_k, "fit_s": float(np.median(fits)), "predict_s": float(np.median(predicts))}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
