# One image, one executable for both roles: `hmas run` (coordinator) and `hmas worker`.
# Build from the repository root: docker build -f deploy/Dockerfile -t hmas:0.1.0 .
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release -p hmas-coordinator --bin hmas

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --home /var/lib/hmas hmas && mkdir -p /var/lib/hmas && chown hmas /var/lib/hmas
COPY --from=build /src/target/release/hmas /usr/local/bin/
USER 10001
WORKDIR /var/lib/hmas
ENTRYPOINT ["/usr/local/bin/hmas"]
