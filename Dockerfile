# shoal: one image, one binary; each compose service runs one subcommand.
# Build: docker build -t shoal .   (no Docker engine on the CI machines; the
# compose file is validated offline with `docker-compose config -q`.)
FROM rust:1-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked -p shoal

FROM debian:bookworm-slim
# The bridge needs access to the radio's serial device: run as a user in the
# dialout group (the group owning /dev/ttyUSB* on Debian).
RUN useradd --system --uid 10001 --groups dialout shoal \
 && mkdir -p /var/lib/shoal/logs /etc/shoal \
 && chown -R shoal /var/lib/shoal
COPY --from=build /src/target/release/shoal /usr/local/bin/shoal
USER shoal
ENTRYPOINT ["/usr/local/bin/shoal"]
