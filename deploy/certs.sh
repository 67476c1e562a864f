#!/usr/bin/env bash
# Generates the hospital deployment's secrets into deploy/keystore/ and
# installs the runtime copy the containers mount into deploy/secrets/ (both
# gitignored, never committed).
#   keystore/   the originals: owned by whoever runs this script, 0700/0600;
#               the only place the CA key lives; never mounted. Edit here
#               (new robot keys, rotation) and run this script again.
#   secrets/    everything but the CA key, owned by the containers' service
#               user (uid 10001), 0700/0600, whoever runs this script: as root
#               directly, otherwise through a root container of the local
#               base image (deploy/base-image.sh makes it; the Docker engine
#               is root). Re-made from keystore/ on every run.
# What they hold:
#   ca.pem, ca.key                 a private CA for this hospital (ca.key: keystore only)
#   router-<node>.pem/.key         each node router's TLS certificate (CN and DNS
#                                  name router-<node>; serverAuth + clientAuth, so
#                                  the same pair serves both ends of mutual TLS)
#   dashboard.pem/.key             the dashboard's HTTPS certificate (localhost,
#                                  127.0.0.1 and WARD_DASHBOARD_NAMES)
#   users.txt                      zenoh user/password dictionary (routers read it)
#   pw/<user>                      one password file per zenoh user
#   operator-ops.key               the ops node's operator key (Ed25519): the teleop
#                                  gateway seals E-stop releases and mode changes
#   learner.key                    the learner's key: it seals every policy
#   robot-<robot>.key              each robot's key: it seals its experience
#   trust/operators/*.pub          the operator public keys the robots trust
#   trust/learners/*.pub           the learner public keys the robots trust
#   trust/robots/<robot>.pub       the robot public keys the learner trusts
# Users: one per router, one per service, one per robot (`robot-<id>`, its
# agent) and `monitor` (read-only probes).
# Idempotent: keeps what exists; FORCE=1 regenerates everything.
set -euo pipefail
cd "$(dirname "$0")"
OUT=keystore
SECRETS=secrets
SERVICE_UID=10001
NODES=(ops ward compute)
ROBOTS=(r1 r2 r3)
# One Zenoh user per robot (robot-<id>): the ACL gives each only its own robot's keys.
USERS=(router-ops router-ward router-compute sim sensor-gateway teleop-gateway learner monitor "${ROBOTS[@]/#/robot-}")
DAYS="${CERT_DAYS:-825}"
umask 077
if [[ "${FORCE:-0}" == 1 ]]; then rm -rf "$OUT"; fi
# An older layout generated straight into secrets/: adopt those originals.
if [[ ! -d "$OUT" && -f "$SECRETS/ca.key" && -O "$SECRETS/ca.key" ]]; then
    cp -a "$SECRETS" "$OUT"
    echo "certs: adopted the secrets made by an older certs.sh into deploy/$OUT"
fi
mkdir -p "$OUT/pw"
chmod 700 "$OUT"
if [[ ! -f "$OUT/ca.pem" ]]; then
    openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
        -keyout "$OUT/ca.key" -out "$OUT/ca.pem" -days "$DAYS" \
        -subj "/O=Ward hospital/CN=ward-ca" \
        -addext "basicConstraints=critical,CA:TRUE" \
        -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
    echo "certs: CA created"
fi
for n in "${NODES[@]}"; do
    name="router-$n"
    [[ -f "$OUT/$name.pem" ]] && continue
    openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
        -keyout "$OUT/$name.key" -out "$OUT/$name.csr" -subj "/O=Ward hospital/CN=$name" 2>/dev/null
    printf '%s\n' \
        "basicConstraints=critical,CA:FALSE" \
        "keyUsage=critical,digitalSignature,keyEncipherment" \
        "extendedKeyUsage=serverAuth,clientAuth" \
        "subjectAltName=DNS:$name" >"$OUT/$name.ext"
    openssl x509 -req -in "$OUT/$name.csr" -CA "$OUT/ca.pem" -CAkey "$OUT/ca.key" \
        -CAcreateserial -out "$OUT/$name.pem" -days "$DAYS" -extfile "$OUT/$name.ext" 2>/dev/null
    # rustls reads PKCS#8 keys.
    openssl pkcs8 -topk8 -nocrypt -in "$OUT/$name.key" -out "$OUT/$name.key.p8"
    mv "$OUT/$name.key.p8" "$OUT/$name.key"
    rm -f "$OUT/$name.csr" "$OUT/$name.ext"
    echo "certs: $name certificate signed"
