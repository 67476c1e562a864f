#!/usr/bin/env bash
# The whole hospital with one command:
#   deploy/hospital.sh up      build what is missing (base image, secrets, image), start all nodes, wait until healthy
#   deploy/hospital.sh down    stop and remove the containers (volumes kept; `down -v` removes them too)
#   deploy/hospital.sh image [BIN]   (re)build the ward image from BIN (default: cargo build --release -p ward)
#                                    and the metrics server's image from Debian's prometheus package
#   deploy/hospital.sh ps | logs [SERVICE] | compose ARGS...
# Environment: WARD_BIN (binary to ship), WARD_IMAGE (tag, default ward:local),
# WARD_PROMETHEUS_IMAGE (the metrics server's tag, default ward-prometheus:local),
# WARD_PROJECT (compose project, default ward), and the WARD_* settings the
# compose file passes on (WARD_CONTROLLER, WARD_DELAY, WARD_SEED, WARD_DASHBOARD_PORT ...).
set -euo pipefail
DEPLOY="$(cd "$(dirname "$0")" && pwd)"
ROOT="$(dirname "$DEPLOY")"
export WARD_IMAGE="${WARD_IMAGE:-ward:local}"
export WARD_PROMETHEUS_IMAGE="${WARD_PROMETHEUS_IMAGE:-ward-prometheus:local}"
PROJECT="${WARD_PROJECT:-ward}"

compose() {
    if docker compose version >/dev/null 2>&1; then
        docker compose -p "$PROJECT" -f "$DEPLOY/docker-compose.yml" "$@"
    else
        docker-compose -p "$PROJECT" -f "$DEPLOY/docker-compose.yml" "$@"
    fi
}

build_image() {
    local bin="${1:-${WARD_BIN:-}}"
    if [[ -z "$bin" ]]; then
        (cd "$ROOT" && nice -n 10 cargo build --release -p ward)
        bin="${CARGO_TARGET_DIR:-$ROOT/target}/release/ward"
    fi
    [[ -x "$bin" ]] || { echo "hospital: no ward binary at $bin" >&2; exit 1; }
    local ctx
    ctx="$(mktemp -d /tmp/ward-image.XXXXXX)"
    cp "$bin" "$ctx/ward"
    nice -n 10 docker build -q -t "$WARD_IMAGE" -f "$DEPLOY/Dockerfile" "$ctx" >/dev/null
    rm -rf "$ctx"
    echo "hospital: image $WARD_IMAGE built from $bin"
}

# The metrics server's image: Debian's Prometheus binaries from this host
# (the `prometheus` package, installed when missing), with our scrape config.
build_prometheus_image() {
    if ! command -v prometheus >/dev/null || ! command -v promtool >/dev/null; then
        echo "hospital: installing Debian's prometheus package (the metrics server's image is built from it)"
        apt-get -o DPkg::Lock::Timeout=600 update -qq \
            && DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=600 install -y -qq prometheus >/dev/null \
            || { echo "hospital: cannot install prometheus (apt-get install prometheus as root)" >&2; exit 1; }
    fi
    local ctx
    ctx="$(mktemp -d /tmp/ward-prometheus.XXXXXX)"
    cp "$(command -v prometheus)" "$(command -v promtool)" "$DEPLOY/prometheus/prometheus.yml" "$ctx/"
    nice -n 10 docker build -q -t "$WARD_PROMETHEUS_IMAGE" -f "$DEPLOY/prometheus/Dockerfile" "$ctx" >/dev/null
    rm -rf "$ctx"
    echo "hospital: image $WARD_PROMETHEUS_IMAGE built from $(prometheus --version 2>&1 | head -1)"
}

wait_healthy() {
    local deadline=$((SECONDS + ${1:-180}))
    while true; do
        local bad=()
        for c in $(compose ps -q); do
            local h
            h="$(docker inspect -f '{{if .State.Health}}{{.State.Health.Status}}{{else}}{{.State.Status}}{{end}}' "$c")"
            [[ "$h" == healthy || "$h" == running ]] || bad+=("$(docker inspect -f '{{.Name}}' "$c"):$h")
        done
        # Containers with a health check count only once healthy.
        local starting=()
        for c in $(compose ps -q); do
            [[ "$(docker inspect -f '{{if .State.Health}}{{.State.Health.Status}}{{end}}' "$c")" == starting ]] && starting+=("$c")
        done
        if [[ ${#bad[@]} -eq 0 && ${#starting[@]} -eq 0 ]]; then
            echo "hospital: all containers healthy"
            return 0
        fi
        if (( SECONDS >= deadline )); then
            echo "hospital: not healthy in time: ${bad[*]}" >&2
            return 1
        fi
        sleep 3
    done
}

cmd="${1:-up}"; shift || true
case "$cmd" in
    up)
        "$DEPLOY/base-image.sh"
        "$DEPLOY/certs.sh"
        if [[ -n "${WARD_BIN:-}" ]] || ! docker image inspect "$WARD_IMAGE" >/dev/null 2>&1; then
            build_image
        fi
        docker image inspect "$WARD_PROMETHEUS_IMAGE" >/dev/null 2>&1 || build_prometheus_image
        compose up -d
        wait_healthy "${WARD_HEALTH_TIMEOUT_S:-180}"
        ;;
    down) compose down "$@" ;;
    image) build_image "$@"; build_prometheus_image ;;
    ps) compose ps ;;
    logs) compose logs "$@" ;;
    compose) compose "$@" ;;
    wait) wait_healthy "$@" ;;
    *) echo "usage: $0 up|down|image [BIN]|ps|logs|compose ...|wait [S]" >&2; exit 2 ;;
esac
