#!/usr/bin/env bash
# The hospital chaos test: brings up the compose deployment (deploy/), checks
# its security, then breaks the network and the services on purpose and checks
# that nothing unsafe happens and nothing is lost. Run by
# `cargo test -p ward --test chaos` (so by `cargo test --workspace`), which
# passes the binary cargo built; alone: WARD_BIN=target/release/ward deploy/chaos/chaos.sh
#
# The operator link (emulated by the simulator) carries the delay profile
# $CHAOS_DELAY: 0 → 30 s ramp with jitter and spikes, 20 % loss. On top, in
# order, each followed by a measured recovery:
#   kill -9 learner (docker restarts it), 60 s partition of the ward node
#   (docker network disconnect), kill -9 robot-agent (r1's, the rollout's
#   canary), a 40 s partition of robot r2 alone (its agent off the ward
#   node's network) while r1 and r3 drive on, kill -9 teleop-gateway (the
#   audit trail's owner), kill -9 router-ward, docker pause of the ops node
#   (router-ops + teleop-gateway) for 30 s.
# The fleet is three robots (r1, r2, r3), each with its own agent and
# operator gateway; the learner stages every new version at r1 and watches
# it for $WARD_ROLLOUT_WATCH_S before the others get it.
# Asserts (exit 1 with the reason): 0 collisions; the robot reaches B and
# keeps driving (ddpg, or the spid fallback before a policy arrives or while
# the stall guard benches one); a policy version the learner sends after the
# last fault healed reaches the robot and is put in use; every
# service reconnects within RECOVERY_BOUND_S after each fault heals; the
# learner resumes from its checkpoint; no experience batch is lost (the
# learner has accepted, in order, every batch the robot numbered); no audit
# record is lost (every command the gateway numbered has exactly one row, the
# robot's acks filled theirs, and each command an operator sent through the
# dashboard in a fault window is there); the dashboard, logged in on the
# published port, shows the robot again after each fault; a sensor
# gateway's robot command is dropped and counted, a client without
# credentials cannot connect, and only the dashboard port is published; the
# deployment's Prometheus scrapes all nine services again after the faults
# (the summary's prom_* figures are read from it); 0 collisions in the whole
# fleet; while r2 is cut off it stops, r1's and r3's control loops run on
# and at least one of them drives (the traffic rule may hold the other for
# r2), and the learner keeps taking experience; no version is promoted on a watch of the
# canary that a fault at the canary fell into.
# Writes $ARTIFACTS/{timeline.txt,summary.json,logs/*.log,human-commands.jsonl,audit-*.json}.
# Needs docker (with compose), curl-free python3 (deploy/chaos/dash.py is the dashboard client).
set -euo pipefail
[[ "${CHAOS_TRACE:-0}" == 1 ]] && set -x
HERE="$(cd "$(dirname "$0")" && pwd)"
DEPLOY="$(dirname "$HERE")"
ROOT="$(dirname "$DEPLOY")"
ARTIFACTS="${ARTIFACTS:-$ROOT/target/artifacts/chaos}"
export WARD_PROJECT="${WARD_PROJECT:-wardchaos}"
export WARD_IMAGE="${WARD_IMAGE:-ward:chaos}"
export WARD_CONTROLLER="${WARD_CONTROLLER:-ddpg}"
export WARD_DELAY="${CHAOS_DELAY:-ramp:0:30:240,jitter:0.5,spikes:0.01:10:5,loss:0.2}"
export WARD_DASHBOARD_PORT="${WARD_DASHBOARD_PORT:-18080}"
# The learner starts updating after 60 transitions (30 s of driving) rather
# than the paper's 1000, so the faults after the learner's hit a robot driving
# a learned policy (the script waits for the first one, up to POLICY_WAIT_S).
export WARD_LEARNER_WARMUP_TRANSITIONS="${WARD_LEARNER_WARMUP_TRANSITIONS:-60}"
# A watch short enough that versions are promoted (or rolled back) between
# the faults, so the check that none is promoted across one has cases.
export WARD_ROLLOUT_WATCH_S="${WARD_ROLLOUT_WATCH_S:-40}"
POLICY_WAIT_S="${POLICY_WAIT_S:-120}"
# The dashboard is HTTPS, its certificate (localhost) checked against the hospital CA.
export DASH_URL="https://localhost:$WARD_DASHBOARD_PORT"
export DASH_CA="$DEPLOY/keystore/ca.pem"
RECOVERY_BOUND_S="${RECOVERY_BOUND_S:-15}"
PARTITION_S="${PARTITION_S:-60}"
PAUSE_S="${PAUSE_S:-30}"
ROBOT_PARTITION_S="${ROBOT_PARTITION_S:-40}"
SITE=gh1 ROBOT=r1
ALL="sim/main,sensor-gateway/main,teleop-gateway/main,robot-agent/$ROBOT,learner/main,robot-agent/r2,robot-agent/r3,teleop-gateway/r2,teleop-gateway/r3"
SERVICES="router-ops teleop-gateway teleop-gateway-r2 teleop-gateway-r3 monitor-ops router-ward sim sensor-gateway robot-agent robot-agent-r2 robot-agent-r3 monitor-ward router-compute learner prometheus"
# The canary's faults (the ward partition, its agent's kill), as "start heal"
# in Unix seconds: a promotion must rest on a watch that began after the
# last of them healed.
CANARY_FAULTS=()
now_s() { date +%s.%N; }

mkdir -p "$ARTIFACTS/logs"
: >"$ARTIFACTS/timeline.txt"
T0=$SECONDS
FAILS=()
SUMMARY=()
LAST_RECOVERED=0

say() { printf 'T+%4ds  %s\n' $((SECONDS - T0)) "$*" | tee -a "$ARTIFACTS/timeline.txt"; }
fail() { say "FAIL: $*"; FAILS+=("$*"); }
kv() { SUMMARY+=("\"$1\": $2"); }

