# syntax=docker/dockerfile:1
#
# Apex: the `apex` binary (coordinator, worker and client commands) in a slim
# Debian image. Build from the repository root:
#
#     docker build -t apex:0.1.0 .
#
# The tag is `<title>:<version>` of the labels below; docker-compose.yml and
# deploy/ name the same image (tests/deploy_files.rs checks that they agree).

# ---- build stage: the workspace's rust-version or newer ---------------------
FROM rust:1.89-bookworm AS build
WORKDIR /src
COPY . .
# Cache mounts keep the registry and the target folder between builds; the
# binary is copied out of the cached folder so that the next stage sees it.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked -p apex \
    && install -D -m 0755 target/release/apex /out/apex

# ---- runtime stage: the binary, CA certificates, a non-root user ------------
FROM debian:bookworm-slim AS runtime
LABEL org.opencontainers.image.title="apex" \
      org.opencontainers.image.version="0.1.0" \
      org.opencontainers.image.description="Apex coordinator, worker and client" \
      org.opencontainers.image.licenses="MIT"
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && groupadd --system --gid 10001 apex \
    && useradd --system --uid 10001 --gid apex --home-dir /var/lib/apex --create-home apex
COPY --from=build /out/apex /usr/local/bin/apex
# The default SQLite database (`sqlite://apex.db?mode=rwc`) lands here; with
# PostgreSQL the container writes nothing.
WORKDIR /var/lib/apex
# Numeric, so that Kubernetes' runAsNonRoot can verify it.
USER 10001:10001
EXPOSE 8080
ENTRYPOINT ["apex"]
CMD ["serve", "--bind", "0.0.0.0:8080"]
