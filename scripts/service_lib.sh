# Shell helpers the timing scripts share (sourced, not run):
# scripts/service_vs_local.sh, scripts/demo_timing.sh, scripts/lap_through_up.sh,
# scripts/small_batches.sh.

# Seconds since the epoch, with nanoseconds.
now() { date +%s.%N; }

# CPU seconds (user + system) a live process has used so far.
cpu_of() { python3 -c "import os,sys; t=open(f'/proc/{sys.argv[1]}/stat').read().rsplit(')',1)[1].split(); print((int(t[11])+int(t[12]))/os.sysconf('SC_CLK_TCK'))" "$1"; }

# A loopback port nobody listens on right now.
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }

# Waits until the coordinator at $APEX_URL answers /readyz.
wait_ready() { until curl -sf "$APEX_URL/readyz" > /dev/null; do sleep 0.05; done; }

# Waits for job $1 to end on its event stream (one idle connection; the
# stream ends at most 250 ms after the job does), rather than polling with a
# CLI process every few hundred milliseconds: on a 2-core machine whose cores
# the evaluation threads fill, a poller's CPU would be counted against the
# service. Uses $APEX_URL and $APEX_TOKEN.
wait_job_end() {
  curl -sfN -H "authorization: Bearer $APEX_TOKEN" "$APEX_URL/api/v1/jobs/$1/events" > /dev/null
}
