#!/usr/bin/env python3
"""hmmlearn's CategoricalHMM on the same work as gestured, for side-by-side figures.

  hmm_peer.py workload FILE   the fixed workload of ../shared/peers (see its README)
  hmm_peer.py splits FILE     the few-shot splits written by `gestured eval --export-splits`

Prints one JSON object. Timings are medians in microseconds, single-threaded.
"""
import json
import logging
import sys
import time

import numpy as np
from hmmlearn import _hmmc
from hmmlearn.hmm import CategoricalHMM

UPDATES = 30          # Baum-Welch updates per fit, as the peers ran
PRIOR = 1.1           # emissionprob_prior: 0.1 pseudo-counts, as gestured's emission prior


def bakis(n, jump=2):
    """Start in state 0; from i, uniform over i..i+jump."""
    start = np.zeros(n)
    start[0] = 1.0
    a = np.zeros((n, n))
    for i in range(n):
        js = range(i, min(i + jump, n - 1) + 1)
        for j in js:
            a[i, j] = 1.0 / len(js)
    return start, a


def segmentation_emissions(seqs, n, m, prior):
    """Uniform segmentation, as gestured initialises: t -> state floor(t * n / T)."""
    counts = np.full((n, m), prior)
    for s in seqs:
        t = len(s)
        for i, x in enumerate(s):
            counts[min(i * n // t, n - 1), x] += 1.0
    return counts / counts.sum(axis=1, keepdims=True)


def fit(seqs, n, m, implementation="scaling", updates=UPDATES, prior=PRIOR, jump=2):
    start, a = bakis(n, jump)
    model = CategoricalHMM(n_components=n, n_iter=updates, tol=-np.inf, init_params="", params="ste",
                           implementation=implementation, emissionprob_prior=prior, n_features=m)
    model.startprob_ = start
    model.transmat_ = a
    model.emissionprob_ = segmentation_emissions(seqs, n, m, prior - 1.0)
    x = np.concatenate(seqs).reshape(-1, 1)
    model.fit(x, [len(s) for s in seqs])
    return model


def timed(f):
    t0 = time.perf_counter()
    r = f()
    return r, (time.perf_counter() - t0) * 1e6


def median(v):
    return float(np.median(v))


def score_all(models, seq):
    x = np.asarray(seq).reshape(-1, 1)
    return max(m.score(x) for m in models)


def forward_only(models, seq):
    """hmmlearn's compiled forward pass without score()'s input checks."""
    x = np.asarray(seq).reshape(-1, 1)
    best = -np.inf
    for m in models:
        frameprob = m.emissionprob_[:, x[:, 0]].T
        ll, _, _ = _hmmc.forward_scaling(m.startprob_, m.transmat_, frameprob)
        best = max(best, ll)
    return best


def load_workload(path):
    tok = open(path).read().split("\n")
    tok = [l for l in tok if l.strip()]
    c, n, m, s, p = map(int, tok[0].split())
    at, classes = 1, []
    for _ in range(c):
        at += 2 * n
        seqs = []
        for _ in range(s):
            v = list(map(int, tok[at].split()))
            seqs.append(np.array(v[1:], dtype=np.int64))
            at += 1
        classes.append(seqs)
    return n, m, p, classes


def run_workload(path, ks=(1, 2, 5, 20), rounds=5):
    n, m, p, classes = load_workload(path)
    out = {"fit": [], "score": []}
    models = None
    for k in ks:
        for impl in ("scaling", "log"):
            times, ms = [], []
            for seqs in classes:
                model = None
                for _ in range(rounds):
                    model, us = timed(lambda: fit(seqs[:k], n, m, impl))
                    times.append(us)
                ms.append(model)
            right = total = 0
            for c, seqs in enumerate(classes):
                for s in seqs[p:]:
                    x = s.reshape(-1, 1)
                    best = max(range(len(ms)), key=lambda i: ms[i].score(x))
                    right += best == c
                    total += 1
            out["fit"].append({"k": k, "implementation": impl, "fit_us": median(times), "accuracy": right / total})
            if impl == "scaling":
                models = ms
    held = [s for seqs in classes for s in seqs[p:]]
    for size in (len(classes), 100):
        bank = [models[i % len(models)] for i in range(size)]
        score_t = [timed(lambda: score_all(bank, s))[1] for s in held]
        fwd_t = [timed(lambda: forward_only(bank, s))[1] for s in held]
        out["score"].append({"models": size, "score_us": median(score_t), "forward_only_us": median(fwd_t)})
    return out


def run_splits(path):
    """Few-shot splits exported by gestured: same symbols, topology and splits."""
    doc = json.load(open(path))
    results = []
    for split in doc["splits"]:
        m = split["alphabet"]
        models, fit_t = [], []
        for c, train in enumerate(split["train"]):
            seqs = [np.array(s, dtype=np.int64) for s in train]
            model, us = timed(lambda: fit(seqs, split["states"][c], m, "scaling", doc["iterations"],
                                          1.0 + doc["emission_prior"], doc["max_jump"]))
            models.append(model)
            fit_t.append(us)
        right = total = 0
        score_t = []
        for c, test in enumerate(split["test"]):
            for s in test:
                x = np.array(s, dtype=np.int64).reshape(-1, 1)
                scores, us = timed(lambda: [mm.score(x) for mm in models])
                score_t.append(us)
                right += int(np.argmax(scores)) == c
                total += 1
        results.append({"repeat": split["repeat"], "k": split["k"], "accuracy": right / total,
                        "fit_us": median(fit_t), "fit_each_us": fit_t, "score_us": median(score_t)})
    return {"dataset": doc["dataset"], "results": results}


if __name__ == "__main__":
    # hmmlearn warns on every few-shot fit that it has more parameters than data: known.
    logging.getLogger("hmmlearn").setLevel(logging.ERROR)
    what, path = sys.argv[1], sys.argv[2]
    r = run_workload(path) if what == "workload" else run_splits(path)
    print(json.dumps(r))
