#!/usr/bin/env bash
# The same ZDT1 job through `apex serve` + one `apex worker --batch 2`, on
# SQLite and then on PostgreSQL, each on a fresh database. Prints both wall
# times (submission to the job's end), the coordinator's CPU, the ratio
# PostgreSQL / SQLite, and whether the two fronts are the same to the bit
# (exit 1 if not). Usage:
#
#   cargo build --release -p apex
#   scripts/small_batches.sh [EVALUATIONS] [POPULATION] [BATCH]   # defaults 2500 100 2
#
# The PostgreSQL database is created on the server of APEX_TEST_POSTGRES_URL
# (default postgres://postgres@127.0.0.1:5432/test) under a name of its own
# and dropped afterwards. APEX_BIN=PATH runs another apex binary; RUNS=N
# repeats the pair N times (SQLite, PostgreSQL, SQLite, …), each on fresh
# databases. RUST_LOG reaches the coordinator and the worker; KEEP_LOGS=DIR
# keeps their logs, the coordinator's /metrics at the job's end and the
# fronts there. The fronts are compared as JSON
# text but for their job ids (exact: numbers are printed shortest-exact).
#
# Target (issue 18): PostgreSQL no slower than 1.5x SQLite.
set -euo pipefail
cd "$(dirname "$0")/.."
evaluations=${1:-2500}
population=${2:-100}
batch=${3:-2}
runs=${RUNS:-1}
apex=${APEX_BIN:-$PWD/target/release/apex}
[ -x "$apex" ] || { echo "build first: cargo build --release -p apex" >&2; exit 2; }
pg_base=${APEX_TEST_POSTGRES_URL:-postgres://postgres@127.0.0.1:5432/test}
work=$(mktemp -d)
pids=()
databases=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; wait "$p" 2>/dev/null || true; done
  for d in "${databases[@]}"; do psql -q "$pg_base" -c "DROP DATABASE IF EXISTS $d" > /dev/null 2>&1 || true; done
  rm -rf "$work"
}
trap cleanup EXIT
. scripts/service_lib.sh

# The server of $pg_base with database $1.
pg_url() { python3 -c 'import sys, urllib.parse as u; p = u.urlsplit(sys.argv[1]); print(u.urlunsplit(p._replace(path="/" + sys.argv[2])))' "$pg_base" "$1"; }

cat > "$work/job.json" <<JSON
{"name": "small-batches", "problem": {"name": "zdt1"},
 "algorithm": {"population": $population, "evaluations": $evaluations, "seed": 1}}
JSON

# Runs the job on a fresh coordinator over database URL $2; label $1. Sets
# `wall` and `cpu`, and writes the front to $work/$1.front.json.
run_on() {
  local label=$1 database=$2 port serve worker id status t0 c0
  port=$(free_port)
  export APEX_URL="http://127.0.0.1:$port"
  export APEX_TOKEN="small-batches-$(date +%s%N)-0123456789abcdef"
  local worker_token="small-batches-worker-$(date +%s%N)-0123456789abcdef"
  APEX_ADMIN_TOKEN=$APEX_TOKEN APEX_WORKER_TOKEN=$worker_token "$apex" serve \
    --database "$database" --bind "127.0.0.1:$port" > "$work/$label.serve.log" 2>&1 &
  serve=$!
  pids+=("$serve")
  wait_ready
  APEX_TOKEN=$worker_token "$apex" worker --coordinator "$APEX_URL" --batch "$batch" \
    > "$work/$label.worker.log" 2>&1 &
  worker=$!
  pids+=("$worker")
  # The worker is registered and its first long-poll parked before the clock starts.
  until curl -sf -H "authorization: Bearer $APEX_TOKEN" "$APEX_URL/api/v1/workers" |
    python3 -c 'import json,sys; sys.exit(0 if json.load(sys.stdin) else 1)' 2> /dev/null; do
    sleep 0.05
  done
  sleep 0.2
  c0=$(cpu_of "$serve"); t0=$(now)
  id=$("$apex" job submit "$work/job.json" | tail -n 1)
  wait_job_end "$id"
  wall=$(echo "$(now) - $t0" | bc -l)
  cpu=$(echo "$(cpu_of "$serve") - $c0" | bc -l)
  status=$("$apex" job show "$id" --json | python3 -c 'import json,sys; print(json.load(sys.stdin)["status"])')
  [ "$status" = completed ] || { echo "$label: job $id $status" >&2; exit 1; }
  "$apex" job front "$id" --json > "$work/$label.front.json"
  # The coordinator's counters (lease and report latencies summed) for KEEP_LOGS.
  curl -s "$APEX_URL/metrics" > "$work/$label.metrics.log" || true
  kill "$worker" "$serve"
  wait "$worker" 2>/dev/null || true
  wait "$serve" 2>/dev/null || true
  if [ -n "${KEEP_LOGS:-}" ]; then mkdir -p "$KEEP_LOGS"; cp "$work/$label".*.log "$work/$label.front.json" "$KEEP_LOGS/"; fi
}

# Whether two `apex job front --json` outputs are the same but for the job id.
same_front() {
  python3 - "$1" "$2" <<'PY'
import json, sys
a, b = (json.load(open(f)) for f in sys.argv[1:])
a.pop("job_id"); b.pop("job_id")
sys.exit(0 if json.dumps(a) == json.dumps(b) else 1)
PY
}

printf 'zdt1, population %s, %s evaluations, one worker (%s threads) with --batch %s\n' \
  "$population" "$evaluations" "$(nproc)" "$batch"
same=1
for run in $(seq "$runs"); do
  run_on "sqlite-$run" "sqlite://$work/sqlite-$run.db?mode=rwc"
  sqlite_wall=$wall sqlite_cpu=$cpu
  db="apex_small_batches_$$_${run}_$(date +%s)"
  databases+=("$db")
  psql -q "$pg_base" -c "CREATE DATABASE $db" > /dev/null
  run_on "postgres-$run" "$(pg_url "$db")"
  pg_wall=$wall pg_cpu=$cpu
  psql -q "$pg_base" -c "DROP DATABASE $db" > /dev/null
  if same_front "$work/sqlite-$run.front.json" "$work/postgres-$run.front.json"; then fronts=identical; else fronts=DIFFERENT; same=0; fi
  printf '  run %s: SQLite %6.2f s (coordinator cpu %5.2f s)   PostgreSQL %6.2f s (coordinator cpu %5.2f s)   %.2fx   fronts %s\n' \
    "$run" "$sqlite_wall" "$sqlite_cpu" "$pg_wall" "$pg_cpu" "$(echo "$pg_wall / $sqlite_wall" | bc -l)" "$fronts"
done
[ "$same" = 1 ]
