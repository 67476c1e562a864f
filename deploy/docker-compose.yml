# The hospital deployment: three nodes, each with its own Zenoh router.
#
#   ops      router-ops      + teleop-gateway (operator API + dashboard, the only port published;
#                              it drives r1) + teleop-gateway-r2, -r3 (the other robots' operators)
#   ward     router-ward     + sim (the ward and its three robots) + sensor-gateway
#                            + robot-agent (r1), robot-agent-r2, robot-agent-r3
#   compute  router-compute  + learner (one for the fleet: staged rollout, canary r1)
#
# The fleet is r1, r2, r3 (`robots` in deploy/nodes/*.toml): each robot's agent
# runs in its own container with its own Zenoh identity (robot-<id>), key
# and state volume; the routers' ACL gives each only its own robot's keys.
# One container per service (restart, kill and health per service); the
# containers of a node share that node's private network and reach the other
# nodes only through their router, which alone sits on the `backbone`
# network: `docker network disconnect <project>_backbone <project>_router-ward_1`
# cuts the ward node off. Routers talk mutual TLS; services are TLS clients
# of their node's router (they check its certificate against the hospital CA)
# with their own user/password, limited by the routers' access control to
# their own key-spaces (deploy/zenoh/router.json5).
# monitor-ops and monitor-ward are read-only probes (`ward probe watch`):
# instruments for operators and the chaos test, not part of the product.
# prometheus scrapes every service's metrics (each serves them on port 9464
# of its node's network); it sits on the three node networks, not the
# backbone, so it adds no path between nodes.
#
# Start everything with deploy/hospital.sh up (it builds the base image, the
# secrets and the image first); see deploy/README.md.
version: "2.4"

x-ward: &ward
  image: ${WARD_IMAGE:-ward:local}
  restart: unless-stopped
  init: false
  stop_grace_period: 10s
  logging:
    driver: json-file
    options: { max-size: "20m", max-file: "3" }

# Each node's settings are one file, deploy/nodes/<node>.toml, mounted at
# /etc/ward/node.toml (`--config`, WARD_CONFIG; the health probes read it
# too). The variables here are the deployment's knobs, which win over the
# file (hospital.sh, the chaos test), and each container's Zenoh user
# (WARD_ZENOH_USER), which goes with the password file it mounts.
x-knobs: &knobs
  RUST_LOG: ${WARD_RUST_LOG:-info,zenoh=warn}
  WARD_CONFIG: /etc/ward/node.toml
  WARD_SEED: ${WARD_SEED:-1}
  WARD_CONTROLLER: ${WARD_CONTROLLER:-ddpg}
  WARD_DELAY: ${WARD_DELAY:-30}
  # How long the rollout's canary (r1) drives a new version before the rest get it.
  WARD_ROLLOUT_WATCH_S: ${WARD_ROLLOUT_WATCH_S:-300}
  # Every service serves its Prometheus metrics on its node's network.
  WARD_METRICS_LISTEN: 0.0.0.0:9464

# The read-only monitors (`ward probe`) take their settings from variables.
x-env: &env
  RUST_LOG: ${WARD_RUST_LOG:-info,zenoh=warn}
  WARD_SITE: ${WARD_SITE:-gh1}
  WARD_ROBOT: ${WARD_ROBOT:-r1}
  WARD_ZENOH_MODE: client
  WARD_ZENOH_CONFIG: /etc/ward/zenoh/client.json5
  WARD_ZENOH_PASSWORD_FILE: /run/secrets/zenoh-password

# A service is healthy when its own liveliness token is visible at its router.
x-health: &health
  interval: 15s
  timeout: 12s
  retries: 3
  start_period: 20s

# Linux retransmits an unacknowledged TCP segment for ~15 min before it gives
# up (tcp_retries2=15), and a router transport stuck writing to a vanished peer
# is only torn down then, or at the first retransmission after the link comes
# back (seen: up to 50 s after a 60 s partition healed). With 5 retries the
# kernel gives up after ~6 s of silence, the stale transport closes during the
# outage, and a healed link starts clean. Per container (network namespace).
x-router-sysctls: &router-sysctls
  net.ipv4.tcp_retries2: 5

x-router-env: &router-env
  RUST_LOG: ${WARD_ROUTER_RUST_LOG:-info,zenoh=warn}
  WARD_CONFIG: /etc/ward/node.toml

services:
  # ---------------------------------------------------------------- ops node
  router-ops:
    <<: *ward
    command: ["router"]
    hostname: router-ops
    sysctls: *router-sysctls
    environment:
      <<: *router-env
      WARD_ZENOH_USER: router-ops
    volumes:
      - ./zenoh:/etc/ward/zenoh:ro
      - ./nodes/ops.toml:/etc/ward/node.toml:ro
      - ./secrets/ca.pem:/run/secrets/ca.pem:ro
      - ./secrets/router-ops.pem:/run/secrets/router.pem:ro
      - ./secrets/router-ops.key:/run/secrets/router.key:ro
      - ./secrets/users.txt:/run/secrets/users.txt:ro
      - ./secrets/pw/router-ops:/run/secrets/zenoh-password:ro
    networks:
      ops: { aliases: [router-ops] }
      backbone: { aliases: [router-ops] }
    healthcheck:
      <<: *health
      test: ["CMD", "ward", "probe", "--zenoh-config", "/etc/ward/zenoh/client.json5", "--mode", "client",
             "--connect", "tls/router-ops:7448", "wait", "--timeout-s", "8"]

  teleop-gateway:
    <<: *ward
    command: ["teleop-gateway"]
    environment:
      <<: *knobs
      WARD_ZENOH_USER: teleop-gateway
    volumes:
      - ./zenoh:/etc/ward/zenoh:ro
      - ./nodes/ops.toml:/etc/ward/node.toml:ro
      - ./secrets/pw/teleop-gateway:/run/secrets/zenoh-password:ro
      - ./secrets/ca.pem:/run/secrets/ca.pem:ro
      - ./secrets/operator-ops.key:/run/secrets/operator.key:ro
      - ./secrets/dashboard.pem:/run/secrets/dashboard.pem:ro
      - ./secrets/dashboard.key:/run/secrets/dashboard.key:ro
      - audit:/var/lib/ward/audit
    ports:
      # The only port published to the host: the operator dashboard (HTTPS).
      - "${WARD_DASHBOARD_BIND:-127.0.0.1}:${WARD_DASHBOARD_PORT:-8080}:8080"
    networks: [ops]
    depends_on: [router-ops]
    healthcheck:
      <<: *health
      test: ["CMD", "ward", "probe", "wait", "--alive", "teleop-gateway/main", "--timeout-s", "8"]

  teleop-gateway-r2:
    <<: *ward
    # r2's operator (the simulator's scripted one, over the emulated link);
    # no dashboard: the page is served by r1's gateway.
    command: ["teleop-gateway", "--no-dashboard"]
    environment:
      <<: *knobs
      WARD_ROBOT: r2
      WARD_ZENOH_USER: teleop-gateway
    volumes:
      - ./zenoh:/etc/ward/zenoh:ro
      - ./nodes/ops.toml:/etc/ward/node.toml:ro
      - ./secrets/pw/teleop-gateway:/run/secrets/zenoh-password:ro
      - ./secrets/ca.pem:/run/secrets/ca.pem:ro
      - ./secrets/operator-ops.key:/run/secrets/operator.key:ro
    networks: [ops]
    depends_on: [router-ops]
    healthcheck:
      <<: *health
      test: ["CMD", "ward", "probe", "wait", "--alive", "teleop-gateway/r2", "--timeout-s", "8"]

  teleop-gateway-r3:
    <<: *ward
    # r3's operator (the simulator's scripted one, over the emulated link);
    # no dashboard: the page is served by r1's gateway.
    command: ["teleop-gateway", "--no-dashboard"]
    environment:
      <<: *knobs
      WARD_ROBOT: r3
      WARD_ZENOH_USER: teleop-gateway
    volumes:
      - ./zenoh:/etc/ward/zenoh:ro
      - ./nodes/ops.toml:/etc/ward/node.toml:ro
      - ./secrets/pw/teleop-gateway:/run/secrets/zenoh-password:ro
      - ./secrets/ca.pem:/run/secrets/ca.pem:ro
      - ./secrets/operator-ops.key:/run/secrets/operator.key:ro
    networks: [ops]
    depends_on: [router-ops]
    healthcheck:
      <<: *health
      test: ["CMD", "ward", "probe", "wait", "--alive", "teleop-gateway/r3", "--timeout-s", "8"]

  monitor-ops:
    <<: *ward
    command: ["probe", "watch", "--interval-s", "1"]
    environment:
      <<: *env
      WARD_ZENOH_USER: monitor
      WARD_ZENOH_CONNECT: tls/router-ops:7448
    volumes:
      - ./zenoh:/etc/ward/zenoh:ro
      - ./secrets/pw/monitor:/run/secrets/zenoh-password:ro
      - ./secrets/ca.pem:/run/secrets/ca.pem:ro
    networks: [ops]
    depends_on: [router-ops]

  # --------------------------------------------------------------- ward node
  router-ward:
    <<: *ward
    command: ["router"]
    hostname: router-ward
    sysctls: *router-sysctls
    environment:
      <<: *router-env
      WARD_ZENOH_USER: router-ward
    volumes:
      - ./zenoh:/etc/ward/zenoh:ro
      - ./nodes/ward.toml:/etc/ward/node.toml:ro
      - ./secrets/ca.pem:/run/secrets/ca.pem:ro
      - ./secrets/router-ward.pem:/run/secrets/router.pem:ro
      - ./secrets/router-ward.key:/run/secrets/router.key:ro
      - ./secrets/users.txt:/run/secrets/users.txt:ro
      - ./secrets/pw/router-ward:/run/secrets/zenoh-password:ro
    networks:
      ward: { aliases: [router-ward] }
      backbone: { aliases: [router-ward] }
    healthcheck:
      <<: *health
      test: ["CMD", "ward", "probe", "--zenoh-config", "/etc/ward/zenoh/client.json5", "--mode", "client",
             "--connect", "tls/router-ward:7448", "wait", "--timeout-s", "8"]

  sim:
    <<: *ward
    command: ["sim"]
    environment:
      <<: *knobs
      WARD_ZENOH_USER: sim
    volumes:
      - ./zenoh:/etc/ward/zenoh:ro
      - ./nodes/ward.toml:/etc/ward/node.toml:ro
      - ./secrets/pw/sim:/run/secrets/zenoh-password:ro
      - ./secrets/ca.pem:/run/secrets/ca.pem:ro
    networks: [ward]
    depends_on: [router-ward]
    healthcheck:
      <<: *health
      test: ["CMD", "ward", "probe", "wait", "--alive", "sim/main", "--timeout-s", "8"]

  sensor-gateway:
    <<: *ward
    command: ["sensor-gateway"]
    environment:
      <<: *knobs
      WARD_ZENOH_USER: sensor-gateway
    volumes:
      - ./zenoh:/etc/ward/zenoh:ro
      - ./nodes/ward.toml:/etc/ward/node.toml:ro
      - ./secrets/pw/sensor-gateway:/run/secrets/zenoh-password:ro
      - ./secrets/ca.pem:/run/secrets/ca.pem:ro
    networks: [ward]
    depends_on: [router-ward]
    healthcheck:
      <<: *health
      test: ["CMD", "ward", "probe", "wait", "--alive", "sensor-gateway/main", "--timeout-s", "8"]

  robot-agent:
    <<: *ward
    command: ["robot-agent"]
    environment:
      <<: *knobs
      # Its robot's own identity: the ACL gives it robot r1's keys only.
      WARD_ROBOT: r1
      WARD_ZENOH_USER: robot-r1
    volumes:
      - ./zenoh:/etc/ward/zenoh:ro
      - ./nodes/ward.toml:/etc/ward/node.toml:ro
      - ./secrets/pw/robot-r1:/run/secrets/zenoh-password:ro
      - ./secrets/ca.pem:/run/secrets/ca.pem:ro
      - ./secrets/robot-r1.key:/run/secrets/robot.key:ro
      - ./secrets/trust/operators:/etc/ward/trust/operators:ro
      - ./secrets/trust/learners:/etc/ward/trust/learners:ro
      - agent-state:/var/lib/ward/agent
    networks: [ward]
    depends_on: [router-ward]
    healthcheck:
      <<: *health
      test: ["CMD", "ward", "probe", "wait", "--alive", "robot-agent/r1", "--timeout-s", "8"]

  robot-agent-r2:
    <<: *ward
    command: ["robot-agent"]
    environment:
      <<: *knobs
      WARD_ROBOT: r2
      WARD_ZENOH_USER: robot-r2
    volumes:
      - ./zenoh:/etc/ward/zenoh:ro
      - ./nodes/ward.toml:/etc/ward/node.toml:ro
      - ./secrets/pw/robot-r2:/run/secrets/zenoh-password:ro
      - ./secrets/ca.pem:/run/secrets/ca.pem:ro
      - ./secrets/robot-r2.key:/run/secrets/robot.key:ro
      - ./secrets/trust/operators:/etc/ward/trust/operators:ro
      - ./secrets/trust/learners:/etc/ward/trust/learners:ro
      - agent-state-r2:/var/lib/ward/agent
    networks: [ward]
    depends_on: [router-ward]
    healthcheck:
      <<: *health
      test: ["CMD", "ward", "probe", "wait", "--alive", "robot-agent/r2", "--timeout-s", "8"]

  robot-agent-r3:
    <<: *ward
    command: ["robot-agent"]
    environment:
      <<: *knobs
      WARD_ROBOT: r3
      WARD_ZENOH_USER: robot-r3
    volumes:
      - ./zenoh:/etc/ward/zenoh:ro
      - ./nodes/ward.toml:/etc/ward/node.toml:ro
      - ./secrets/pw/robot-r3:/run/secrets/zenoh-password:ro
      - ./secrets/ca.pem:/run/secrets/ca.pem:ro
      - ./secrets/robot-r3.key:/run/secrets/robot.key:ro
      - ./secrets/trust/operators:/etc/ward/trust/operators:ro
      - ./secrets/trust/learners:/etc/ward/trust/learners:ro
      - agent-state-r3:/var/lib/ward/agent
    networks: [ward]
    depends_on: [router-ward]
    healthcheck:
      <<: *health
      test: ["CMD", "ward", "probe", "wait", "--alive", "robot-agent/r3", "--timeout-s", "8"]

  monitor-ward:
    <<: *ward
    command: ["probe", "watch", "--interval-s", "1"]
    environment:
      <<: *env
      WARD_ZENOH_USER: monitor
      WARD_ZENOH_CONNECT: tls/router-ward:7448
    volumes:
      - ./zenoh:/etc/ward/zenoh:ro
      - ./secrets/pw/monitor:/run/secrets/zenoh-password:ro
      - ./secrets/ca.pem:/run/secrets/ca.pem:ro
    networks: [ward]
    depends_on: [router-ward]

  # ------------------------------------------------------------ compute node
  router-compute:
    <<: *ward
    command: ["router"]
    hostname: router-compute
    sysctls: *router-sysctls
    environment:
      <<: *router-env
      WARD_ZENOH_USER: router-compute
    volumes:
      - ./zenoh:/etc/ward/zenoh:ro
      - ./nodes/compute.toml:/etc/ward/node.toml:ro
      - ./secrets/ca.pem:/run/secrets/ca.pem:ro
      - ./secrets/router-compute.pem:/run/secrets/router.pem:ro
      - ./secrets/router-compute.key:/run/secrets/router.key:ro
      - ./secrets/users.txt:/run/secrets/users.txt:ro
      - ./secrets/pw/router-compute:/run/secrets/zenoh-password:ro
    networks:
      compute: { aliases: [router-compute] }
      backbone: { aliases: [router-compute] }
    healthcheck:
      <<: *health
      test: ["CMD", "ward", "probe", "--zenoh-config", "/etc/ward/zenoh/client.json5", "--mode", "client",
             "--connect", "tls/router-compute:7448", "wait", "--timeout-s", "8"]

  learner:
    <<: *ward
    command: ["learner"]
    environment:
      <<: *knobs
      WARD_ZENOH_USER: learner
      # Transitions before the first update (the paper's 1000 = 500 s of driving).
      WARD_LEARNER_WARMUP_TRANSITIONS: ${WARD_LEARNER_WARMUP_TRANSITIONS:-1000}
    volumes:
      - ./zenoh:/etc/ward/zenoh:ro
      - ./nodes/compute.toml:/etc/ward/node.toml:ro
      - ./secrets/pw/learner:/run/secrets/zenoh-password:ro
      - ./secrets/ca.pem:/run/secrets/ca.pem:ro
      - ./secrets/learner.key:/run/secrets/learner.key:ro
      - ./secrets/trust/robots:/etc/ward/trust/robots:ro
      - checkpoints:/var/lib/ward/learner
    networks: [compute]
    depends_on: [router-compute]
    healthcheck:
      <<: *health
      test: ["CMD", "ward", "probe", "wait", "--alive", "learner/main", "--timeout-s", "8"]

  # ------------------------------------------------------------ metrics
  # Prometheus (Debian's, deploy/prometheus/) scraping every service. It joins
  # each node's network but not the backbone, and publishes no port: read it
  # with `docker exec <project>_prometheus_1 promtool query instant
  # http://localhost:9090 'EXPR'`, or publish 9090 on the host for a hospital's
  # own Grafana.
  prometheus:
    image: ${WARD_PROMETHEUS_IMAGE:-ward-prometheus:local}
    restart: unless-stopped
    stop_grace_period: 10s
    logging:
      driver: json-file
      options: { max-size: "20m", max-file: "3" }
    volumes:
      - metrics:/var/lib/prometheus
    networks: [ops, ward, compute]
    healthcheck:
      <<: *health
      test: ["CMD", "promtool", "query", "instant", "http://localhost:9090", "up"]

networks:
  # ops is not internal: it carries the dashboard's published port.
  ops: {}
  ward: { internal: true }
  compute: { internal: true }
  backbone: { internal: true }

volumes:
  audit: {}
  checkpoints: {}
  agent-state: {}
  agent-state-r2: {}
  agent-state-r3: {}
  metrics: {}
