#!/usr/bin/env bash
# Profiles the server's hot path under the load driver with perf: where the CPU goes, by
# thread and by function (self time).
#   tools/profile.sh [GLOVES] [CLIENTS] [SECONDS]     (default 50 5 15)
set -euo pipefail
cd "$(dirname "$0")/.."
gloves="${1:-50}" clients="${2:-5}" secs="${3:-15}"
cargo bench --bench load --no-run --quiet
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
perf record -F 999 -g -o "$out/perf.data" -- \
  cargo bench --quiet --bench load -- --gloves "$gloves" --clients "$clients" --seconds "$secs"
echo "== by thread"
perf report -i "$out/perf.data" --no-children --sort comm --stdio 2>/dev/null | grep -v '^#' | grep -v '^$' | head -12
echo "== by function (self time), top 40"
perf report -i "$out/perf.data" --no-children --sort comm,symbol --stdio -g none 2>/dev/null \
  | grep -v '^#' | grep -v '^$' | head -40
