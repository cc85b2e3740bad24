#!/bin/sh
# make-grpc-certs.sh DIR: a private CA and the certificates the cosafe gRPC
# servers and clients use for TLS and mutual TLS (services/common/grpc_security.h).
#
#   DIR/ca.pem, DIR/ca.key          the CA (EC P-256, 10 years)
#   DIR/server.pem, DIR/server.key  server certificate, SAN IP:127.0.0.1,
#                                   DNS:localhost (plus $COSAFE_CERT_SANS, e.g.
#                                   "DNS:learner,IP:10.0.0.5"); extended key
#                                   usage serverAuth and clientAuth, so a
#                                   process that serves and calls (the
#                                   learner) can present it as a client too
#   DIR/client.pem, DIR/client.key  client certificate (clientAuth), CN cosafe-client
#   DIR/token                       a random bearer token (--token-file)
#
# Idempotent: files that exist are kept (delete DIR to start over). No
# network access; needs only openssl. Keys are created mode 0600.
set -eu

if [ $# -ne 1 ]; then
  echo "usage: $0 DIR" >&2
  exit 2
fi
dir=$1
mkdir -p "$dir"
umask 077
days=3650
sans="IP:127.0.0.1,DNS:localhost${COSAFE_CERT_SANS:+,$COSAFE_CERT_SANS}"

if [ ! -s "$dir/ca.pem" ] || [ ! -s "$dir/ca.key" ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$dir/ca.key" -out "$dir/ca.pem" -days "$days" -subj "/CN=cosafe-ca" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
  rm -f "$dir/server.pem" "$dir/client.pem"  # signed by an older CA
fi

# issue NAME CN EKU SAN: NAME.key and NAME.pem signed by the CA.
issue() {
  name=$1 cn=$2 eku=$3 san=$4
  if [ -s "$dir/$name.pem" ] && [ -s "$dir/$name.key" ]; then
    return 0
  fi
  ext="$dir/$name.ext"
  {
    echo "basicConstraints=critical,CA:FALSE"
    echo "keyUsage=critical,digitalSignature,keyEncipherment"
    echo "extendedKeyUsage=$eku"
    if [ -n "$san" ]; then echo "subjectAltName=$san"; fi
  } >"$ext"
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$dir/$name.key" -out "$dir/$name.csr" -subj "/CN=$cn" 2>/dev/null
  openssl x509 -req -in "$dir/$name.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca.key" \
    -CAcreateserial -out "$dir/$name.pem" -days "$days" -sha256 -extfile "$ext" 2>/dev/null
  rm -f "$dir/$name.csr" "$ext"
}

issue server cosafe-server "serverAuth,clientAuth" "$sans"
issue client cosafe-client "clientAuth" ""

if [ ! -s "$dir/token" ]; then
  openssl rand -hex 32 >"$dir/token"
fi
chmod 644 "$dir/ca.pem" "$dir/server.pem" "$dir/client.pem"
echo "$dir: ca.pem server.pem/.key ($sans) client.pem/.key token"
