# The ucavlink binary in a small image, for the Kubernetes campaign (deploy/k8s-sweep-job.yaml).
#   docker build -f deploy/Dockerfile -t ucavlink:latest .
FROM rust:1-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --bin ucavlink

FROM debian:bookworm-slim
COPY --from=build /src/target/release/ucavlink /usr/local/bin/ucavlink
ENTRYPOINT ["ucavlink"]
