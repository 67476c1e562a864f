#!/usr/bin/env bash
# Generates the hospital deployment's secrets into deploy/secrets/ (gitignored,
# never committed):
#   ca.pem, ca.key                 a private CA for this hospital
#   router-<node>.pem/.key         each node router's TLS certificate (CN and DNS
#                                  name router-<node>; serverAuth + clientAuth, so
#                                  the same pair serves both ends of mutual TLS)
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
OUT=secrets
NODES=(ops ward compute)
ROBOTS=(r1)
# One Zenoh user per robot (robot-<id>): the ACL gives each only its own robot's keys.
USERS=(router-ops router-ward router-compute sim sensor-gateway teleop-gateway learner monitor "${ROBOTS[@]/#/robot-}")
DAYS="${CERT_DAYS:-825}"
if [[ "${FORCE:-0}" == 1 ]]; then rm -rf "$OUT"; fi
mkdir -p "$OUT/pw"
chmod 700 "$OUT"
umask 077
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
# The containers run as an unprivileged user (uid 10001) that must read its
# files: as root, hand them to that uid and keep them private; otherwise
# (a developer's own checkout) make them readable.
if [[ $EUID == 0 ]]; then
    chown -R 10001:10001 "$OUT"
    chmod 700 "$OUT" "$OUT/pw" "$OUT/trust" "$OUT"/trust/*; chmod 600 "$OUT"/*.pem "$OUT"/*.key "$OUT/users.txt" "$OUT"/pw/* "$OUT"/trust/*/*
else
    chmod 755 "$OUT" "$OUT/pw" "$OUT/trust" "$OUT"/trust/*; chmod 644 "$OUT"/*.pem "$OUT"/router-*.key "$OUT"/operator-*.key "$OUT"/learner.key "$OUT"/robot-*.key "$OUT/users.txt" "$OUT"/pw/* "$OUT"/trust/*/*
fi
chmod 600 "$OUT/ca.key"
echo "certs: secrets in deploy/$OUT (CA, ${#NODES[@]} router certificates, ${#USERS[@]} users)"
