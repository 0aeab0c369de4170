#!/usr/bin/env python3
"""Per-reading CPU by step of `gestured serve` and of the bare tokio server beside it, from
`perf script -F pid,tid,comm,ip,sym,dso --max-stack=1` of a `cargo bench --bench io_floor`
run recorded with `perf record -g` (tools/floor-profile.sh runs both).

    python3 tools/floor_steps.py SERVE_READINGS BARE_READINGS SAMPLE_HZ < script.txt

Each sample is put in a step by its symbol's name; a step's time per reading is its
samples / SAMPLE_HZ / the readings that server was sent."""
import collections
import re
import sys

STEPS = ["kernel", "tokio", "alloc+copies", "json", "segmenter", "framing", "other"]


def step(sym, dso):
    if "kernel" in dso:
        return "kernel"
    if re.search(r"malloc|free|memmove|memcpy|memset|realloc|calloc|alloc::|drop_in_place<alloc", sym):
        return "alloc+copies"
    if "serde" in sym:
        return "json"
    if "segment" in sym:
        return "segmenter"
    if "framing" in sym or "memchr" in sym:
        return "framing"
    if re.search(r"tokio|mio|poll_fn|parking|futex|syscall|epoll", sym):
        return "tokio"
    return "other"


def main():
    readings = {"serve": float(sys.argv[1]), "bare": float(sys.argv[2])}
    hz = float(sys.argv[3])
    samples, comms = [], collections.defaultdict(set)
    pid = None
    for line in sys.stdin:
        if not line.strip():
            continue
        if not line.startswith("\t"):
            fields = line.split()
            pid = fields[-1].split("/")[0]
            comms[pid].add(" ".join(fields[:-1]))
            continue
        parts = line.strip().split(None, 1)
        if len(parts) < 2:
            continue
        m = re.match(r"(.*) \((.*)\)$", parts[1])
        sym, dso = (m.group(1), m.group(2)) if m else (parts[1], "")
        samples.append((pid, step(sym, dso)))
    # gestured serve has a recognizer thread; the driver and the bare server are both the
    # bench program, the driver being the parent (the lower pid).
    serve = {p for p, c in comms.items() if any(x.startswith(("recognizer", "gestured")) for x in c)}
    bench = sorted((p for p, c in comms.items() if p not in serve and any(x.startswith("io_floor") for x in c)), key=int)
    if not serve or len(bench) < 2:
        sys.exit("could not tell gestured serve, the driver and the bare server apart")
    bare = set(bench[1:])
    counts = {"serve": collections.Counter(), "bare": collections.Counter()}
    for p, s in samples:
        if p in serve:
            counts["serve"][s] += 1
        elif p in bare:
            counts["bare"][s] += 1
    print(f"{'step':14} {'serve µs':>9} {'bare µs':>9} {'ratio':>6}")
    for s in STEPS + ["total"]:
        us = {}
        for g, c in counts.items():
            n = sum(c.values()) if s == "total" else c[s]
            us[g] = n / hz / readings[g] * 1e6
        ratio = f"{us['serve'] / us['bare']:.2f}" if us["bare"] > 0 else "-"
        print(f"{s:14} {us['serve']:9.2f} {us['bare']:9.2f} {ratio:>6}")


if __name__ == "__main__":
    main()
