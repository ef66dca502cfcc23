#!/usr/bin/env bash
# How long `apex up --demo` takes for its paper-corner job, against
# `apex optimize` with the same settings (population 100, 100 generations,
# seed 1, preset gamultiobj), one after the other on this machine. Prints
# both wall times and their ratio. Usage:
#
#   cargo build --release -p apex
#   scripts/demo_timing.sh [THREADS]        # default: all cores
#
# The demo's time runs from `apex up` being started (fresh data folder) to
# the paper-corner job's completion; it includes the start-up and the small
# ZDT1 demo job that runs beside it. Nothing else should run meanwhile.
set -euo pipefail
cd "$(dirname "$0")/.."
threads=${1:-$(nproc)}
apex=${APEX_BIN:-$PWD/target/release/apex}
[ -x "$apex" ] || { echo "build first: cargo build --release -p apex" >&2; exit 2; }
work=$(mktemp -d)
up=""
cleanup() { [ -n "$up" ] && { kill "$up" 2>/dev/null || true; wait "$up" 2>/dev/null || true; }; rm -rf "$work"; }
trap cleanup EXIT
. scripts/service_lib.sh

t0=$(now)
RAYON_NUM_THREADS=$threads "$apex" optimize --problem corner --population 100 --generations 100 \
  --seed 1 --preset gamultiobj --out "$work/local" > /dev/null
local_wall=$(echo "$(now) - $t0" | bc -l)

port=$(free_port)
export APEX_URL="http://127.0.0.1:$port"
export APEX_TOKEN="demo-timing-$(date +%s%N)-0123456789abcdef"
t0=$(now)
APEX_ADMIN_TOKEN=$APEX_TOKEN "$apex" up --demo --data "$work/up" --bind "127.0.0.1:$port" \
  --threads "$threads" > "$work/up.log" 2>&1 &
up=$!
wait_ready
id=""
until [ -n "$id" ]; do
  id=$(curl -sf -H "authorization: Bearer $APEX_TOKEN" "$APEX_URL/api/v1/jobs" |
    python3 -c 'import json,sys; print(next((j["id"] for j in json.load(sys.stdin) if j["name"] == "paper-corner"), ""))')
  [ -n "$id" ] || sleep 0.05
done
wait_job_end "$id"
up_wall=$(echo "$(now) - $t0" | bc -l)
status=$(curl -sf -H "authorization: Bearer $APEX_TOKEN" "$APEX_URL/api/v1/jobs/$id" |
  python3 -c 'import json,sys; print(json.load(sys.stdin)["status"])')
[ "$status" = completed ] || { echo "paper-corner: $status" >&2; exit 1; }
printf 'paper-corner demo (population 100, 100 generations, %s threads)\n' "$threads"
printf '  apex optimize     %6.1f s\n' "$local_wall"
printf '  apex up --demo    %6.1f s   %.2fx (from start-up, with the ZDT1 demo beside it)\n' \
  "$up_wall" "$(echo "$up_wall / $local_wall" | bc -l)"
