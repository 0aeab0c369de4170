# Sourced by the tools that run Python beside gestured (tools/peer, tools/study).
# Sets `root` (the repository), `shared` (../shared beside it) and `gestured` (the release
# binary, built first), and gives:
#   python_venv DIR REQUIREMENTS builds a virtual environment at DIR with the exact versions
#                                pinned in the REQUIREMENTS file (again whenever that file
#                                changes); sets `py`
#   data_sets ARG...             the arguments, or every set in ../shared/data; sets `sets`
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
shared="$root/../shared"
cargo build --release --quiet --manifest-path "$root/Cargo.toml"
gestured="$root/target/release/gestured"

python_venv() {
  local dir="$1" requirements="$2"
  [ -x "$dir/bin/python" ] || python3 -m venv "$dir"
  if ! cmp -s "$requirements" "$dir/requirements.txt"; then
    "$dir/bin/pip" install --quiet -r "$requirements"
    cp "$requirements" "$dir/requirements.txt"
  fi
  py="$dir/bin/python"
}

data_sets() {
  sets=("$@")
  if [ ${#sets[@]} -eq 0 ]; then
    for d in "$shared"/data/*/; do [ -f "$d/INFO.json" ] && sets+=("$d"); done
  fi
}
