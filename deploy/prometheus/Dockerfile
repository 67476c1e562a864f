# The deployment's metrics server: Debian's own Prometheus (the `prometheus`
# package's binaries, copied from the host that builds the image as the ward
# binary is: no registry to pull an image from). Build context: a folder
# holding `prometheus`, `promtool` and `prometheus.yml` (deploy/hospital.sh
# image does this).
FROM debian:bookworm-slim
RUN useradd --system --uid 10002 --user-group --home-dir /var/lib/prometheus --create-home prometheus
COPY prometheus promtool /usr/local/bin/
COPY prometheus.yml /etc/prometheus/prometheus.yml
USER prometheus
WORKDIR /var/lib/prometheus
EXPOSE 9090
ENTRYPOINT ["/usr/local/bin/prometheus", "--config.file=/etc/prometheus/prometheus.yml", \
            "--storage.tsdb.path=/var/lib/prometheus/data", "--storage.tsdb.retention.time=15d", \
            "--web.listen-address=:9090"]
