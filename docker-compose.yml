# The cosafe training cluster, one service per container (deploy/README.md).
#
#   docker compose up -d --scale env-sim=4     # four simulators, one learner
#   cosafe submit examples/quickstart.yaml --server 127.0.0.1:50051 --watch
#
# Every container runs the image of deploy/Dockerfile. gRPC listens on
# 0.0.0.0 inside the private `cosafe` bridge network (services find each
# other by service name through Docker's DNS); only the learner and the
# metrics store are published, and only on the host's 127.0.0.1. A service
# refuses a non-loopback address without TLS, so each says `--insecure`
# for that private network; for TLS and bearer tokens instead, see
# deploy/security/make-grpc-certs.sh and the --tls-cert/--tls-key/
# --token-file flags (docs/ARCHITECTURE.md, Control plane).
#
# DDS: Cyclone DDS with deploy/dds/cyclonedds_lan.xml (mounted read-only):
# the interface is named, not guessed (COSAFE_DDS_INTERFACE=eth0, the only
# interface of a container on one network), and participants discover each
# other by SPDP multicast, which a Docker bridge carries between its
# containers. That is what lets env-sim scale: replicas get addresses that
# are not known in advance, so a profile listing unicast peers (Fast DDS's
# fastdds_lan.xml) cannot name them, and the fastdds backend refuses any
# non-loopback interface today anyway. User data is unicast.
#
# Validate without an engine: docker-compose -f docker-compose.yml config -q

x-cosafe-service: &cosafe-service
  image: cosafe:latest
  build:
    context: .
    dockerfile: deploy/Dockerfile
  restart: unless-stopped
  stop_grace_period: 20s
  networks: [cosafe]
  environment:
    COSAFE_DDS_INTERFACE: eth0
  volumes:
    - ./deploy/dds:/etc/cosafe/dds:ro

x-healthcheck-timing: &healthcheck-timing
  interval: 5s
  timeout: 5s
  retries: 12
  start_period: 10s

services:
  metrics-store:
    <<: *cosafe-service
    container_name: cosafe-metrics-store
    command: ["cosafe-metrics-store", "--listen", "0.0.0.0:50052", "--insecure",
              "--db", "/var/lib/cosafe/cosafe.db"]
    volumes:
      - metrics:/var/lib/cosafe
    ports:
      - "127.0.0.1:50052:50052"
    healthcheck:
      <<: *healthcheck-timing
      test: ["CMD", "cosafe-health", "127.0.0.1:50052",
             "--service", "cosafe.metrics.v1.MetricsStore", "--timeout-ms", "3000"]

  # Scalable: no container_name, no host port (docker compose up --scale
  # env-sim=N); the learner resolves env-sim to every replica's address.
  env-sim:
    <<: *cosafe-service
    command: ["cosafe-env-sim", "--listen", "0.0.0.0:50061", "--insecure", "--transport", "cyclonedds",
              "--dds-profile", "/etc/cosafe/dds/cyclonedds_lan.xml"]
    healthcheck:
      <<: *healthcheck-timing
      test: ["CMD", "cosafe-health", "127.0.0.1:50061",
             "--service", "cosafe.envsim.v1.EnvSim", "--timeout-ms", "3000"]

  policy-server:
    <<: *cosafe-service
    container_name: cosafe-policy-server
    command: ["cosafe-policy-server", "--listen", "0.0.0.0:50062", "--insecure", "--transport", "cyclonedds",
              "--dds-profile", "/etc/cosafe/dds/cyclonedds_lan.xml"]
    healthcheck:
      <<: *healthcheck-timing
      test: ["CMD", "cosafe-health", "127.0.0.1:50062",
             "--service", "cosafe.policy.v1.PolicyServer", "--timeout-ms", "3000"]

  safety-filter:
    <<: *cosafe-service
    container_name: cosafe-safety-filter
    command: ["cosafe-safety-filter", "--listen", "0.0.0.0:50063", "--insecure", "--transport", "cyclonedds",
              "--dds-profile", "/etc/cosafe/dds/cyclonedds_lan.xml"]
    healthcheck:
      <<: *healthcheck-timing
      test: ["CMD", "cosafe-health", "127.0.0.1:50063",
             "--service", "cosafe.safetyfilter.v1.SafetyFilter", "--timeout-ms", "3000"]

  learner:
    <<: *cosafe-service
    container_name: cosafe-learner
    command: ["cosafe-learner", "--listen", "0.0.0.0:50051", "--insecure", "--transport", "cyclonedds",
              "--dds-profile", "/etc/cosafe/dds/cyclonedds_lan.xml",
              "--metrics-store", "metrics-store:50052",
              "--policy-server", "policy-server:50062",
              "--safety-filter", "safety-filter:50063",
              "--env-sim", "env-sim:50061"]
    ports:
      - "127.0.0.1:50051:50051"
    depends_on:
      metrics-store:
        condition: service_healthy
      env-sim:
        condition: service_healthy
      policy-server:
        condition: service_healthy
      safety-filter:
        condition: service_healthy
    healthcheck:
      <<: *healthcheck-timing
      test: ["CMD", "cosafe-health", "127.0.0.1:50051",
             "--service", "cosafe.experiments.v1.Experiments", "--timeout-ms", "3000"]

networks:
  cosafe:
    driver: bridge

volumes:
  metrics:
