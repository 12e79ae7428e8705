#!/usr/bin/env bash
# Makes the certificates of the secured zenoh link (link security): a private CA and one
# identity per role, CN = the role name, which is what the link's access control matches
# (zenoh `access_control` subjects by `cert_common_names`).
#
# usage: deploy/certs/make-certs.sh [OUTDIR] [ROLE[=SAN,SAN...]]...
#   OUTDIR  default runs/certs (gitignored: private keys never go into git)
#   ROLE    default: drone ground monitor. Each gets OUTDIR/ROLE.pem (certificate) and
#           OUTDIR/ROLE.key (private key, mode 600). SANs name the host a peer connects to, since
#           zenoh verifies the listener's name (verify_name_on_connect): e.g.
#           drone=IP:192.168.1.10,DNS:drone.local. DNS:ROLE, DNS:localhost and IP:127.0.0.1 are
#           always there.
# Output: OUTDIR/ca.pem (the root every peer trusts), OUTDIR/ca.key (keep it off the vehicle).
# An existing CA in OUTDIR is reused, so adding a role later keeps the others valid; an existing
# identity is replaced.
# Needs openssl (scripts/setup.sh installs it).
set -euo pipefail

out=${1:-runs/certs}
[ $# -gt 0 ] && shift
roles=("$@")
[ ${#roles[@]} -eq 0 ] && roles=(drone ground monitor)
days=${VNAV_CERT_DAYS:-825}

command -v openssl >/dev/null || { echo "make-certs: openssl not found (run scripts/setup.sh)" >&2; exit 1; }
mkdir -p "$out"
umask 077

if [ ! -s "$out/ca.pem" ] || [ ! -s "$out/ca.key" ]; then
  # EC P-256 keys in PKCS#8: what rustls (zenoh's TLS) loads.
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$out/ca.key"
  openssl req -x509 -new -key "$out/ca.key" -sha256 -days "$days" -subj "/CN=vnav-ca" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$out/ca.pem"
  echo "make-certs: new CA $out/ca.pem"
fi

for spec in "${roles[@]}"; do
  role=${spec%%=*}
  extra=""
  [ "$spec" != "$role" ] && extra=",${spec#*=}"
  if ! [[ $role =~ ^[A-Za-z0-9_-]+$ ]]; then
    echo "make-certs: role name '$role' must be letters, digits, - or _" >&2
    exit 1
  fi
  ext="$out/$role.ext"
  # Both serverAuth and clientAuth: a peer both listens and connects.
  cat >"$ext" <<EXT
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyAgreement
extendedKeyUsage=serverAuth,clientAuth
subjectAltName=DNS:$role,DNS:localhost,IP:127.0.0.1$extra
EXT
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$out/$role.key"
  openssl req -new -key "$out/$role.key" -subj "/CN=$role" -out "$out/$role.csr"
  openssl x509 -req -in "$out/$role.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -CAcreateserial \
    -sha256 -days "$days" -extfile "$ext" -out "$out/$role.pem" 2>/dev/null
  rm -f "$out/$role.csr" "$ext"
  openssl verify -CAfile "$out/ca.pem" "$out/$role.pem" >/dev/null
  echo "make-certs: $role -> $out/$role.pem, $out/$role.key (SAN DNS:$role,DNS:localhost,IP:127.0.0.1$extra)"
done
chmod 644 "$out"/*.pem