command -v python3 >/dev/null || { echo "chaos: python3 is not installed: the dashboard client deploy/chaos/dash.py needs it" >&2; exit 2; }
command -v docker >/dev/null || { echo "chaos: docker is not installed: the chaos test needs a Docker engine" >&2; exit 2; }
docker info >/dev/null 2>&1 || { echo "chaos: the Docker engine is not reachable (is dockerd running?)" >&2; exit 2; }
[[ -n "${WARD_BIN:-}" && -x "$WARD_BIN" ]] || { echo "chaos: WARD_BIN must name the ward binary to ship" >&2; exit 2; }
hs() { "$DEPLOY/hospital.sh" "$@"; }
cname() { echo "${WARD_PROJECT}_$1_1"; }
# Containers are named <project>_<service>_1 by docker-compose v1 and <project>-<service>-1 by v2.
resolve_names() {
    if ! docker inspect "$(cname router-ward)" >/dev/null 2>&1; then
        cname() { echo "${WARD_PROJECT}-$1-1"; }
    fi
}
net() { docker network ls --format '{{.Name}}' | grep -E "^${WARD_PROJECT}_$1\$" | head -1; }
probe() { # probe <monitor-service> args...
    docker exec "$(cname "$1")" ward probe "${@:2}"
}
last_watch() { docker logs --tail 3 "$(cname "$1")" 2>/dev/null | g '^{' | tail -1; }
json_num() { { grep -o "\"$2\":[-0-9.eE+]*" <<<"$1" || true; } | head -1 | cut -d: -f2; }
# grep that never fails the script (set -e, pipefail) when nothing matches.
g() { grep "$@" || true; }
collect_logs() {
    for s in $SERVICES; do
        docker logs "$(cname "$s")" >"$ARTIFACTS/logs/$s.log" 2>&1 || true
    done
}
cleanup() {
    collect_logs
    if [[ "${KEEP:-0}" != 1 ]]; then hs compose down -v >/dev/null 2>&1 || true; fi
}

# Measures how long until every service is alive (and fresh telemetry is seen)
# from a monitor's vantage point; asserts the bound.
recover() { # recover <what> <monitor> <telemetry view> [alive list]
    local what="$1" mon="$2" view="$3" alive="${4:-$ALL}" out el
    if out="$(probe "$mon" wait --alive "$alive" --telemetry "$view" --timeout-s 120)"; then
        el="$(json_num "$out" elapsed_s)"
        LAST_RECOVERED=1
        say "recovered after $what: all services alive and $view telemetry flowing at $mon in ${el} s"
        kv "recovery_${what// /_}_s" "$el"
        if awk "BEGIN{exit !($el > $RECOVERY_BOUND_S)}"; then
            fail "recovery after $what took ${el} s > bound ${RECOVERY_BOUND_S} s"
        fi
    else
        LAST_RECOVERED=0
        fail "no recovery after $what within 120 s: $out"
        kv "recovery_${what// /_}_s" null
    fi
}

# What the robot drives with now (its own telemetry on the ward node).
driving() {
    local t
    t="$(g -o '"tel":{[^}]*}' <<<"$(last_watch monitor-ward)")"
    local c p
    c="$(g -o '"controller":"[a-z]*"' <<<"$t" | cut -d'"' -f4)"
    p="$(g -o '"policy_version":[0-9a-z]*' <<<"$t" | cut -d: -f2)"
    if [[ -z "$p" || "$p" == null ]]; then echo "${c:-?} (spid fallback: no policy yet)"; else echo "$c (policy v$p)"; fi
}
FAULTS_UNDER_DDPG=0 FAULTS=0
fault_ctl() { # records what the robot drove with when a fault struck
    local d; d="$(driving)"
    FAULTS=$((FAULTS + 1))
    [[ "$d" == *"policy v"* ]] && FAULTS_UNDER_DDPG=$((FAULTS_UNDER_DDPG + 1))
    say "  robot driving: $d"
}

