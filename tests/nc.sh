#!/usr/bin/env bash
# The netcat-style test: start `gestured serve`, pipe proto/examples/basics.jsonl into a
# plain TCP connection (bash's /dev/tcp, so no nc is needed), and check the replies.
# Usage: tests/nc.sh [path/to/gestured]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/release/gestured}
bank=$(mktemp -d)
log=$(mktemp)
trap 'kill "$pid" 2>/dev/null; wait "$pid" 2>/dev/null; rm -rf "$bank" "$log"' EXIT
"$bin" serve --listen 127.0.0.1:0 --bank "$bank" 2>"$log" &
pid=$!
for _ in $(seq 100); do
    port=$(sed -n 's/^gestured: listening on 127.0.0.1:\([0-9]*\)$/\1/p' "$log")
    [ -n "$port" ] && break
    sleep 0.1
done
[ -n "${port:-}" ] || { echo "nc.sh: the server did not start:"; cat "$log"; exit 1; }
exec 3<>"/dev/tcp/127.0.0.1/$port"
cat proto/examples/basics.jsonl >&3
# Every request in basics.jsonl gets exactly one reply; the hello comes first.
want=$(( $(wc -l < proto/examples/basics.jsonl) + 1 ))
replies=()
while [ "${#replies[@]}" -lt "$want" ] && IFS= read -r -t 10 line <&3; do
    replies+=("$line")
done
exec 3<&-
fail=0
check() { # check N PATTERN: reply N matches PATTERN
    if [[ "${replies[$1]:-}" != *$2* ]]; then
        echo "nc.sh: reply $1 should contain $2, got: ${replies[$1]:-<none>}"
        fail=1
    fi
}
check 0 '"type":"hello"'
check 2 '"pong":true'
check 5 '"code":"bad_json"'
check 6 '"code":"unknown_type"'
check 7 '"code":"bad_field"'
check 8 '"code":"not_found"'
check 10 '"gestures_known":0'
[ "$fail" = 0 ] || exit 1
echo "nc.sh: ${#replies[@]} replies as expected"
