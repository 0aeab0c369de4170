#!/usr/bin/env python3
"""Data sets made from ../shared/data to stress the default in ways the four sets do not.

  tools/stress/make_sets.py OUT_DIR

writes, in the shared layout (NAME/CLASS__ID.csv):
  OUT_DIR/wide    NATOPS with each of its 24 channels copied five times, with noise of
                  sd 0.01 added to every copy: 120 channels
  OUT_DIR/onech   UWaveGestureLibrary's first channel alone: 1 channel
  OUT_DIR/short   BasicMotions cut to its first 5 readings, one in 20: 5 readings a take
Standard library only; the noise has a fixed seed.
"""
import csv
import glob
import os
import random
import sys

here = os.path.dirname(os.path.abspath(__file__))
shared = os.path.join(here, "..", "..", "..", "shared", "data")


def takes(name):
    for path in sorted(glob.glob(os.path.join(shared, name, "*.csv"))):
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
        yield os.path.basename(path), rows[0], [[float(x) for x in r] for r in rows[1:]]


def write(out, name, take, header, rows):
    os.makedirs(os.path.join(out, name), exist_ok=True)
    with open(os.path.join(out, name, take), "w") as f:
        f.write(",".join(header) + "\n")
        for r in rows:
            f.write(",".join(repr(x) for x in r) + "\n")


def main(out):
    rng = random.Random(1)
    for take, _, rows in takes("NATOPS"):
        header = ["t_ms"] + [f"c{i}" for i in range(120)]
        write(out, "wide", take, header,
              [[r[0]] + [r[1 + i % 24] + rng.gauss(0, 0.01) for i in range(120)] for r in rows])
    for take, header, rows in takes("UWaveGestureLibrary"):
        write(out, "onech", take, header[:2], [r[:2] for r in rows])
    for take, header, rows in takes("BasicMotions"):
        write(out, "short", take, header, rows[::20][:5])


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