# ---------------------------------------------------------------- dashboard client
export DASH_JAR="$ARTIFACTS/dash-cookies.txt"
SENT="$ARTIFACTS/human-commands.jsonl"
dash() { python3 "$HERE/dash.py" "$@"; }
# An operator's harmless command (set_mode to the robot's current mode) through
# the dashboard API: take control, send, release. Its audit row is checked at the end.
human() {
    local o
    o="$(dash command "$1" "$SENT" || true)"
    if [[ "$o" == *'"seq"'* ]]; then
        say "  operator command via the dashboard ($1): accepted, seq $(json_num "${o// /}" seq)"
    else
        say "  operator command via the dashboard ($1): not accepted ($(g -o '"take": [a-zA-Z0-9]*' <<<"$o"), $(g -o '"status": [0-9]*' <<<"$o"))"
    fi
}
# Until the dashboard shows fresh telemetry of the robot; asserts the bound.
dash_back() { # dash_back <after what>
    local out
    if out="$(dash wait-robot 120)"; then
        local el; el="$(json_num "${out// /}" elapsed_s)"
        say "dashboard shows the robot again after $1: at ($(json_num "${out// /}" x_m), $(json_num "${out// /}" y_m)) within ${el} s"
        kv "dashboard_back_${1// /_}_s" "$el"
        awk "BEGIN{exit !($el > $RECOVERY_BOUND_S)}" && fail "the dashboard showed the robot only after ${el} s > ${RECOVERY_BOUND_S} s after $1"
        return 0
    fi
    fail "the dashboard does not show the robot after $1: $out"
    kv "dashboard_back_${1// /_}_s" null
}

kill9() { # kill -9 the service's process from the host: docker's restart policy must bring it back
    local c pid
    c="$(cname "$1")"
    pid="$(docker inspect -f '{{.State.Pid}}' "$c")"
    if [[ "$pid" -gt 0 ]] && kill -9 "$pid" 2>/dev/null; then
        say "fault: kill -9 $1 (pid $pid); restart policy unless-stopped"
    else
        docker kill -s KILL "$c" >/dev/null
        say "fault: docker kill $1"
    fi
    # Wait for docker to have restarted it.
    local t_kill deadline=$((SECONDS + 60))
    t_kill="$(date +%s.%N)"
    until [[ "$(docker inspect -f '{{.RestartCount}} {{.State.Running}}' "$c")" =~ ^[1-9][0-9]*\ true$ ]]; do
        (( SECONDS < deadline )) || { fail "$1 not restarted by docker"; docker start "$c" >/dev/null; break; }
        sleep 0.5
    done
    local took t_back
    t_back="$(date +%s.%N)"
    took="$(awk -v a="$t_kill" -v b="$t_back" 'BEGIN{printf "%.2f", b-a}')"
    [[ "${2:-}" == canary ]] && CANARY_FAULTS+=("$t_kill $t_back")
    say "heal: $1 running again after ${took} s (restart count $(docker inspect -f '{{.RestartCount}}' "$c"))"
    kv "restart_${1//-/_}_s" "$took"
}

trap cleanup EXIT
say "chaos: project $WARD_PROJECT, image $WARD_IMAGE from $WARD_BIN, controller $WARD_CONTROLLER, delay $WARD_DELAY"
hs compose down -v >/dev/null 2>&1 || true
"$DEPLOY/base-image.sh"
"$DEPLOY/certs.sh"
# The runtime secrets: owned by the service user, owner-only, no CA key among
# them (looked at as root: in a root container when this shell is not).
as_root() {
    if [[ $EUID == 0 ]]; then "$@"
    else docker run --rm --user 0 -v "$DEPLOY/secrets:$DEPLOY/secrets:ro" --entrypoint "$1" \
        "$(awk 'toupper($1)=="FROM"{print $2; exit}' "$DEPLOY/Dockerfile")" "${@:2}"; fi
}
loose="$(as_root find "$DEPLOY/secrets" \( -type f ! -perm 600 \) -o \( -type d ! -perm 700 \) -o ! -uid 10001 2>&1 | head -5 || true)"
ca_key="$(as_root find "$DEPLOY/secrets" -name 'ca.key' -o -name 'ca.srl' 2>&1 | head -1 || true)"
if [[ -z "$loose$ca_key" ]]; then secrets_private=true
else secrets_private=false; fail "secrets not private: ${loose:-} ${ca_key:+CA key in secrets: $ca_key}"; fi
say "secrets: $(as_root find "$DEPLOY/secrets" -type f 2>/dev/null | wc -l) files, all 0600 in 0700 folders owned by uid 10001, CA key not among them: $secrets_private"
kv secrets_private "$secrets_private"
hs image "$WARD_BIN"
hs compose up -d 2>&1 | tail -3
resolve_names
hs wait 180 || { fail "deployment not healthy"; exit 1; }
T0=$SECONDS
: >"$ARTIFACTS/timeline.txt"
say "up: all containers healthy"
recover "start" monitor-ops down

# A dashboard user for the test (password through the environment, never argv),
# logged in on the published port like a browser.
: >"$SENT"
CHAOS_DASH_PW="$(head -c 64 /dev/urandom | base64 | tr -dc 'A-Za-z0-9' | head -c 24)"
export CHAOS_DASH_PW
docker exec -e CHAOS_DASH_PW "$(cname teleop-gateway)" ward user add chaos --role admin --password-env CHAOS_DASH_PW >/dev/null \
    || fail "could not add the dashboard user"
if out="$(dash login chaos CHAOS_DASH_PW)"; then say "dashboard: logged in as chaos (admin) at $DASH_URL"
else fail "dashboard login failed: $out"; fi
if out="$(dash tls)"; then say "dashboard: HTTPS $out"
else fail "dashboard HTTPS: $out"; fi
kv dashboard_https "$out"
dash_back "start"
human "before faults 1"
human "before faults 2"

# ---------------------------------------------------------------- security
ports="$(for c in $(hs compose ps -q); do docker inspect -f '{{.Name}}{{range $p, $b := .NetworkSettings.Ports}}{{if $b}} {{$p}}->{{(index $b 0).HostPort}}{{end}}{{end}}' "$c"; done)"
published="$(grep -- '->' <<<"$ports" | sed 's#^/##' || true)"
say "published ports: ${published:-none}"
if [[ "$(g -c -- '->' <<<"$ports")" != 1 ]] || ! grep -q "teleop-gateway.* 8080/tcp->$WARD_DASHBOARD_PORT" <<<"$published"; then
    fail "expected exactly the dashboard port (teleop-gateway 8080) published, got: $published"
fi
kv published_ports "\"$(tr '\n' ';' <<<"$published")\""

deny_before="$(docker logs "$(cname router-ward)" 2>&1 | g -c 'unauthorized to.*robot/r1/cmd')"
# Legitimate traffic is never denied: every router's denial count before the test.
legit_denials=0
for r in router-ops router-ward router-compute; do
    n="$(docker logs "$(cname $r)" 2>&1 | g -o 'acl denials total=[0-9]*' | tail -1 | cut -d= -f2)"
    legit_denials=$((legit_denials + ${n:-0}))
done
say "acl: denials of legitimate traffic so far (all routers): $legit_denials"
(( legit_denials == 0 )) || fail "the ACL denied legitimate traffic ($legit_denials messages; see the routers' 'acl denial:' lines)"
kv acl_legit_denials "$legit_denials"
probe teleop-gateway put-cmd --src acl-test/teleop --count 3 >/dev/null
# The router counts denials from zenoh's cached ACL decisions, which a put can
# miss while its publisher's declaration is still propagating (seen once under
# load): up to three rounds of 3 puts until the count moves. Every round's
# commands must still never reach the robot (checked below on all of them).
for round in 1 2 3; do
    probe sensor-gateway put-cmd --src acl-test/sensor --count 3 >/dev/null
    sleep 4
    deny_after="$(docker logs "$(cname router-ward)" 2>&1 | g -c 'unauthorized to.*robot/r1/cmd' || true)"
    (( deny_after > deny_before )) && break
    say "acl: round $round of sensor-gateway commands not yet counted by router-ward; again"
done
w="$(last_watch monitor-ward)"
deny_total="$(docker logs "$(cname router-ward)" 2>&1 | g -o 'acl denials total=[0-9]*' | tail -1 | cut -d= -f2)"
acked_srcs="$(g -o '"acked_cmd_srcs":{[^}]*}' <<<"$w")"
sensor_acks="$(g -o '"acl-test/sensor":[0-9]*' <<<"$acked_srcs" | cut -d: -f2)"
teleop_acks="$(g -o '"acl-test/teleop":[0-9]*' <<<"$acked_srcs" | cut -d: -f2)"
say "acl: sensor-gateway's robot commands acknowledged by the robot: ${sensor_acks:-0} (must be 0); teleop-gateway's (control): ${teleop_acks:-0}; router-ward denials of puts on robot/r1/cmd logged: $((deny_after - deny_before)), router denial counter: ${deny_total:-0}"
[[ -z "$sensor_acks" ]] || fail "a sensor gateway's command reached the robot"
[[ -n "$teleop_acks" ]] || fail "control failed: the teleop gateway's command did not reach the robot (test cannot tell ACL from breakage)"
(( deny_after > deny_before )) || fail "router-ward did not count the denied command"
kv acl_sensor_cmd_acked "${sensor_acks:-0}"
kv acl_teleop_cmd_acked "${teleop_acks:-0}"
# Attack: the teleop gateway's credentials, but no operator seal — its mode
# changes reach the robot (the control above) and every one is refused there.
teleop_refused="$(g -o '"refused_cmd_srcs":{[^}]*}' <<<"$w" | g -o '"acl-test/teleop":[0-9]*' | cut -d: -f2)"
say "attack: unsealed mode changes from acl-test/teleop refused at the robot: ${teleop_refused:-0} of ${teleop_acks:-0} acknowledged"
[[ -n "$teleop_refused" && "$teleop_refused" == "$teleop_acks" ]] || fail "the robot took an unsealed mode change (refused ${teleop_refused:-0} of ${teleop_acks:-0})"
kv attack_unsealed_mode_change_refused "${teleop_refused:-0}"
kv acl_router_denials_logged "$((deny_after - deny_before))"

wardnet="$(net ward)"
# Intruders on the ward node's network, with the CA (so only what is tested
# differs): no credentials; a wrong password; a plain-text client, which finds
# no plain-text listener; and, the control, the monitor's own credentials.
# (Not client.json5: it waits for the router forever, and these must give up.)
probe_cfg="$(mktemp)"; chmod 644 "$probe_cfg"
echo '{ mode: "client", transport: { link: { tls: { root_ca_certificate: "/run/secrets/ca.pem", verify_name_on_connect: true } } } }' >"$probe_cfg"
tls_probe=(-v "$probe_cfg:/tmp/probe.json5:ro" -v "$DEPLOY/secrets/ca.pem:/run/secrets/ca.pem:ro" "$WARD_IMAGE" probe --zenoh-config /tmp/probe.json5 --mode client)
if out="$(docker run --rm --network "$wardnet" "${tls_probe[@]}" --connect tls/router-ward:7448 wait --timeout-s 8 2>&1)"; then
    fail "a client without credentials connected: $out"; nocred=connected
else nocred=refused; fi
pwfile="$(mktemp)"; echo wrong-password >"$pwfile"; chmod 644 "$pwfile"
if out="$(docker run --rm --network "$wardnet" -v "$pwfile:/tmp/pw:ro" -e WARD_ZENOH_USER=sensor-gateway -e WARD_ZENOH_PASSWORD_FILE=/tmp/pw "${tls_probe[@]}" --connect tls/router-ward:7448 wait --timeout-s 8 2>&1)"; then
    fail "a client with a wrong password connected: $out"; badpw=connected
else badpw=refused; fi
cp "$DEPLOY/keystore/pw/monitor" "$pwfile"
if out="$(docker run --rm --network "$wardnet" -v "$pwfile:/tmp/pw:ro" -e WARD_ZENOH_USER=monitor -e WARD_ZENOH_PASSWORD_FILE=/tmp/pw "${tls_probe[@]}" --connect tcp/router-ward:7448 wait --timeout-s 8 2>&1)"; then
    fail "a plain-text client connected: $out"; plain=connected
else plain=refused; fi
if out="$(docker run --rm --network "$wardnet" -v "$pwfile:/tmp/pw:ro" -e WARD_ZENOH_USER=monitor -e WARD_ZENOH_PASSWORD_FILE=/tmp/pw "${tls_probe[@]}" --connect tls/router-ward:7448 wait --timeout-s 8 2>&1)"; then
    tlsok=connected
else fail "the monitor's own credentials over TLS did not connect: $out"; tlsok=refused; fi
rm -f "$pwfile" "$probe_cfg"
say "auth: client without credentials: $nocred; with a wrong password: $badpw; plain text: $plain; with its credentials over TLS (control): $tlsok"
kv client_without_credentials "\"$nocred\""
kv client_with_wrong_password "\"$badpw\""
kv client_plain_tcp "\"$plain\""
kv client_tls_with_credentials "\"$tlsok\""

# ---------------------------------------------------------------- faults
# The learner must have a checkpoint to resume from: it saves every 6 batches (30 s of driving).
until [[ "$(docker logs "$(cname learner)" 2>&1 | g -c 'learner checkpoint saved')" -gt 0 ]]; do
    (( SECONDS - T0 < 150 )) || { fail "learner never checkpointed"; break; }
    sleep 2
done
ack_before="$(g -o '"learner_ack":\[[0-9]*,[0-9]*\]' <<<"$(last_watch monitor-ward)" | g -o '[0-9]*\]' | tr -d ']')"
kill9 learner
fault_ctl
human "learner restarting"
recover "learner kill" monitor-ward direct "learner/main"
resume="$(docker logs "$(cname learner)" 2>&1 | g 'resumed from checkpoint' | tail -1 || true)"
if [[ -n "$resume" ]]; then say "learner: ${resume##*INFO }"; else fail "learner did not resume from its checkpoint"; fi
kv learner_resumed "$([[ -n "$resume" ]] && echo true || echo false)"
kv learner_received_before_kill "${ack_before:-0}"

# The next faults should strike a robot driving a learned policy (the spid
# fallback is what it drives until the first arrives): wait for it, bounded.
t_w=$SECONDS
until [[ "$(driving)" == *"policy v"* ]]; do
    (( SECONDS - t_w < POLICY_WAIT_S )) || { say "no policy after ${POLICY_WAIT_S} s: the next faults hit the spid fallback"; break; }
    sleep 2
done
say "robot drives $(driving) (waited $((SECONDS - t_w)) s for a policy)"

say "fault: partition of the ward node for ${PARTITION_S} s (router-ward off the backbone)"
backbone="$(net backbone)"
docker network disconnect "$backbone" "$(cname router-ward)"
t_cut=$SECONDS cut_s="$(now_s)"
fault_ctl
sleep 5
human "ward partitioned"
w="$(last_watch monitor-ops)"
say "during partition: operator side sees telemetry $(json_num "$(g -o '"tel_down":{[^}]*}' <<<"$w")" age_s) s old; robot side v=$(json_num "$(g -o '"tel":{[^}]*}' <<<"$(last_watch monitor-ward)")" v_mps) m/s"
sleep_until() { local left=$(( $1 - SECONDS )); (( left > 0 )) && sleep "$left"; return 0; }
sleep_until $((t_cut + PARTITION_S))
docker network connect --alias router-ward "$backbone" "$(cname router-ward)"
CANARY_FAULTS+=("$cut_s $(now_s)")
say "heal: ward node reconnected to the backbone"
# The operator's view first (timed from the heal), then every service.
dash_back "ward partition"
recover "ward partition" monitor-ops down

kill9 robot-agent canary
fault_ctl
human "robot agent restarting"
recover "robot agent kill" monitor-ward direct

# One robot cut off: r2's agent loses the ward node's network (its body,
# the router, everyone). The motor driver's watchdog stops r2; r1 and r3
# drive on and the learner keeps learning from them. Ground truth: the
# simulator's, as monitor-ward sees it.
fleet_xy() { # fleet_xy <watch line> <robot>: "x y" from the truth's fleet
    g -o "\[\"$2\",[-0-9.eE+]*,[-0-9.eE+]*\]" <<<"$1" | head -1 | tr -d '[]"' | cut -d, -f2- | tr , ' '
}
path_add() { # path_add <sum> <"x y" before> <"x y" now>
    awk -v d="$1" -v p="$2" -v c="$3" 'BEGIN{split(p,a," "); split(c,b," "); if (a[1]!="" && b[1]!="") d+=sqrt((b[1]-a[1])^2+(b[2]-a[2])^2); printf "%.2f", d}'
}
promq() { # promq EXPR: the first value of an instant query (empty if none, or not a number)
    docker exec "$(cname prometheus)" promtool query instant http://localhost:9090 "$1" 2>/dev/null \
        | g -o '=> [-0-9.eE+]*' | head -1 | cut -d' ' -f2
}
say "fault: partition of robot r2 for ${ROBOT_PARTITION_S} s (robot-agent-r2 off the ward node's network)"
trans_before="$(promq 'sum(ward_learner_transitions_total)')"
docker network disconnect "$wardnet" "$(cname robot-agent-r2)"
t_cut=$SECONDS
sleep 3   # the watchdog's half second and the braking
declare -A fpath fprev
w="$(last_watch monitor-ward)"
for r in r1 r2 r3; do fpath[$r]=0; fprev[$r]="$(fleet_xy "$w" $r)"; done
while (( SECONDS < t_cut + ROBOT_PARTITION_S )); do
    sleep 3
    w="$(last_watch monitor-ward)"
    for r in r1 r2 r3; do
        cur="$(fleet_xy "$w" $r)"
        fpath[$r]="$(path_add "${fpath[$r]}" "${fprev[$r]}" "$cur")"
        fprev[$r]="$cur"
    done
done
trans_after="$(promq 'sum(ward_learner_transitions_total)')"
docker network connect --alias robot-agent-r2 "$wardnet" "$(cname robot-agent-r2)"
say "heal: robot-agent-r2 back on the ward node's network"
learned="$(awk -v a="${trans_before:-0}" -v b="${trans_after:-0}" 'BEGIN{printf "%d", b-a}')"
say "during r2's partition: r1 drove ${fpath[r1]} m, r3 ${fpath[r3]} m, r2 (cut off) ${fpath[r2]} m; the learner took ${learned} transitions"
# The traffic rule may hold a robot for r2 (behind it on a one-way stretch,
# or short of a stretch r2 holds): so at least one of r1 and r3 drives 2 m,
# and both their control loops run on (their telemetry still flows).
others_tel=true
for r in r1 r3; do
    probe monitor-ward --robot "$r" wait --telemetry direct --timeout-s 5 >/dev/null || others_tel=false
done
say "  r1's and r3's telemetry still flowing with r2 cut off: $others_tel"
awk -v a="${fpath[r1]}" -v b="${fpath[r3]}" 'BEGIN{exit !(a >= 2.0 || b >= 2.0)}' \
    || fail "neither r1 nor r3 drove while r2 was cut off (r1 ${fpath[r1]} m, r3 ${fpath[r3]} m)"
[[ $others_tel == true ]] || fail "r1's or r3's telemetry stopped while r2 was cut off"
kv robot_partition_others_telemetry "$others_tel"
awk "BEGIN{exit !(${fpath[r2]} < 1.5)}" || fail "r2 drove ${fpath[r2]} m cut off from its agent"
(( learned > 0 )) || fail "the learner took no experience while r2 was cut off"
kv robot_partition_r1_driven_m "${fpath[r1]}"; kv robot_partition_r3_driven_m "${fpath[r3]}"
kv robot_partition_r2_driven_m "${fpath[r2]}"; kv robot_partition_transitions "$learned"
if out="$(probe monitor-ward --robot r2 wait --alive robot-agent/r2 --telemetry direct --timeout-s 120)"; then
    el="$(json_num "$out" elapsed_s)"
    say "recovered after robot partition: r2's agent alive and its telemetry flowing in ${el} s"
    kv recovery_robot_partition_s "$el"
    awk "BEGIN{exit !($el > $RECOVERY_BOUND_S)}" && fail "r2 recovered only after ${el} s > ${RECOVERY_BOUND_S} s"
else
    fail "r2 did not recover within 120 s after its partition: $out"
    kv recovery_robot_partition_s null
fi

# The audit trail's owner: its rows are committed before each command leaves,
# so a kill must not leave an applied command without its row (checked at the end).
kill9 teleop-gateway
fault_ctl
human "teleop gateway restarting"
recover "teleop gateway kill" monitor-ops down
# Sessions live in the gateway's memory: log in again, as an operator would.
if out="$(dash login chaos CHAOS_DASH_PW)"; then say "dashboard: logged in again after the gateway restart"
else fail "dashboard login after the gateway restart failed: $out"; fi
dash_back "teleop gateway kill"
human "teleop gateway restarted"

# Not a fault at the canary for the rollout: r1's link rides out a router
# restart in well under the learner's 5 s telemetry gap (its watch goes on).
kill9 router-ward
fault_ctl
human "router-ward restarting"
recover "router kill" monitor-ward direct
recover "router kill seen from ops" monitor-ops down
dash_back "router kill"

say "fault: docker pause of the ops node (router-ops, teleop-gateway) for ${PAUSE_S} s"
docker pause "$(cname router-ops)" "$(cname teleop-gateway)" >/dev/null
t_cut=$SECONDS
fault_ctl
# The paused gateway cannot answer: the command times out here, and the
# gateway takes it (and audits it) when it wakes.
human "ops paused"
sleep_until $((t_cut + PAUSE_S))
docker unpause "$(cname router-ops)" "$(cname teleop-gateway)" >/dev/null
# Container logs are stamped in UTC with this layout; lines at or after it came after the last heal.
HEAL_TS="$(date -u +%Y-%m-%dT%H:%M:%S)"
say "heal: ops node unpaused"
dash_back "ops pause"
recover "ops pause" monitor-ops down
# The command sent into the pause took control when the gateway woke; give it back.
dash release >/dev/null || true
human "after faults 1"
human "after faults 2"
kv faults "$FAULTS"; kv faults_under_ddpg "$FAULTS_UNDER_DDPG"

# ---------------------------------------------------------------- outcome
say "waiting for the robot to reach B and for the learner to hold all experience"
# The monitor's poses every 3 s, summed: how far the robot drove after the last fault healed.
xy() { local t; t="$(g -o '"tel":{[^}]*}' <<<"$1")"; echo "$(json_num "$t" x_m) $(json_num "$t" y_m)"; }
# Policy versions the robot put in use after the last heal (all its runs' logs).
versions_after_heal() {
    docker logs "$(cname robot-agent)" 2>&1 | awk -v t="$HEAL_TS" '$1 >= t && /policy in use/' \
        | g -o 'version=[0-9]*' | cut -d= -f2 | tr '\n' ' '
}
# In the fleet r1 also waits for the others at narrow stretches: up to 6 min.
deadline=$((SECONDS + ${FINAL_WAIT_S:-360}))
since=$SECONDS
driven=0
prev="$(xy "$(last_watch monitor-ward)")"
while true; do
    sleep 3
    w="$(last_watch monitor-ward)"
    cur="$(xy "$w")"
    driven="$(awk -v d="$driven" -v p="$prev" -v c="$cur" 'BEGIN{split(p,a," "); split(c,b," "); if (a[1]!="" && b[1]!="") d+=sqrt((b[1]-a[1])^2+(b[2]-a[2])^2); printf "%.2f", d}')"
    prev="$cur"
    b="$(json_num "$w" b_arrivals)"
    # The restarted gateway has matched an ack of its own commands. That takes
    # a round trip of both link delays (most of a minute late in the ramp), and
    # its first commands were in flight while the ops node was paused.
    st="$(dash state 2>/dev/null || true)"
    matched="$(json_num "${st// /}" acks_matched)"
    # Reached B, 30 s past the heal, and 5 m driven since (arriving at B just
    # then means a 20 s dwell and a turn before it moves again: wait for it),
    # a policy version the learner sent after the heal is in use, and acks flow.
    [[ "${b:-0}" -ge 1 ]] && (( SECONDS - since >= 30 )) && awk "BEGIN{exit !($driven >= 5.0)}" \
        && [[ -n "$(versions_after_heal)" ]] && (( ${matched:-0} > 0 )) && break
    (( SECONDS < deadline )) || break
done
tel2="$(g -o '"tel":{[^}]*}' <<<"$w")"
ctrl="$(g -o '"controller":"[a-z]*"' <<<"$tel2" | cut -d'"' -f4)"
pol="$(g -o '"policy_version":[0-9a-z]*' <<<"$tel2" | cut -d: -f2)"
coll="$(json_num "$(g -o '"truth":{[^}]*}' <<<"$w")" fleet_collisions)"
coll_rr="$(json_num "$(g -o '"truth":{[^}]*}' <<<"$w")" fleet_robot_collisions)"
clear="$(json_num "$(g -o '"truth":{[^}]*}' <<<"$w")" min_clearance_m)"
b="$(json_num "$w" b_arrivals)"
say "robot: arrivals at B ${b:-0}; drove ${driven} m in the $((SECONDS - since)) s after the last fault healed; controller ${ctrl} (policy ${pol:-none}: $([[ "$pol" == null || -z "$pol" ]] && echo 'spid fallback' || echo 'ddpg')); fleet collisions ${coll} (between robots ${coll_rr:-?}); r1's min clearance ${clear} m"
[[ "${coll:-x}" == 0 ]] || fail "collisions: ${coll:-unknown}"
[[ "${b:-0}" -ge 1 ]] || fail "the robot never reached B"
awk "BEGIN{exit !($driven >= 5.0)}" || fail "the robot is not driving (drove $driven m after the last fault)"
kv collisions "${coll:-null}"; kv b_arrivals "${b:-0}"; kv driven_after_faults_m "$driven"
kv controller "\"$ctrl\""; kv policy_version "${pol:-null}"
# Weights reach the robot through the faults: a version sent after the last
# heal was put in use. Whether it still drives at the end is the stall
# guard's call (an immature policy that holds the robot still is benched and
# SPID drives until the next version): reported, not asserted.
after_heal="$(versions_after_heal)"
say "policy: versions put in use after the last heal: ${after_heal:-none}; in use at the end: ${pol:-none}$([[ "$pol" == null || -z "$pol" ]] && echo ' (benched or none: spid drives)')"
[[ -n "$after_heal" ]] || fail "no policy version from the learner reached the robot after the last fault healed"
kv policy_versions_after_heal "\"${after_heal% }\""

# ---------------------------------------------------------------- staged rollout
# Every promotion rests on a watch of the canary (r1) that no fault at the
# canary fell into: promoted at P after a watch of W s, the watch began at
# P − W, after every such fault had healed (1 s of slack for the clocks).
docker logs "$(cname learner)" 2>&1 | g 'ward::rollout' >"$ARTIFACTS/rollout.log"
promos=0 across=0 restarted=0 rolled_back=0 offered=0
while read -r line; do
    [[ -n "$line" ]] || continue
    step="$(g -o 'step="\?[a-z_]*' <<<"$line" | cut -d= -f2 | tr -d '"')"
    case "$step" in
        offered) offered=$((offered + 1)) ;;
        watch_restarted) restarted=$((restarted + 1)) ;;
        rolled_back) rolled_back=$((rolled_back + 1)) ;;
        promoted)
            promos=$((promos + 1))
            ts="${line%% *}"
            p="$(date -d "$ts" +%s.%N 2>/dev/null || echo 0)"
            for f in "${CANARY_FAULTS[@]}"; do
                read -r fs fh <<<"$f"
                if awk -v p="$p" -v w="$WARD_ROLLOUT_WATCH_S" -v s="$fs" -v h="$fh" 'BEGIN{exit !(s < p && p - w + 1 < h)}'; then
                    across=$((across + 1))
                    fail "rollout: $(g -o 'version=[0-9]*' <<<"$line") promoted at $ts on a watch that a fault at the canary ($fs…$fh) fell into"
                fi
            done
            ;;
    esac
