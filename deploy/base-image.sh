#!/usr/bin/env bash
# Builds the base image the Dockerfile's FROM names, locally, for Docker
# engines that cannot pull (no registry): debootstrap a minimal Debian
# bookworm from the Debian apt mirror and `docker import` it under exactly
# that tag. Where pulling works this script is not needed: the same
# Dockerfile pulls the official image of the same name.
#
# Idempotent: does nothing when the image already exists (FORCE=1 rebuilds).
# Needs root (debootstrap) and debootstrap (installed from apt if missing).
set -euo pipefail
cd "$(dirname "$0")"
TAG="$(awk 'toupper($1)=="FROM"{print $2; exit}' Dockerfile)"
MIRROR="${DEBIAN_MIRROR:-http://deb.debian.org/debian}"
SUITE=bookworm
if [[ -z "$TAG" ]]; then echo "base-image: no FROM in deploy/Dockerfile" >&2; exit 1; fi
if [[ "${FORCE:-0}" != 1 ]] && docker image inspect "$TAG" >/dev/null 2>&1; then
    echo "base-image: $TAG already present"
    exit 0
fi
if ! command -v debootstrap >/dev/null; then
    echo "base-image: installing debootstrap"
    apt-get -o DPkg::Lock::Timeout=600 update -qq && DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=600 install -y -qq debootstrap >/dev/null
fi
ROOT="$(mktemp -d /tmp/ward-rootfs.XXXXXX)"
trap 'rm -rf "$ROOT"' EXIT
echo "base-image: debootstrap --variant=minbase $SUITE from $MIRROR (a few minutes)"
# minbase = essential + apt: the same content class as the official -slim image.
nice -n 10 debootstrap --variant=minbase "$SUITE" "$ROOT" "$MIRROR" >"$ROOT.log" 2>&1 || {
    tail -30 "$ROOT.log" >&2; exit 1; }
rm -f "$ROOT.log"
# Slim it the way the official image is slimmed: no apt lists, docs or caches.
rm -rf "$ROOT"/var/lib/apt/lists/* "$ROOT"/var/cache/apt/*.bin "$ROOT"/var/cache/apt/archives/*.deb \
       "$ROOT"/usr/share/doc/* "$ROOT"/usr/share/man/* "$ROOT"/usr/share/info/*
echo "deb $MIRROR $SUITE main" >"$ROOT/etc/apt/sources.list"
tar -C "$ROOT" -c . | docker import \
    --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'CMD ["bash"]' \
    - "$TAG" >/dev/null
echo "base-image: imported $TAG ($(docker image inspect -f '{{.Size}}' "$TAG") bytes)"
