#!/usr/bin/env bash
# A private CA and one certificate per host (or per node), in certs/, and for each a
# self-contained Zenoh config for every zuav process on that host (mutual TLS, names
# checked: each certificate names its host's addresses).
#
# Usage: deploy/make-certs.sh NAME=ADDR[,ADDR...] [NAME=ADDR...]
#   e.g. deploy/make-certs.sh hosta=10.0.0.1 hostb=10.0.0.2,uav-b.example.org
# Each ADDR is an IP address or a DNS name the other hosts reach NAME by; every
# certificate also names NAME, localhost and 127.0.0.1 (the processes of one host
# reach each other over loopback).
#
# Writes certs/ca.pem and certs/ca.key (the CA: keep ca.key off the fleet), and per NAME
# certs/NAME.pem, certs/NAME.key and certs/NAME.json5. Copy certs/NAME.json5 to host NAME
# (it holds the CA, the certificate and its key, inline) and give it to every zuav
# command there: `--zenoh-config NAME.json5` with `tls/` endpoints (deploy/README.md).
# Running it again keeps the CA (so older certificates stay valid) and remakes NAME's.
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: make-certs.sh NAME=ADDR[,ADDR...] [NAME=ADDR...]" >&2; exit 2; }
for spec in "$@"; do
  name=${spec%%=*}
  [[ $name =~ ^[A-Za-z0-9][A-Za-z0-9.-]*$ ]] || {
    echo "make-certs.sh: bad name '$name' in '$spec' (letters, digits, '.', '-')" >&2; exit 2; }
done
mkdir -p certs && cd certs
umask 077
if [ ! -f ca.key ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days 365 -subj "/CN=zuav-ca" \
    -keyout ca.key -out ca.pem 2>/dev/null
fi
b64() { base64 -w0 < "$1"; }
for spec in "$@"; do
  name=${spec%%=*}
  addrs=""
  [ "$name" != "$spec" ] && addrs=${spec#*=}
  san="DNS:$name,DNS:localhost,IP:127.0.0.1"
  IFS=, read -ra list <<< "$addrs"
  for a in "${list[@]}"; do
    [ -n "$a" ] || continue
    if [[ $a =~ ^[0-9.]+$ || $a == *:* ]]; then san="$san,IP:$a"; else san="$san,DNS:$a"; fi
  done
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -subj "/CN=$name" -keyout "$name.key" \
    -out "$name.csr" 2>/dev/null
  printf "subjectAltName=%s\n" "$san" > "$name.ext"
  openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -days 365 \
    -extfile "$name.ext" -out "$name.pem" 2>/dev/null
  rm "$name.csr" "$name.ext"
  cat > "$name.json5" <<EOF
// Mutual TLS for every zuav process on host $name ($san), made by make-certs.sh.
// Use tls/ endpoints: zuav up --protocol tls --zenoh-config $name.json5 ...
//                     zuav agent ... --connect tls/... --listen tls/0.0.0.0:0 --zenoh-config $name.json5
{
  transport: {
    link: {
      tls: {
        root_ca_certificate_base64: "$(b64 ca.pem)",
        enable_mtls: true,
        verify_name_on_connect: true,
        listen_certificate_base64: "$(b64 "$name.pem")",
        listen_private_key_base64: "$(b64 "$name.key")",
        connect_certificate_base64: "$(b64 "$name.pem")",
        connect_private_key_base64: "$(b64 "$name.key")",
      },
    },
  },
}
EOF
  echo "certs/$name.json5: for host $name ($san)"
done
echo "certs/ca.key signs them all: keep it off the fleet"