done <"$ARTIFACTS/rollout.log"
say "rollout: ${offered} offers to the canary, ${promos} promoted to the fleet, ${rolled_back} rolled back, ${restarted} watches restarted by a fault; ${#CANARY_FAULTS[@]} faults at the canary; promoted across a fault: ${across}"
kv rollout_offered "$offered"; kv rollout_promoted "$promos"; kv rollout_rolled_back "$rolled_back"
kv rollout_watch_restarts "$restarted"; kv rollout_canary_faults "${#CANARY_FAULTS[@]}"
kv rollout_promoted_across_fault "$across"

# No experience batch lost: the learner takes the stream strictly in order, so
# once it has accepted up to the robot's numbering, every batch got there once.
agent_line="$(docker logs "$(cname robot-agent)" 2>&1 | g 'robot experience out' | tail -1)"
agent_next="$(g -o ' next_seq=[0-9]*' <<<"$agent_line" | cut -d= -f2)"
agent_dropped="$(g -o 'dropped=[0-9]*' <<<"$agent_line" | cut -d= -f2)"
agent_resent="$(docker logs "$(cname robot-agent)" 2>&1 | g -o 'resent=[0-9]*' | tail -1 | cut -d= -f2)"
deadline=$((SECONDS + 90))
while true; do
    ack="$(g -o '"learner_ack":\[[0-9]*,[0-9]*\]' <<<"$(last_watch monitor-ward)" | g -o '\[.*\]' | tr -d '[]')"
    durable="${ack%,*}"; received="${ack#*,}"
    [[ -n "$ack" && "$received" -ge "${agent_next:-0}" && "$durable" -ge "${agent_next:-0}" ]] && break
    (( SECONDS < deadline )) || break
    sleep 2
