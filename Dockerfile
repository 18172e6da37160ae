# skinwire: multi-stage build, slim non-root runtime.
#   docker build -t skinwire .
#   docker run -p 8080:8080 -v skinwire-data:/data skinwire
FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock clippy.toml openapi.yaml ./
# tokio_unstable, for the server runtime's scheduling (see the file).
COPY .cargo .cargo
COPY src src
COPY crates crates
COPY benches benches
# The service embeds the viewer, its JavaScript client and the API's
# description (served at /viewer and /openapi.yaml).
COPY viewer viewer
COPY clients/js clients/js
# One portable binary: kernels are chosen at run time, so no target-cpu here.
# The dist profile: release with thin LTO, so the core inlines into the
# service across their crates (Cargo.toml says why).
RUN cargo build --profile dist --locked --bin skinwire \
 && strip target/dist/skinwire

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --no-create-home --shell /usr/sbin/nologin skinwire \
 && mkdir -p /data \
 && chown skinwire /data
COPY --from=build /src/target/dist/skinwire /usr/local/bin/skinwire
USER skinwire
ENV SKINWIRE_ADDR=0.0.0.0:8080 \
    SKINWIRE_DATA=/data
VOLUME ["/data"]
EXPOSE 8080
# The binary probes itself: the slim image has no curl.
HEALTHCHECK --interval=10s --timeout=3s --start-period=10s --retries=3 \
  CMD ["skinwire", "probe", "--url", "http://127.0.0.1:8080/healthz"]
STOPSIGNAL SIGTERM
ENTRYPOINT ["skinwire"]
CMD ["serve"]
