#!/usr/bin/env bash
# Profiles the per-reading path of `gestured serve` beside the bare tokio server of
# benches/io_floor.rs with perf, and prints each server's CPU per reading by step (kernel,
# tokio, allocation and copies, JSON, segmenter, framing, the rest).
#   tools/floor-profile.sh [GLOVES] [SECONDS]     (default 200 10)
set -euo pipefail
cd "$(dirname "$0")/.."
gloves="${1:-200}" secs="${2:-10}" hz=1999
bin="$(cargo bench --bench io_floor --no-run 2>&1 | grep Executable | awk '{print $NF}' | tr -d '()')"
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
perf record -F "$hz" -g -o "$out/perf.data" -- "$bin" --gloves "$gloves" --seconds "$secs" 2>/dev/null | tee "$out/summary"
serve="$(grep -o '[0-9]* sent in all, ' "$out/summary" | awk '{print $1}')"
bare="$(grep -o '[0-9]* sent in all)' "$out/summary" | awk '{print $1}')"
perf script -i "$out/perf.data" -F pid,tid,comm,ip,sym,dso --max-stack=1 2>/dev/null \
  | python3 tools/floor_steps.py "$serve" "$bare" "$hz"