done
learner_line="$(docker logs "$(cname learner)" 2>&1 | g 'learner experience in' | tail -1)"
gaps="$(g -o 'gaps=[0-9]*' <<<"$learner_line" | cut -d= -f2)"
say "experience: robot numbered ${agent_next:-?} batches (dropped ${agent_dropped:-?}, resent ${agent_resent:-0}); learner accepted in order up to ${received:-?}, durable up to ${durable:-?}; gaps detected and refilled since the learner's restart: ${gaps:-?}"
[[ -n "$agent_next" && "$agent_next" -gt 0 ]] || fail "the robot streamed no experience"
[[ "${agent_dropped:-1}" == 0 ]] || fail "the robot dropped ${agent_dropped} experience batches"
[[ -n "$received" && "$received" -ge "${agent_next:-0}" && "$durable" -ge "${agent_next:-0}" ]] || fail "experience lost: robot numbered ${agent_next}, learner holds ${received:-none} (durable ${durable:-none})"
# experience_numbered: as of the robot's last report (every 30 s).
kv experience_numbered "${agent_next:-null}"; kv experience_received "${received:-null}"; kv experience_durable "${durable:-null}"
kv experience_dropped "${agent_dropped:-null}"; kv experience_resent "${agent_resent:-0}"
# The other robots' streams, the same accounting: each robot's numbering
# against the learner's own per-stream counts (its log line, every 20 s:
# `streams={..}` accepted in order, then `durable={..}`).
for r in r2 r3; do
    line="$(docker logs "$(cname "robot-agent-$r")" 2>&1 | g 'robot experience out' | tail -1)"
    next="$(g -o ' next_seq=[0-9]*' <<<"$line" | cut -d= -f2)"
    dropped="$(g -o 'dropped=[0-9]*' <<<"$line" | cut -d= -f2)"
    got=""; dur=""
    deadline=$((SECONDS + 60))
    while true; do
        ll="$(docker logs "$(cname learner)" 2>&1 | g 'learner experience in' | tail -1)"
        counts=($(g -o "\"robot-agent/$r\": [0-9]*" <<<"$ll" | g -o '[0-9]*$'))
        got="${counts[0]:-}"; dur="${counts[1]:-}"
        [[ -n "$next" && -n "$dur" && "$got" -ge "$next" && "$dur" -ge "$next" ]] && break
        (( SECONDS < deadline )) || break
        sleep 5
    done
    say "experience of $r: robot numbered ${next:-?} batches (dropped ${dropped:-?}); learner accepted in order up to ${got:-?}, durable up to ${dur:-?}"
    [[ -n "$next" && "$next" -gt 0 ]] || fail "robot $r streamed no experience"
    [[ "${dropped:-1}" == 0 ]] || fail "robot $r dropped ${dropped} experience batches"
    [[ -n "$dur" && "$got" -ge "${next:-0}" && "$dur" -ge "${next:-0}" ]] || fail "experience of $r lost: numbered ${next}, learner holds ${got:-none} (durable ${dur:-none})"
    kv "experience_${r}_numbered" "${next:-null}"; kv "experience_${r}_received" "${got:-null}"
    kv "experience_${r}_durable" "${dur:-null}"; kv "experience_${r}_dropped" "${dropped:-null}"
