#!/usr/bin/env bash
# gestured's default beside the data README's second study (its third discrete row,
# re-implemented in replica.py) and 1-NN DTW, all on gestured's own splits.
# Builds its own virtual environment (numpy) on first use.
#
#   tools/study/run.sh [DATA_SET...]     (default: the four sets in ../shared/data)
# Env: GESTURED_STUDY_VENV (default tools/study/.venv), SEEDS (default "1"),
#      INCREMENTAL=1 (the replica learns each class's takes one at a time).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
source "$here/../common.sh"
seeds="${SEEDS:-1}"
python_venv "${GESTURED_STUDY_VENV:-$here/.venv}" "$here/requirements.txt"
incremental=()
if [ "${INCREMENTAL:-}" = 1 ]; then incremental=(--incremental); fi
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
data_sets "$@"
for set in "${sets[@]}"; do
  for seed in $seeds; do
    out="$work/$(basename "$set").$seed"
    "$gestured" eval --data "$set" --seed "$seed" --write-splits "$out.splits.json" 2>/dev/null
    "$py" "$here/replica.py" "$set" "$out.splits.json" "${incremental[@]}" >"$out.replica.json"
    "$gestured" eval --data "$set" --seed "$seed" --json 2>/dev/null >"$out.gestured.json"
  done
done
python3 - "$work" <<'PY'
import glob, json, os, sys
rows = {}
for path in sorted(glob.glob(os.path.join(sys.argv[1], "*.gestured.json"))):
    ours = json.load(open(path))
    theirs = json.load(open(path.replace(".gestured.", ".replica.")))
    for r in ours["results"]:
        cell = rows.setdefault((ours["dataset"], r["k"]), [[], [], []])
        cell[0].append(r["accuracy"])
        cell[1].append(theirs["accuracy"][str(r["k"])])
        cell[2].append(r["dtw_accuracy"])
mean = lambda v: sum(v) / len(v)
print("| data set | k | gestured default | the study's method (replica.py) | 1-NN DTW | seeds |")
print("|---|---|---|---|---|---|")
for (name, k), (g, s, d) in sorted(rows.items()):
    print(f"| {name} | {k} | {mean(g):.3f} | {mean(s):.3f} | {mean(d):.3f} | {len(g)} |")
PY
