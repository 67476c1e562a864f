#!/usr/bin/env bash
# The fleet bench across the compose deployment's routers: brings up the
# hospital deployment (deploy/: three nodes, each with its router, three
# robots), runs `ward bench-fleet --attach` in the ward node's monitor (the
# raw Zenoh reference's echo, `--echo`, in the ops node's monitor, so that
# the ping crosses the routers as an operator's command does), samples every
# product container's CPU and memory (docker stats) through the window, and
# prints the run as bench-fleet's JSON with the cost per robot filled in:
# the routers, sim, sensor gateway, teleop gateways, robot agents and learner
# (not the monitors, the bench's instruments, nor Prometheus).
#
# Usage: bench/compose_fleet.sh [DURATION_S] > run.json
# Environment: WARD_BIN (the binary to ship; default: cargo build --release),
# WARD_DELAY (the emulated link's delay, default 0: the platform's own cost).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
DEPLOY="$ROOT/deploy"
DUR="${1:-120}"
export WARD_PROJECT="${WARD_PROJECT:-wardbench}"
export WARD_IMAGE="${WARD_IMAGE:-ward:bench}"
export WARD_DELAY="${WARD_DELAY:-0}"
export WARD_CONTROLLER=ddpg
export WARD_DASHBOARD_PORT="${WARD_DASHBOARD_PORT:-18081}"
# A learner at work in the window, and rollouts whose watch ends inside it.
export WARD_LEARNER_WARMUP_TRANSITIONS="${WARD_LEARNER_WARMUP_TRANSITIONS:-100}"
export WARD_ROLLOUT_WATCH_S="${WARD_ROLLOUT_WATCH_S:-20}"
BIN="${WARD_BIN:-}"
if [[ -z "$BIN" ]]; then
    (cd "$ROOT" && cargo build --release -p ward >&2)
    BIN="$ROOT/target/release/ward"
fi
TMP="$(mktemp -d /tmp/ward-compose-bench.XXXXXX)"
hs() { "$DEPLOY/hospital.sh" "$@"; }
cleanup() { hs compose down -v >/dev/null 2>&1 || true; }
trap cleanup EXIT
cname() { echo "${WARD_PROJECT}_$1_1"; }

cleanup
"$DEPLOY/base-image.sh" >&2
"$DEPLOY/certs.sh" >&2
hs image "$BIN" >&2
hs compose up -d >&2
if ! docker inspect "$(cname router-ward)" >/dev/null 2>&1; then
    cname() { echo "${WARD_PROJECT}-$1-1"; }
fi
hs wait 180 >&2
echo "compose-fleet: deployment healthy; echo on the ops node, observer on the ward node" >&2
docker exec -d "$(cname monitor-ops)" ward bench-fleet --echo
docker exec "$(cname monitor-ward)" ward bench-fleet --attach --robots 3 \
    --duration-s "$DUR" --settle-s 15 >"$TMP/run.json" 2>"$TMP/attach.err" &
observer=$!
until grep -q "window open" "$TMP/attach.err" 2>/dev/null; do
    kill -0 "$observer" 2>/dev/null || break
    sleep 1
done
: >"$TMP/stats.txt"
while kill -0 "$observer" 2>/dev/null && ! grep -q "window closed" "$TMP/attach.err"; do
    docker stats --no-stream --format '{{.Name}} {{.CPUPerc}} {{.MemUsage}}' >>"$TMP/stats.txt"
    echo "---" >>"$TMP/stats.txt"
done
wait "$observer" || { cat "$TMP/attach.err" >&2; echo "compose-fleet: the observer failed" >&2; exit 1; }
python3 - "$TMP/run.json" "$TMP/stats.txt" "$WARD_PROJECT" <<'PY'
import json, re, sys
run = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
project = sys.argv[3]
unit = {"B": 1 / 2**20, "KiB": 1 / 1024, "MiB": 1.0, "GiB": 1024.0, "kB": 1e3 / 2**20, "MB": 1e6 / 2**20, "GB": 1e9 / 2**20}
samples, cur = [], {}
for line in open(sys.argv[2]):
    line = line.strip()
    if line == "---":
        if cur:
            samples.append(cur)
        cur = {}
        continue
    m = re.match(r"(\S+) ([\d.]+)% ([\d.]+)(\w+) /", line)
    if not m or not m.group(1).startswith(project):
        continue
    service = re.sub(rf"^{project}[-_]|[-_]1$", "", m.group(1))
    if service.startswith("monitor") or service == "prometheus":
        continue
    cur[service] = (float(m.group(2)), float(m.group(3)) * unit.get(m.group(4), float("nan")))
if not samples:
    sys.exit("compose-fleet: no container statistics in the window")
services = sorted(set().union(*samples))
mean = lambda xs: sum(xs) / len(xs)
per = {s: {"cpu_pct": mean([x[s][0] for x in samples if s in x]),
           "rss_mb": mean([x[s][1] for x in samples if s in x])} for s in services}
cpu = sum(p["cpu_pct"] for p in per.values())
rss = sum(p["rss_mb"] for p in per.values())
n = run["robots"]
run.update(cpu_total_pct=cpu, cpu_pct_per_robot=cpu / n, rss_mb=rss, rss_mb_per_robot=rss / n,
           stats_samples=len(samples), containers=per)
print(json.dumps({"deployment": "compose", "runs": [run]}, indent=1))
PY