done
# No audit record lost: `ward audit check` on the gateway's database between two
# reads of its counters, then the operators' commands one by one (dash.py).
audit_ok=0
for try in 1 2 3 4 5 6 7 8 9 10; do
    # Every ack of a gateway command the robot sent (all gateway runs), as
    # monitor-ward saw them; each was published, so its row was committed before.
    docker logs "$(cname monitor-ward)" 2>/dev/null | g '^{' >"$ARTIFACTS/watch-ward.jsonl"
    dash state >"$ARTIFACTS/audit-check.json.before" || true
    docker exec -i "$(cname teleop-gateway)" ward audit check --acks /dev/stdin \
        <"$ARTIFACTS/watch-ward.jsonl" >"$ARTIFACTS/audit-check.json" 2>"$ARTIFACTS/audit-check.err" || true
    dash state >"$ARTIFACTS/audit-check.json.after" || true
    if acct="$(dash account "$ARTIFACTS/audit-check.json" 2>&1)"; then audit_ok=1; break; fi
    sleep 1   # the writer commits in bursts: a read can fall between two
done
echo "$acct" >"$ARTIFACTS/audit-account.json"
a1="${acct// /}"
say "audit: $(json_num "$a1" runs) gateway runs, every stream numbered without gap or double; this run $(json_num "$a1" rows) command rows (gateway published $(json_num "$a1" published_before)…$(json_num "$a1" published_after)), robot acks matched $(json_num "$a1" acks_matched), unmatched $(json_num "$a1" acks_unmatched), write failures $(json_num "$a1" failures); commands the robot acknowledged (seen on the ward node, all runs): $(json_num "$a1" acks_checked), without an audit row: $(json_num "$a1" acks_without_row)"
(( audit_ok )) || fail "audit trail incomplete: $(g -o '"problems": \[.*\]' <<<"$acct")"
if hv="$(dash verify "$SENT")"; then hv_ok=true; else hv_ok=false; fi
echo "$hv" >"$ARTIFACTS/audit-humans.json"
h1="${hv// /}"
say "audit: operators' dashboard commands: $(json_num "$h1" accepted) of $(json_num "$h1" tried) accepted, each with exactly one row: $hv_ok; applied by the robot (ack back): $(json_num "$h1" applied), delays $(g -o '"applied_delays_s":\[[^]]*\]' <<<"$h1" | cut -d: -f2) s; rows of commands whose reply the test never got: $(json_num "$h1" rows_without_reply)"
[[ "$hv_ok" == true ]] || fail "an operator's command has no (or two) audit rows: $hv"
h_acc="$(json_num "$h1" accepted)"
(( ${h_acc:-0} >= 5 )) || fail "too few operator commands accepted to account ($(json_num "$h1" accepted))"
# The trail's hash chain over all of it, across the gateway's kill, and the
# head the gateway showed before the check still in it, unchanged.
chain_head="$(g -o '"head": *"[0-9]*:[0-9a-f]*"' "$ARTIFACTS/audit-check.json.before" | g -o '[0-9][0-9]*:[0-9a-f]\{64\}' | head -1)"
if docker exec "$(cname teleop-gateway)" ward audit verify ${chain_head:+--head "$chain_head"} \
    >"$ARTIFACTS/audit-verify.json" 2>"$ARTIFACTS/audit-verify.err"; then chain_ok=true; else chain_ok=false; fi
