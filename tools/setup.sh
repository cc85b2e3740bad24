#!/usr/bin/env bash
# Installs every Debian package cosafe needs to build, test and benchmark.
# Idempotent: packages already installed are skipped, so a second run only
# checks and exits. Must run as root (CI and development machines do).
set -euo pipefail

PACKAGES=(
  # toolchain
  build-essential cmake ninja-build pkg-config git
  # core libraries
  libabsl-dev libspdlog-dev libfmt-dev libeigen3-dev libcli11-dev
  libyaml-cpp-dev nlohmann-json3-dev
  # RPC and serialisation
  libgrpc++-dev libgrpc-dev protobuf-compiler protobuf-compiler-grpc libprotobuf-dev
  # the Python client (clients/python): stubs generated from proto/ at build time
  python3-grpcio python3-protobuf
  # DDS: Fast DDS (+ generator, tools) and Cyclone DDS (+ idlc)
  libfastrtps-dev libfastcdr-dev fastddsgen fastdds-tools
  cyclonedds-dev cyclonedds-tools
  # persistence
  libsqlite3-dev sqlite3
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev
  # the limb firmware (ATmega328P), its simulator (firmware in the loop)
  # and the fuzzers of the serial protocol (libFuzzer ships with clang)
  gcc-avr avr-libc binutils-avr simavr libsimavr-dev libelf-dev clang
  # libFuzzer and the sanitizer runtimes (only a Recommends of clang)
  libclang-rt-14-dev
  # deploy/security/make-grpc-certs.sh (the gRPC TLS tests make their certificates with it)
  openssl
  # network namespaces for DDS tests
  iproute2 util-linux
  # validates docker-compose.yml without a Docker engine (tests/deploy)
  docker-compose
)
if [ "${1:-}" = "--bench" ]; then
  # PyTorch side of the side-by-side benchmark (Debian's torch uses the
  # system OpenBLAS through libblas.so.3).
  PACKAGES+=(python3-torch python3-numpy libopenblas0-pthread)
fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ "${#missing[@]}" -eq 0 ]; then
  echo "setup: all ${#PACKAGES[@]} packages already installed"
  exit 0
fi

if [ "$(id -u)" -ne 0 ]; then
  echo "setup: missing packages (${missing[*]}) and not root; run as root" >&2
  exit 1
fi

echo "setup: installing ${#missing[@]} packages: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${missing[@]}"
echo "setup: done"
