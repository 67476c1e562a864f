# The deployment's metrics server: scrapes every service's `GET /metrics`
# (WARD_METRICS_LISTEN, port 9464 on its node's network) every 5 s. It sits
# on each node's network (never on the routers' backbone), so it reaches
# the services without giving them a path to one another.
global:
  scrape_interval: 5s
  scrape_timeout: 4s
scrape_configs:
  - job_name: ward
    static_configs:
      - targets: ["teleop-gateway:9464", "teleop-gateway-r2:9464", "teleop-gateway-r3:9464"]
        labels: { node: ops }
      - targets: ["sim:9464", "sensor-gateway:9464", "robot-agent:9464", "robot-agent-r2:9464", "robot-agent-r3:9464"]
        labels: { node: ward }
      - targets: ["learner:9464"]
        labels: { node: compute }