[[ -n "$chain_head" ]] || { chain_ok=false; fail "the gateway showed no audit chain head"; }
cv="$(tr -d ' ' <"$ARTIFACTS/audit-verify.json")"
say "audit chain: ok=$chain_ok over $(json_num "$cv" rows) rows (ids $(json_num "$cv" first_id)…$(json_num "$cv" last_id)), head ${chain_head%%:*} checked, problems $(json_num "$cv" problems_total)"
[[ $chain_ok == true ]] || fail "the audit chain does not verify: $(head -c 600 "$ARTIFACTS/audit-verify.json") $(head -c 300 "$ARTIFACTS/audit-verify.err")"
kv audit_chain_ok "$chain_ok"; kv audit_chain_rows "$(json_num "$cv" rows)"
kv audit_complete "$([[ $audit_ok == 1 ]] && echo true || echo false)"
kv audit_rows "$(json_num "$a1" rows)"; kv audit_acks_matched "$(json_num "$a1" acks_matched)"
kv audit_human_accepted "$(json_num "$h1" accepted)"; kv audit_human_applied "$(json_num "$h1" applied)"

# ---------------------------------------------------------------- metrics
# The deployment's Prometheus, as hospital IT reads it: every service's
# endpoint scraped again after the faults (docker brought the killed ones
# back), and the figures the services report.
deadline=$((SECONDS + 60))
until [[ "$(promq 'count(up{job="ward"} == 1)')" == 9 ]]; do
    (( SECONDS < deadline )) || break
    sleep 2
done
targets_up="$(promq 'count(up{job="ward"} == 1)')"
ticks="$(promq 'sum(ward_control_step_duration_seconds_count)')"
misses="$(promq 'sum(ward_control_deadline_misses_total) or vector(0)')"
step_p99="$(promq 'histogram_quantile(0.99, sum by (le) (rate(ward_control_step_duration_seconds_bucket[2m])))')"
rejected="$(promq 'sum(ward_messages_rejected_total) or vector(0)')"
uplink="$(promq 'max(ward_uplink_delay_seconds)')"
prom_policy="$(promq 'max(ward_policy_version)')"
say "metrics (Prometheus): scrape targets up ${targets_up:-0} of 9; robot agents since their starts: ${ticks:-?} control ticks, ${misses:-?} over the 0.1 s deadline, step p99 ${step_p99:-?} s (last 2 min); messages rejected (all services, since their starts): ${rejected:-?}; uplink delay now ${uplink:-?} s; policy version ${prom_policy:-?} (telemetry: ${pol:-none})"
[[ "${targets_up:-0}" == 9 ]] || fail "Prometheus scrapes ${targets_up:-0} of the 9 services after the faults"
awk "BEGIN{exit !(${ticks:-0} > 0)}" || fail "Prometheus has no control ticks of the robot"
if [[ "$pol" =~ ^[0-9]+$ ]]; then
    awk "BEGIN{exit !(${prom_policy:-0} >= 1)}" || fail "Prometheus shows no policy version while the robot drives v$pol"
fi
kv prom_targets_up "${targets_up:-0}"; kv prom_control_ticks "${ticks:-null}"
kv prom_deadline_misses "${misses:-null}"; kv prom_control_step_p99_s "${step_p99:-null}"
kv prom_rejected "${rejected:-null}"; kv prom_uplink_delay_s "${uplink:-null}"
kv prom_policy_version "${prom_policy:-null}"

# Nothing restarted but what the test killed: a service that dies on its own
# (and is brought back by docker) is a failure even if everything recovers.
unexpected=0 restarts=""
for svc in $SERVICES; do
    n="$(docker inspect -f '{{.RestartCount}}' "$(cname "$svc")" 2>/dev/null || echo '?')"
    case "$svc" in learner|robot-agent|router-ward|teleop-gateway) want=1 ;; *) want=0 ;; esac
    restarts+="$svc=$n "
    if [[ "$n" != "$want" ]]; then
        unexpected=$((unexpected + 1))
        fail "$svc restarted $n times; the test killed it $want times (exit code $(docker inspect -f '{{.State.ExitCode}}' "$(cname "$svc")" 2>/dev/null) last)"
    fi
done
say "restarts: ${restarts% } (only the killed ones may have restarted, once)"
kv unexpected_restarts "$unexpected"

kv duration_s $((SECONDS - T0))
kv recovery_bound_s "$RECOVERY_BOUND_S"
kv failures "${#FAILS[@]}"
{ echo "{"; (IFS=$'\n'; echo "${SUMMARY[*]}" | sed '$!s/$/,/'); echo "}"; } >"$ARTIFACTS/summary.json"
say "chaos: done in $((SECONDS - T0)) s; ${#FAILS[@]} failure(s); artifacts in $ARTIFACTS"
if (( ${#FAILS[@]} )); then
    printf 'FAILED: %s\n' "${FAILS[@]}" | tee -a "$ARTIFACTS/timeline.txt"
    exit 1
fi
