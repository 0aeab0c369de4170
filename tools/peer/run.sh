#!/usr/bin/env bash
# gestured beside hmmlearn, measured in one run on this machine:
#   1. the fixed HMM workload of ../shared/peers (fit with 30 updates, score against 14 and
#      100 models, held-out accuracy);
#   2. the few-shot protocol on the real data sets, with the same codebook, symbols,
#      topology and splits (gestured writes them: `gestured eval --export-splits`).
# Builds its own virtual environment (hmmlearn, numpy, scikit-learn) on first use.
#
#   tools/peer/run.sh [DATA_SET...]      (default: the four sets in ../shared/data)
# Env: GESTURED_PEER_VENV (default tools/peer/.venv), PRESET (default paper-b), REPEATS (5),
#      RUNS (3: runs of each part, each side's fastest reported), PEER_OUT (a directory to
#      keep every run's JSON in, per-class fit times included; by default they are removed).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
source "$here/../common.sh"
preset="${PRESET:-paper-b}"
repeats="${REPEATS:-5}"
runs="${RUNS:-3}"
python_venv "${GESTURED_PEER_VENV:-$here/.venv}" "$here/requirements.txt"
# One core, one thread each, so that neither gets help the other does not.
pin=""
if command -v taskset >/dev/null; then pin="taskset -c 0"; fi
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
if [ -n "${PEER_OUT:-}" ]; then
  work="$PEER_OUT"
  mkdir -p "$work"
  rm -f "$work/ranges.txt"
else
  work="$(mktemp -d)"
  trap 'rm -rf "$work"' EXIT
fi

"$py" -c 'import hmmlearn, numpy, scipy, sklearn; print(f"hmmlearn {hmmlearn.__version__}, numpy {numpy.__version__}, scipy {scipy.__version__}, scikit-learn {sklearn.__version__}")'
echo
echo "## The peers' workload (../shared/peers)"
(cd "$work" && "$py" "$shared/peers/gen_workload.py" workload.txt >/dev/null)
# The VM's speed moves by up to 2x within minutes: the two sides run in turn, RUNS times,
# and each figure is the fastest of its runs (the range is printed under the tables).
for i in $(seq "$runs"); do
  $pin "$gestured" peers --workload "$work/workload.txt" --json >"$work/ours.$i.json"
  $pin "$py" "$here/hmm_peer.py" workload "$work/workload.txt" >"$work/theirs.$i.json"
done
"$py" - "$work" "$runs" <<'PY'
import json, sys
work, runs = sys.argv[1], int(sys.argv[2])
all_ours = [json.load(open(f"{work}/ours.{i}.json")) for i in range(1, runs + 1)]
all_theirs = [json.load(open(f"{work}/theirs.{i}.json")) for i in range(1, runs + 1)]

def fastest(runs_, section, key, match):
    """The run-by-run values of `key` for the entry that `match` picks, and the least."""
    values = [next(e for e in r[section] if match(e))[key] for r in runs_]
    return min(values), values

def fit(side, k, impl=None):
    return fastest(side, "fit", "fit_us", lambda e: e["k"] == k and (impl is None or e["implementation"] == impl))

ours, theirs = all_ours[0], all_theirs[0]
ranges = []
print("| fit one class model, 30 updates | k | gestured µs | hmmlearn scaling µs | hmmlearn log (default) µs | ratio scaling | ratio log | accuracy gestured / hmmlearn |")
print("|---|---|---|---|---|---|---|---|")
for f in ours["fit"]:
    k = f["k"]
    (g, gs), (s, ss), (l, _) = fit(all_ours, k), fit(all_theirs, k, "scaling"), fit(all_theirs, k, "log")
    acc = next(t for t in theirs["fit"] if t["k"] == k and t["implementation"] == "scaling")["accuracy"]
    print(f"| | {k} | {g:.1f} | {s:.0f} | {l:.0f} | {s/g:.0f}x | {l/g:.0f}x | {f['accuracy']:.3f} / {acc:.3f} |")
    ranges.append(f"fit k = {k}: gestured {min(gs):.1f}-{max(gs):.1f} µs, hmmlearn scaling {min(ss):.0f}-{max(ss):.0f} µs")
