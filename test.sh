#!/usr/bin/env bash
# Runs every test of the workspace, after installing what the tests need and
# the machine lacks (README "The two commands"), and a short fuzzing run of
# every target in fuzz/. Idempotent: on a machine that has it all, it runs
# the fuzz targets for 20 s each, then `cargo test --workspace`. Extra arguments go
# to `cargo test` instead of `--workspace` (e.g. `./test.sh -p ward-sim`).
#
# From Debian (apt-get, as root or through sudo), only when missing:
# - fonts-dejavu-core: the figure writer's test draws PNG text with DejaVu Sans;
# - debootstrap, docker-compose, python3: the chaos test
#   (services/ward/tests/chaos.rs) builds the base image locally (no image
#   registry), runs the compose deployment and drives it with
#   deploy/chaos/dash.py (standard library only);
# - chromium, chromium-driver: the dashboard's real-browser test
#   (tests/tests/dashboard_browser.rs);
# - prometheus: its `promtool check metrics` lints the metrics scrape
#   (tests/tests/metrics.rs).
# The tests themselves create their Python venvs from PyPI under target/ on
# first use (gymnasium for the Pendulum cross-check, the OpenAPI validator,
# eclipse-zenoh and cbor2 for the Python client run against `ward up`).
# Needs the Rust toolchain and a running Docker engine; says so if either is missing.
set -euo pipefail
cd "$(dirname "$0")"
command -v cargo >/dev/null || { echo "test.sh: cargo is not installed (https://rustup.rs)" >&2; exit 1; }
echo "== toolchain: $(cargo --version)"
need_apt=()
[ -f /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] || need_apt+=(fonts-dejavu-core)
command -v debootstrap >/dev/null || need_apt+=(debootstrap)
command -v python3 >/dev/null || need_apt+=(python3)
docker compose version >/dev/null 2>&1 || command -v docker-compose >/dev/null || need_apt+=(docker-compose)
command -v chromium >/dev/null || need_apt+=(chromium)
command -v chromedriver >/dev/null || need_apt+=(chromium-driver)
command -v promtool >/dev/null || need_apt+=(prometheus)
python3 -c 'import venv, ensurepip' 2>/dev/null || need_apt+=(python3-venv)
if ((${#need_apt[@]})); then
    echo "== apt-get install ${need_apt[*]}"
    if [[ "$(id -u)" == 0 ]]; then sudo=()
    elif command -v sudo >/dev/null; then sudo=(sudo)
    else echo "test.sh: needs root (or sudo) to install ${need_apt[*]}" >&2; exit 1; fi
    command -v apt-get >/dev/null || { echo "test.sh: no apt-get here: install ${need_apt[*]} by hand" >&2; exit 1; }
    "${sudo[@]}" apt-get -o DPkg::Lock::Timeout=600 update -qq
    "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=600 install -y -qq "${need_apt[@]}" >/dev/null
fi
command -v docker >/dev/null || { echo "test.sh: docker is not installed: the chaos test needs a Docker engine" >&2; exit 1; }
docker info >/dev/null 2>&1 || { echo "test.sh: the Docker engine is not running (or not reachable by $(id -un)): the chaos test needs it" >&2; exit 1; }
if (($#)); then exec cargo test "$@"; fi
# The chaos test's base image (deploy/base-image.sh: a debootstrap, mostly
# downloading and unpacking, a few minutes) is built beside the fuzzing and
# the compile instead of inside the chaos test. Idempotent: with the image
# present it returns at once; if it fails here, the chaos test tries again
# and reports it.
base_log="$(mktemp)"
./deploy/base-image.sh >"$base_log" 2>&1 &
base_pid=$!
# Fuzzing: a short coverage-guided run (20 s) of each target in fuzz/ from
# the corpus kept in fuzz/corpus/ (read only: new finds go to a scratch
# folder). Needs the nightly toolchain (these machines have it) and
# cargo-fuzz (from crates.io, installed when missing). A crash fails here.
# Installing cargo-fuzz and building the targets (nightly, their own target
# dir) go beside the workspace's compile: that compile leaves a core idle on
# its long serial chains (zenoh, then our crates), and this fills it.
cargo +nightly --version >/dev/null 2>&1 || { echo "test.sh: the nightly toolchain is missing (rustup toolchain install nightly): fuzzing needs it" >&2; exit 1; }
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch" "$base_log"' EXIT
fuzz_targets=(decode_wire seal_tamper json_bodies)
echo "== [${SECONDS} s] fuzz targets: building beside the compile"
(
    command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked --quiet
    cd fuzz && cargo +nightly fuzz build
) >"$scratch/fuzz-build.log" 2>&1 &
fuzz_build_pid=$!
echo "== [${SECONDS} s] cargo test --workspace --no-run"
cargo test --workspace --no-run
echo "== [${SECONDS} s] fuzz targets: waiting for their build"
if ! wait "$fuzz_build_pid"; then
    tail -60 "$scratch/fuzz-build.log" >&2
    echo "test.sh: building the fuzz targets failed" >&2
    exit 1
fi
for t in "${fuzz_targets[@]}"; do
    echo "== [${SECONDS} s] fuzz $t (20 s)"
    mkdir -p "$scratch/$t"
    log="$scratch/$t.log"
    if ! (cd fuzz && cargo +nightly fuzz run "$t" "$scratch/$t" "corpus/$t" -- -max_total_time=20 -print_final_stats=1) >"$log" 2>&1; then
        tail -60 "$log" >&2
        echo "test.sh: fuzz target $t failed (its crashing input: fuzz/artifacts/$t/)" >&2
        exit 1
    fi
    grep -E '^stat::number_of_executed_units' "$log" || true
done
echo "== [${SECONDS} s] base image (built meanwhile): waiting for it"
wait "$base_pid" || echo "test.sh: the base image failed beside the compile (the chaos test tries again):"
cat "$base_log"
echo "== [${SECONDS} s] cargo test --workspace"
cargo test --workspace
