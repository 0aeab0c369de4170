"""The data README's second study, re-implemented, on gestured's own splits.

../shared/data/README.md reports a numpy study of per-class left-right discrete HMMs
(its third discrete row): resampling to 30 Hz (NATOPS 20), per-take z-normalisation of
each channel, the mean of windows of 2 frames (hop 1) and its first difference as two
symbol streams of 64 codewords each (k-means on the training windows, features z-scored
with training statistics), states 0 -> self/+1/+2, start in state 0, one state per 2.5
frames, sequences ending in the last 2 states, initialised by uniform segmentation of the
class's takes, 8 Baum-Welch iterations, batch per class, emissions smoothed over nearby
codewords with a Gaussian kernel on codeword distance. Its figures came from other splits
than gestured's; this runs the same method on the splits `gestured eval --write-splits`
writes, so that the two can be compared take for take.

    python replica.py DATA_DIR SPLITS.json [--incremental]

Prints one JSON object: mean accuracy per k. numpy only.
"""
import argparse
import csv
import json
import os

import numpy as np

WORDS = 64
FRAMES_PER_STATE = 2.5
END_STATES = 2
ITERATIONS = 8
PRIOR = 0.01
SMOOTH_WEIGHT = 0.5


def load_take(path, hz):
    rows = list(csv.reader(open(path)))[1:]
    a = np.array(rows, dtype=float)
    t, x = a[:, 0], a[:, 1:]
    grid = np.arange(0.0, t[-1] + 1e-9, 1000.0 / hz)
    r = np.stack([np.interp(grid, t, x[:, c]) for c in range(x.shape[1])], 1)
    r = (r - r.mean(0)) / np.maximum(r.std(0), 1e-9)
    mean = (r[:-1] + r[1:]) / 2
    return mean[:-1], mean[1:] - mean[:-1]


def kmeans(x, k, rng, iterations=30):
    """k-means++ seeding, then Lloyd iterations."""
    words = [x[rng.integers(len(x))]]
    for _ in range(k - 1):
        d = np.min(((x[:, None] - np.array(words)[None]) ** 2).sum(-1), 1)
        words.append(x[rng.choice(len(x), p=d / d.sum())] if d.sum() > 0 else x[rng.integers(len(x))])
    words = np.array(words)
    for _ in range(iterations):
        label = quantise(x, words)
        for j in range(k):
            if (label == j).any():
                words[j] = x[label == j].mean(0)
    return words


def quantise(x, words):
    return ((x[:, None] - words[None]) ** 2).sum(-1).argmin(1)


def kernel(words):
    """Row-stochastic Gaussian kernel, width the mean nearest-neighbour distance."""
    d = np.sqrt(((words[:, None] - words[None]) ** 2).sum(-1))
    width = np.sort(d, 1)[:, 1].mean()
    k = np.exp(-(d**2) / (2 * width**2))
    return k / k.sum(1, keepdims=True)


def forward_backward(a, bs, obs):
    """Scaled forward-backward over the product of the streams' emissions."""
    n, t_len = a.shape[0], len(obs[0])
    e = np.ones((t_len, n))
    for b, o in zip(bs, obs):
        e *= b[:, o].T
    alpha, c = np.zeros((t_len, n)), np.zeros(t_len)
    alpha[0, 0] = e[0, 0]
    for t in range(t_len):
        if t:
            alpha[t] = (alpha[t - 1] @ a) * e[t]
        c[t] = alpha[t].sum() + 1e-300
        alpha[t] /= c[t]
    end = np.zeros(n)
    end[-END_STATES:] = 1
    p_end = (alpha[-1] * end).sum()
    if p_end < 1e-200:
        # Too short to reach the last states with jumps of 2: may end anywhere.
        end[:] = 1
        p_end = alpha[-1].sum()
    log_likelihood = np.log(c).sum() + np.log(p_end)
    beta = np.zeros((t_len, n))
    beta[-1] = end / p_end
    for t in range(t_len - 2, -1, -1):
        beta[t] = (a @ (e[t + 1] * beta[t + 1])) / c[t + 1]
    return log_likelihood, alpha, beta, e, c