done
# The dashboard's HTTPS certificate (the teleop gateway serves TLS itself):
# names localhost and 127.0.0.1 (the published port) plus WARD_DASHBOARD_NAMES
# (comma-separated host names the hospital reaches it by). To use the
# hospital's own certificate instead, put it and its key in keystore/ as
# dashboard.pem and dashboard.key and run this script again.
if [[ ! -f "$OUT/dashboard.pem" ]]; then
    san="DNS:localhost,IP:127.0.0.1,DNS:teleop-gateway"
    IFS=',' read -ra extra <<<"${WARD_DASHBOARD_NAMES:-}"
    for n in "${extra[@]}"; do [[ -n "$n" ]] && san+=",DNS:$n"; done
    openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
        -keyout "$OUT/dashboard.key" -out "$OUT/dashboard.csr" -subj "/O=Ward hospital/CN=ward-dashboard" 2>/dev/null
    printf '%s\n' "basicConstraints=critical,CA:FALSE" "keyUsage=critical,digitalSignature" \
        "extendedKeyUsage=serverAuth" "subjectAltName=$san" >"$OUT/dashboard.ext"
    openssl x509 -req -in "$OUT/dashboard.csr" -CA "$OUT/ca.pem" -CAkey "$OUT/ca.key" \
        -CAcreateserial -out "$OUT/dashboard.pem" -days "$DAYS" -extfile "$OUT/dashboard.ext" 2>/dev/null
    rm -f "$OUT/dashboard.csr" "$OUT/dashboard.ext"
    echo "certs: dashboard certificate signed ($san)"
fi
# Ed25519 signing keys (openssl's PKCS#8 / SPKI PEM, which `ward` reads):
# signing_key FILE TRUST_DIR NAME makes FILE and TRUST_DIR/NAME.pub.
signing_key() {
    mkdir -p "$OUT/trust/$2"
    [[ -f "$OUT/$1" ]] && return 0
    openssl genpkey -algorithm ed25519 -out "$OUT/$1" 2>/dev/null
    openssl pkey -in "$OUT/$1" -pubout -out "$OUT/trust/$2/$3.pub"
    echo "certs: signing key $1 made (public half in trust/$2/$3.pub)"
}
signing_key operator-ops.key operators operator-ops
signing_key learner.key learners learner
for r in "${ROBOTS[@]}"; do signing_key "robot-$r.key" robots "$r"; done
for u in "${USERS[@]}"; do
    [[ -f "$OUT/pw/$u" ]] || { openssl rand -hex 24 >"$OUT/pw/$u"; }
done
: >"$OUT/users.txt.tmp"
for u in "${USERS[@]}"; do
    echo "$u:$(cat "$OUT/pw/$u")" >>"$OUT/users.txt.tmp"
done
mv "$OUT/users.txt.tmp" "$OUT/users.txt"
chmod -R go-rwx "$OUT"
# The runtime copy: every file but the CA's key and serial, owned by the
# service user, private to it. The same script runs as root here or in a
# root container ($1: this folder, as that shell sees it).
install='set -eu; d="$1"; rm -rf "$d/secrets.new"; cp -a "$d/keystore" "$d/secrets.new"
rm -f "$d/secrets.new/ca.key" "$d/secrets.new/ca.srl"
chown -R '"$SERVICE_UID:$SERVICE_UID"' "$d/secrets.new"
find "$d/secrets.new" -type d -exec chmod 700 {} +; find "$d/secrets.new" -type f -exec chmod 600 {} +
rm -rf "$d/secrets"; mv "$d/secrets.new" "$d/secrets"'
if [[ $EUID == 0 ]]; then
    sh -c "$install" sh "$PWD"
else
    image="$(awk 'toupper($1)=="FROM"{print $2; exit}' Dockerfile)"
    docker image inspect "$image" >/dev/null 2>&1 || {
        echo "certs: as a user other than root, a root container of $image hands the runtime secrets to uid $SERVICE_UID: run deploy/base-image.sh first" >&2
        exit 1
    }
    docker run --rm --network none --user 0 -v "$PWD:/deploy" "$image" sh -c "$install" sh /deploy
fi
echo "certs: originals in deploy/$OUT (yours, private; the CA key is only here), runtime copy in deploy/$SECRETS (uid $SERVICE_UID, 0600; ${#NODES[@]} router certificates, ${#USERS[@]} users)"
