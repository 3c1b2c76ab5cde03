#!/bin/sh
# Make a fleet CA (once) and one certificate per name, for Zenoh mutual TLS.
#
#   deploy/zenoh/make-certs.sh OUTDIR vehicle-1 vehicle-2 vehicle-3 vehicle-4 gcs
#
# Each name becomes the certificate's common name, which the access-control list
# matches (vehicle-<id>, gcs). Every peer both listens and connects, so each
# certificate is good for server and client authentication. The names a peer is
# reached by go in subjectAltName: set SAN, e.g. SAN="DNS:uav1.mesh,IP:10.0.0.11";
# the default is loopback only. Re-running keeps an existing CA.
set -eu
[ $# -ge 2 ] || { echo "usage: $0 OUTDIR NAME..." >&2; exit 2; }
out=$1; shift
mkdir -p "$out"
cd "$out"
umask 077
if [ ! -f ca.key ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -keyout ca.key -out ca.pem \
    -days 3650 -subj "/CN=uav-fleet-ca" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
fi
for name in "$@"; do
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -keyout "$name.key" -out "$name.csr" \
    -subj "/CN=$name" 2>/dev/null
  printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=%s\n' \
    "${SAN:-DNS:localhost,IP:127.0.0.1}" > "$name.ext"
  openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -days 825 -out "$name.pem" \
    -extfile "$name.ext" 2>/dev/null
  rm -f "$name.csr" "$name.ext"
done
chmod 644 ./*.pem
echo "certificates in $out: ca.pem and $*"
