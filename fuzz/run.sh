#!/usr/bin/env bash
# Runs every fuzz target for SECONDS each (default 600), corpora seeded from fuzz/seeds
# (proto/examples transcripts, glove byte streams, a real bank directory's files).
# Needs a nightly toolchain and cargo-fuzz (cargo install cargo-fuzz).
#   fuzz/run.sh [SECONDS] [TARGET...]
set -euo pipefail
cd "$(dirname "$0")"
secs="${1:-600}"
shift || true
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(protocol glove_parser bank_loader)
for t in "${targets[@]}"; do
  mkdir -p "corpus/$t"
  case "$t" in
    bank_loader) max_len=200000 ;;
    protocol) max_len=65536 ;;
    *) max_len=4096 ;;
  esac
  echo "== $t for ${secs}s"
  # The protocol target starts from the transcripts themselves.
  seeds="seeds/$t"
  [ "$t" = protocol ] && seeds="../proto/examples"
  cargo +nightly fuzz run -O "$t" "corpus/$t" "$seeds" -- \
    -max_total_time="$secs" -max_len="$max_len" -rss_limit_mb=2048 -print_final_stats=1
done