def left_right(n):
    a = np.zeros((n, n))
    for i in range(n):
        js = [j for j in (i, i + 1, i + 2) if j < n]
        a[i, js] = 1.0 / len(js)
    return a


def train(seqs, n, sizes, kernels, start=None):
    """Baum-Welch from uniform segmentation (or from `start`), then smoothing."""
    a = left_right(n)
    allowed = a > 0
    bs = []
    for s, k in enumerate(sizes):
        b = np.full((n, k), PRIOR)
        for q in seqs:
            t_len = len(q[s])
            np.add.at(b, (np.minimum(np.arange(t_len) * n // t_len, n - 1), q[s]), 1)
        bs.append(b / b.sum(1, keepdims=True))
    if start is not None:
        a, bs = start
    for _ in range(ITERATIONS):
        a_new = np.zeros((n, n))
        b_new = [np.full((n, k), PRIOR) for k in sizes]
        for q in seqs:
            _, alpha, beta, e, c = forward_backward(a, bs, q)
            gamma = alpha * beta
            gamma /= gamma.sum(1, keepdims=True)
            a_new += (alpha[:-1].T @ (e[1:] * beta[1:] / c[1:, None])) * a
            for s in range(len(sizes)):
                np.add.at(b_new[s].T, q[s], gamma)
        a_new *= allowed
        a = a_new / np.maximum(a_new.sum(1, keepdims=True), 1e-300)
        bs = [b / b.sum(1, keepdims=True) for b in b_new]
    bs = [(1 - SMOOTH_WEIGHT) * b + SMOOTH_WEIGHT * (b @ k) for b, k in zip(bs, kernels)]
    return a, bs


def run_split(split, load, incremental, rng):
    train_takes = [load(name) for name in split["train"]]
    coders = []
    for s in range(2):
        x = np.concatenate([q[s] for q in train_takes])
        mu, sd = x.mean(0), x.std(0) + 1e-9
        words = kmeans((x - mu) / sd, WORDS, rng)
        coders.append((mu, sd, words, kernel(words)))

    def encode(name):
        q = load(name)
        return [quantise((q[s] - mu) / sd, words) for s, (mu, sd, words, _) in enumerate(coders)]

    kernels = [c[3] for c in coders]
    models = {}
    for cls in dict.fromkeys(name.split("__")[0] for name in split["train"]):
        seqs = [encode(name) for name in split["train"] if name.split("__")[0] == cls]
        n = max(3, int(round(np.mean([len(q[0]) for q in seqs]) / FRAMES_PER_STATE)))
        if incremental:
            model = train(seqs[:1], n, [WORDS] * 2, kernels)
            for j in range(2, len(seqs) + 1):
                model = train(seqs[:j], n, [WORDS] * 2, kernels, start=model)
        else:
            model = train(seqs, n, [WORDS] * 2, kernels)
        models[cls] = model
    right = 0
    for name in split["test"]:
        q = encode(name)
        scores = {cls: forward_backward(a, bs, q)[0] for cls, (a, bs) in models.items()}
        right += max(scores, key=scores.get) == name.split("__")[0]
    return right / len(split["test"])


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("data")
    p.add_argument("splits")
    p.add_argument("--incremental", action="store_true", help="learn each class's takes one at a time")
    args = p.parse_args()
    doc = json.load(open(args.splits))
    hz = 20.0 if os.path.basename(os.path.normpath(args.data)) == "NATOPS" else 30.0
    cache = {}

    def load(name):
        if name not in cache:
            cache[name] = load_take(os.path.join(args.data, name + ".csv"), hz)
        return cache[name]

    accuracy = {}
    for i, split in enumerate(doc["splits"]):
        rng = np.random.default_rng(1000 * doc["seed"] + i)
        accuracy.setdefault(split["k"], []).append(run_split(split, load, args.incremental, rng))
    print(json.dumps({
        "dataset": doc["dataset"],
        "seed": doc["seed"],
        "incremental": args.incremental,
        "accuracy": {str(k): float(np.mean(v)) for k, v in sorted(accuracy.items())},
    }))


if __name__ == "__main__":
    main()
