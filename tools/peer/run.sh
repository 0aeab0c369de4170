#!/usr/bin/env bash
# gestured beside hmmlearn, measured in one run on this machine:
#   1. the fixed HMM workload of ../shared/peers (fit with 30 updates, score against 14 and
#      100 models, held-out accuracy);
#   2. the few-shot protocol on the real data sets, with the same codebook, symbols,
#      topology and splits (gestured writes them: `gestured eval --export-splits`).
# Builds its own virtual environment (hmmlearn, numpy, scikit-learn) on first use.
#
#   tools/peer/run.sh [DATA_SET...]      (default: the four sets in ../shared/data)
# Env: GESTURED_PEER_VENV (default tools/peer/.venv), PRESET (default paper-b), REPEATS (5).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
source "$here/../common.sh"
preset="${PRESET:-paper-b}"
repeats="${REPEATS:-5}"
python_venv "${GESTURED_PEER_VENV:-$here/.venv}" "$here/requirements.txt"
# One core, one thread each, so that neither gets help the other does not.
pin=""
if command -v taskset >/dev/null; then pin="taskset -c 0"; fi
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

"$py" -c 'import hmmlearn, numpy, scipy, sklearn; print(f"hmmlearn {hmmlearn.__version__}, numpy {numpy.__version__}, scipy {scipy.__version__}, scikit-learn {sklearn.__version__}")'
echo
echo "## The peers' workload (../shared/peers)"
(cd "$work" && "$py" "$shared/peers/gen_workload.py" workload.txt >/dev/null)
$pin "$gestured" peers --workload "$work/workload.txt" --json >"$work/ours.json"
$pin "$py" "$here/hmm_peer.py" workload "$work/workload.txt" >"$work/theirs.json"
"$py" - "$work/ours.json" "$work/theirs.json" <<'PY'
import json, sys
ours, theirs = (json.load(open(p)) for p in sys.argv[1:3])
print("| fit one class model, 30 updates | k | gestured µs | hmmlearn scaling µs | hmmlearn log (default) µs | ratio scaling | ratio log | accuracy gestured / hmmlearn |")
print("|---|---|---|---|---|---|---|---|")
for f in ours["fit"]:
    s = next(t for t in theirs["fit"] if t["k"] == f["k"] and t["implementation"] == "scaling")
    l = next(t for t in theirs["fit"] if t["k"] == f["k"] and t["implementation"] == "log")
    print(f"| | {f['k']} | {f['fit_us']:.1f} | {s['fit_us']:.0f} | {l['fit_us']:.0f} | {s['fit_us']/f['fit_us']:.0f}x | {l['fit_us']/f['fit_us']:.0f}x | {f['accuracy']:.3f} / {s['accuracy']:.3f} |")
print()
print("| score one sequence against all models | models | gestured µs | hmmlearn score() µs | hmmlearn C forward alone µs | ratio score() | ratio forward |")
print("|---|---|---|---|---|---|---|")
for o in ours["score"]:
    t = next(t for t in theirs["score"] if t["models"] == o["models"])
    print(f"| | {o['models']} | {o['score_us']:.2f} | {t['score_us']:.0f} | {t['forward_only_us']:.1f} | {t['score_us']/o['score_us']:.0f}x | {t['forward_only_us']/o['score_us']:.0f}x |")
PY

echo
echo "## Few-shot protocol, preset $preset, same codebooks, symbols, topology and splits"
data_sets "$@"
echo "| data set | k | accuracy gestured / hmmlearn | fit µs gestured / hmmlearn (ratio) | score µs gestured / hmmlearn (ratio) |"
echo "|---|---|---|---|---|"
for d in "${sets[@]}"; do
  $pin "$gestured" eval --data "$d" --preset "$preset" --repeats "$repeats" --export-splits "$work/splits.json" 2>/dev/null
  $pin "$py" "$here/hmm_peer.py" splits "$work/splits.json" >"$work/peer.json"
  "$py" - "$work/splits.json" "$work/peer.json" <<'PY'
import json, sys, statistics as st
ours, theirs = (json.load(open(p)) for p in sys.argv[1:3])
ks = sorted({s["k"] for s in ours["splits"]})
for k in ks:
    g = [s["gestured"] for s in ours["splits"] if s["k"] == k]
    h = [r for r in theirs["results"] if r["k"] == k]
    acc_g, acc_h = st.mean(x["accuracy"] for x in g), st.mean(x["accuracy"] for x in h)
    fit_g, fit_h = st.median(x["fit_us"] for x in g), st.median(x["fit_us"] for x in h)
    sc_g, sc_h = st.median(x["score_us"] for x in g), st.median(x["score_us"] for x in h)
    print(f"| {ours['dataset']} | {k} | {acc_g:.3f} / {acc_h:.3f} | {fit_g:.0f} / {fit_h:.0f} ({fit_h/fit_g:.0f}x) | {sc_g:.1f} / {sc_h:.0f} ({sc_h/sc_g:.0f}x) |")
PY
done
