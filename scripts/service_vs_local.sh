#!/usr/bin/env bash
# The paper's corner optimisation three ways on this machine, one after the
# other with the same settings: `apex optimize` (local), `apex up` (coordinator
# and in-process workers in one process) and `apex serve` + one `apex worker`.
# Prints each wall time, its ratio to the local run, the CPU the processes
# used, and whether the three fronts are the same to the bit. Usage:
#
#   cargo build --release -p apex
#   scripts/service_vs_local.sh [EVALUATIONS] [POPULATION] [THREADS]   # defaults 10000 100 all cores
#
# APEX_BIN=PATH runs another apex binary (an older build, say).
# WORKER_BATCH=N gives `apex worker` a fixed `--batch N` (default: its own);
# WORKERS=K runs K worker processes sharing the THREADS (default 1).
# ROUNDS=R runs the three R times in turn and ends with the median ratios
# (on a shared machine whose speed drifts, one round's ratios can mislead).
#
# Nothing else should run on the machine meanwhile: the ratios are what this
# measures (issue "The paper's run through the service as fast as on its own").
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${ROUNDS:-1}
case "$rounds" in
  '' | *[!0-9]* | 0) echo "ROUNDS must be a whole number of at least 1, not '$rounds'" >&2; exit 2 ;;
esac
if [ "$rounds" -gt 1 ]; then
  all=$(mktemp)
  status=0
  for round in $(seq "$rounds"); do
    echo "round $round of $rounds"
    ROUNDS=1 "$0" "$@" | tee -a "$all" || status=1
  done
  python3 - "$all" <<'PY'
import re, statistics, sys
text = open(sys.argv[1]).read()
up = [float(x) for x in re.findall(r"apex up +[\d.]+ s +([\d.]+)x", text)]
serve = [float(x) for x in re.findall(r"apex serve \+ workers +[\d.]+ s +([\d.]+)x", text)]
cpu = [float(x) for x in re.findall(r"\((\d+) us/evaluation\)", text)]
if up and serve and cpu:
    print(f"median of {len(up)} rounds: apex up {statistics.median(up):.2f}x, "
          f"serve + workers {statistics.median(serve):.2f}x, "
          f"coordinator cpu {statistics.median(cpu):.0f} us/evaluation")
PY
  rm -f "$all"
  exit "$status"
fi
evaluations=${1:-10000}
population=${2:-100}
threads=${3:-$(nproc)}
apex=${APEX_BIN:-$PWD/target/release/apex}
[ -x "$apex" ] || { echo "build first: cargo build --release -p apex" >&2; exit 2; }
work=$(mktemp -d)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; wait "$p" 2>/dev/null || true; done
  rm -rf "$work"
}
trap cleanup EXIT

. scripts/service_lib.sh
job_json() {
  cat > "$work/job.json" <<JSON
{"name": "corner-$1", "problem": {"name": "corner"},
 "algorithm": {"population": $population, "evaluations": $evaluations, "seed": 1}}
JSON
}
# Submits the job with $APEX_URL/$APEX_TOKEN, waits for it, writes its front as JSON to $1.
# It waits on the job's event stream (`wait_job_end`: the local run has no
# poller, so the service run has none either).
run_job() {
  local id status
  id=$("$apex" job submit "$work/job.json" | tail -n 1)
  wait_job_end "$id"
  status=$("$apex" job show "$id" --json | python3 -c 'import json,sys; print(json.load(sys.stdin)["status"])')
  [ "$status" = completed ] || { echo "job $id $status" >&2; exit 1; }
  "$apex" job front "$id" --json > "$1"
}

# ---- local
t0=$(now)
/usr/bin/time -f '%U %S' -o "$work/local.cpu" \
  "$apex" optimize --problem corner --population "$population" --evaluations "$evaluations" \
  --seed 1 --out "$work/local" > /dev/null
t1=$(now)
local_wall=$(echo "$t1 - $t0" | bc -l)
local_cpu=$(awk '{print $1 + $2}' "$work/local.cpu")

