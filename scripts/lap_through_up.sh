#!/usr/bin/env bash
# A whole-lap optimisation through `apex up` (coordinator, in-process workers
# and dashboard in one process, as a team runs it on one machine): submits the
# lap with the budget `apex lap optimize` recommends, waits for it, prints the
# wall time and the lap's report. Usage:
#
#   cargo build --release -p apex
#   scripts/lap_through_up.sh [TRACK] [OUT_DIR]      # TRACK: BrandsHatch (default), Oschersleben, Norisring
#
# Compare with the same lap run locally:
#   target/release/apex lap optimize --track data/tracks/racetrack-database/TRACK.csv --out DIR
set -euo pipefail
cd "$(dirname "$0")/.."
track=${1:-BrandsHatch}
out=${2:-out/lap-through-up-$track}
apex=target/release/apex
[ -x "$apex" ] || { echo "build first: cargo build --release -p apex" >&2; exit 2; }
. scripts/service_lib.sh
data=$(mktemp -d)
port=$(free_port)
export APEX_URL="http://127.0.0.1:$port"
export APEX_TOKEN="lap-through-up-$(date +%s%N)-0123456789abcdef"
APEX_ADMIN_TOKEN=$APEX_TOKEN "$apex" up --data "$data" --bind "127.0.0.1:$port" > "$data/up.log" 2>&1 &
up=$!
trap 'kill $up 2>/dev/null; wait $up 2>/dev/null; rm -rf "$data"' EXIT
wait_ready
cat > "$data/lap.json" <<JSON
{"name": "$track", "problem": {"name": "section", "options": {"track": "$track"}},
 "algorithm": {"population": 30, "evaluations": 930, "seed": 1}}
JSON
start=$(now)
id=$("$apex" lap submit "$data/lap.json" | tail -n 1)
while :; do
  status=$("$apex" lap show "$id" --json | python3 -c 'import json,sys; print(json.load(sys.stdin)["status"])')
  case $status in completed|failed|cancelled) break ;; esac
  sleep 2
done
end=$(now)
"$apex" lap show "$id"
mkdir -p "$out"
"$apex" lap result "$id" --out "$out" > /dev/null
python3 - "$out/lap.json" "$start" "$end" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
wall = float(sys.argv[3]) - float(sys.argv[2])
print(f"wall {wall:.1f} s ({wall / 60:.2f} min); lap {r['lap_time_s']:.3f} s, re-simulated {r['resimulated_lap_time_s']:.3f} s, "
      f"baseline {r['baseline_lap_time_s']:.3f} s, QSS {r['qss_lap_time_s']:.3f} s, gap closed {r['gap_closed_percent']:.0f} %, "
      f"vs QSS {r['vs_qss_percent']:+.2f} %, feasible {r['feasible']}, {r['evaluations']} evaluations")
PY
