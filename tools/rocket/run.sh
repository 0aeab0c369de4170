#!/usr/bin/env bash
# gestured's default beside MiniRocket (aeon 1.6.0, per-take z-normalised and raw), both on
# gestured's own splits: the comparison of issue #48 in one run.
# Builds its own virtual environment (aeon and its pinned dependencies) on first use.
#
#   tools/rocket/run.sh [DATA_SET...]    (default: the four sets in ../shared/data)
# Env: GESTURED_ROCKET_VENV (default tools/rocket/.venv), SEED (default 1), REPEATS (5).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
source "$here/../common.sh"
seed="${SEED:-1}"
repeats="${REPEATS:-5}"
python_venv "${GESTURED_ROCKET_VENV:-$here/.venv}" "$here/requirements.txt"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
data_sets "$@"
for set in "${sets[@]}"; do
  out="$work/$(basename "$set")"
  "$gestured" eval --data "$set" --seed "$seed" --repeats "$repeats" --write-splits "$out.splits.json" 2>/dev/null
  "$gestured" eval --data "$set" --seed "$seed" --repeats "$repeats" --no-dtw --json 2>/dev/null >"$out.gestured.json"
  "$py" "$here/minirocket.py" "$set" "$out.splits.json" >"$out.rocket.json"
done
"$py" - "$work" "$seed" "$repeats" <<'PY'
import glob, json, os, sys
import numpy as np
work, seed, repeats = sys.argv[1], sys.argv[2], sys.argv[3]
print(f"| data set | k | MiniRocket z | MiniRocket raw | gestured default |")
print("|---|---|---|---|---|")
times = []
for path in sorted(glob.glob(os.path.join(work, "*.gestured.json"))):
    ours = json.load(open(path))
    theirs = json.load(open(path.replace(".gestured.", ".rocket.")))
    for r in ours["results"]:
        k = str(r["k"])
        cell = lambda v: f"{np.mean(theirs['variants'][v]['accuracy'][k]):.3f} ± {np.std(theirs['variants'][v]['accuracy'][k]):.3f}"
        print(f"| {ours['dataset']} | {k} | {cell('z')} | {cell('raw')} | {r['accuracy']:.3f} |")
    v = theirs["variants"]["raw"]
    times.append(f"{ours['dataset']} fit {v['fit_s'] * 1000:.0f} ms, predict {v['predict_s'] * 1000:.1f} ms a take")
print()
print(f"(Seed {seed}, {repeats} repeats; ± the standard deviation over the repeats. MiniRocket raw, median: " + "; ".join(times) + ".)")
PY