print()
print("| score one sequence against all models | models | gestured µs | hmmlearn score() µs | hmmlearn C forward alone µs | ratio score() | ratio forward |")
print("|---|---|---|---|---|---|---|")
for o in ours["score"]:
    n = o["models"]
    g, gs = fastest(all_ours, "score", "score_us", lambda e: e["models"] == n)
    t, ts = fastest(all_theirs, "score", "score_us", lambda e: e["models"] == n)
    c, _ = fastest(all_theirs, "score", "forward_only_us", lambda e: e["models"] == n)
    print(f"| | {n} | {g:.2f} | {t:.0f} | {c:.1f} | {t/g:.0f}x | {c/g:.0f}x |")
    ranges.append(f"score {n} models: gestured {min(gs):.2f}-{max(gs):.2f} µs, hmmlearn score() {min(ts):.0f}-{max(ts):.0f} µs")
print()
print(f"(Each figure the fastest of {runs} runs, the two sides in turn; their ranges: " + "; ".join(ranges) + ".)")
PY

echo
echo "## Few-shot protocol, preset $preset, same codebooks, symbols, topology and splits"
data_sets "$@"
echo "| data set | k | accuracy gestured / hmmlearn | fit µs gestured / hmmlearn (ratio) | score µs gestured / hmmlearn (ratio) |"
echo "|---|---|---|---|---|"
# Like the workload, each set runs RUNS times, the two sides in turn: the splits, symbols
# and accuracies are the same every run; each time is the fastest run's median.
for d in "${sets[@]}"; do
  set_name="$(basename "$d")"
  for i in $(seq "$runs"); do
    $pin "$gestured" eval --data "$d" --preset "$preset" --repeats "$repeats" --export-splits "$work/$set_name.splits.$i.json" 2>/dev/null
    $pin "$py" "$here/hmm_peer.py" splits "$work/$set_name.splits.$i.json" >"$work/$set_name.peer.$i.json"
  done
  "$py" - "$work/$set_name" "$runs" <<'PY'
import json, sys, statistics as st
prefix, runs = sys.argv[1], int(sys.argv[2])
work = prefix.rsplit("/", 1)[0]
ours = [json.load(open(f"{prefix}.splits.{i}.json")) for i in range(1, runs + 1)]
theirs = [json.load(open(f"{prefix}.peer.{i}.json")) for i in range(1, runs + 1)]
ks = sorted({s["k"] for s in ours[0]["splits"]})

def fastest(runs_, key):
    """Per run, the median of `key` over the splits; the least of those, and all."""
    medians = [st.median(x[key] for x in r) for r in runs_]
    return min(medians), medians

ranges = []
for k in ks:
    g = [[s["gestured"] for s in o["splits"] if s["k"] == k] for o in ours]
    h = [[r for r in t["results"] if r["k"] == k] for t in theirs]
    acc_g, acc_h = st.mean(x["accuracy"] for x in g[0]), st.mean(x["accuracy"] for x in h[0])
    (fit_g, fgs), (fit_h, fhs) = fastest(g, "fit_us"), fastest(h, "fit_us")
    (sc_g, _), (sc_h, _) = fastest(g, "score_us"), fastest(h, "score_us")
    print(f"| {ours[0]['dataset']} | {k} | {acc_g:.3f} / {acc_h:.3f} | {fit_g:.0f} / {fit_h:.0f} ({fit_h/fit_g:.0f}x) | {sc_g:.1f} / {sc_h:.0f} ({sc_h/sc_g:.0f}x) |")
    ranges.append(f"k = {k} fits {min(fgs):.0f}-{max(fgs):.0f} / {min(fhs):.0f}-{max(fhs):.0f} µs")
with open(f"{work}/ranges.txt", "a") as out:
    out.write(f"{ours[0]['dataset']}: " + "; ".join(ranges) + "\n")
PY
done
echo
echo "(Each time the fastest of $runs runs, the two sides in turn; the fits' ranges over the runs, gestured / hmmlearn:"
cat "$work/ranges.txt"
echo ")"
