# The `ward` image: one binary for every service and for the node routers.
# The binary is built on the host (`cargo build --release -p ward`, Debian 12
# like this base, so glibc matches) and copied in: no Rust toolchain in the
# image, no second zenoh build. Build context: a folder holding only `ward`
# (deploy/hospital.sh image does this).
#
# The base is the official Debian image where pulling works; where it does not,
# deploy/base-image.sh debootstraps the same release under the same tag.
FROM debian:bookworm-slim
# Nothing to install: the binary needs only glibc and libgcc_s (in the base);
# TLS is rustls with the hospital's own CA, so not even ca-certificates.
RUN useradd --system --uid 10001 --user-group --home-dir /var/lib/ward --create-home ward \
 && mkdir -p /var/lib/ward/audit /var/lib/ward/learner /var/lib/ward/agent /etc/ward/zenoh \
 && chown -R ward:ward /var/lib/ward
COPY ward /usr/local/bin/ward
USER ward
WORKDIR /var/lib/ward
ENV RUST_LOG=info,zenoh=warn
ENTRYPOINT ["/usr/local/bin/ward"]
CMD ["--help"]