# ---- apex up
port=$(free_port)
export APEX_URL="http://127.0.0.1:$port"
export APEX_TOKEN="service-vs-local-$(date +%s%N)-0123456789abcdef"
APEX_ADMIN_TOKEN=$APEX_TOKEN "$apex" up --data "$work/up" --bind "127.0.0.1:$port" --threads "$threads" \
  > "$work/up.log" 2>&1 &
up=$!
pids+=("$up")
wait_ready
job_json up
c0=$(cpu_of "$up"); t0=$(now)
run_job "$work/up-front.json"
t1=$(now); c1=$(cpu_of "$up")
up_wall=$(echo "$t1 - $t0" | bc -l)
up_cpu=$(echo "$c1 - $c0" | bc -l)
kill "$up"; wait "$up" 2>/dev/null || true

# ---- apex serve + apex worker
port=$(free_port)
export APEX_URL="http://127.0.0.1:$port"
worker_token="service-vs-local-worker-$(date +%s%N)-0123456789abcdef"
APEX_ADMIN_TOKEN=$APEX_TOKEN APEX_WORKER_TOKEN=$worker_token "$apex" serve \
  --database "sqlite://$work/serve.db?mode=rwc" --bind "127.0.0.1:$port" > "$work/serve.log" 2>&1 &
serve=$!
pids+=("$serve")
wait_ready
workers=${WORKERS:-1}
per_worker=$(( threads / workers > 0 ? threads / workers : 1 ))
worker_pids=()
for k in $(seq "$workers"); do
  APEX_TOKEN=$worker_token "$apex" worker --coordinator "$APEX_URL" --threads "$per_worker" \
    ${WORKER_BATCH:+--batch "$WORKER_BATCH"} > "$work/worker-$k.log" 2>&1 &
  worker_pids+=($!)
  pids+=($!)
done
workers_cpu() { local sum=0; for p in "${worker_pids[@]}"; do sum=$(echo "$sum + $(cpu_of "$p")" | bc -l); done; echo "$sum"; }
job_json serve
s0=$(cpu_of "$serve"); w0=$(workers_cpu); t0=$(now)
run_job "$work/serve-front.json"
t1=$(now); s1=$(cpu_of "$serve"); w1=$(workers_cpu)
serve_wall=$(echo "$t1 - $t0" | bc -l)
serve_cpu=$(echo "$s1 - $s0" | bc -l)
worker_cpu=$(echo "$w1 - $w0" | bc -l)

python3 - "$work" "$evaluations" "$local_wall" "$local_cpu" "$up_wall" "$up_cpu" \
  "$serve_wall" "$serve_cpu" "$worker_cpu" <<'PY'
import json, sys
work, evals = sys.argv[1], int(sys.argv[2])
lw, lc, uw, uc, sw, sc, wc = map(float, sys.argv[3:])
def points(front):
    return sorted(tuple(p["objectives"]) + tuple(p["x"]) for p in front)
local = json.load(open(f"{work}/local/front.json"))["front"]
local = sorted(tuple(p["objectives"]) + tuple(p["x"]) for p in local)
up = points(json.load(open(f"{work}/up-front.json"))["points"])
serve = points(json.load(open(f"{work}/serve-front.json"))["points"])
print(f"corner, {evals} evaluations")
print(f"  apex optimize          {lw:7.1f} s   cpu {lc:6.1f} s")
print(f"  apex up                {uw:7.1f} s   {uw / lw:.2f}x   process cpu {uc:6.1f} s")
print(f"  apex serve + workers   {sw:7.1f} s   {sw / lw:.2f}x   coordinator cpu {sc:5.1f} s "
      f"({sc / evals * 1e6:.0f} us/evaluation), worker cpu {wc:6.1f} s")
print(f"  fronts: {len(local)} points; apex up {'identical' if up == local else 'DIFFERENT'}, "
      f"serve + worker {'identical' if serve == local else 'DIFFERENT'}")
sys.exit(0 if up == local and serve == local else 1)
PY
