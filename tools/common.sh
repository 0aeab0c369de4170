# Sourced by the tools that run Python beside gestured (tools/peer, tools/study).
# Sets `root` (the repository), `shared` (../shared beside it) and `gestured` (the release
# binary, built first), and gives:
#   python_venv DIR PACKAGE...   builds a virtual environment at DIR once; sets `py`
#   data_sets ARG...             the arguments, or every set in ../shared/data; sets `sets`
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
shared="$root/../shared"
cargo build --release --quiet --manifest-path "$root/Cargo.toml"
gestured="$root/target/release/gestured"

python_venv() {
  local dir="$1"
  shift
  if [ ! -x "$dir/bin/python" ]; then
    python3 -m venv "$dir"
    "$dir/bin/pip" install --quiet "$@"
  fi
  py="$dir/bin/python"
}

data_sets() {
  sets=("$@")
  if [ ${#sets[@]} -eq 0 ]; then
    for d in "$shared"/data/*/; do [ -f "$d/INFO.json" ] && sets+=("$d"); done
  fi
}
