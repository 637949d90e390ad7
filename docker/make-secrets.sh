#!/bin/sh
# Make the certificates and passwords of docker/compose.secure.yaml (docs/deploy.md, "Secure bus"):
#   [CAMERAS=6] docker/make-secrets.sh [ROUTER_NAME ...]   (default name: router, the compose service; give the host
#                                                            names / IPs clients use; the first is the common name)
# writes docker/certs/{ca,router}.{pem,key} (a CA of its own and the router's certificate for those names) and
# docker/secrets/{users.txt,agent0..agent<CAMERAS-1>,target,observer,router} (random passwords, one file per user;
# users.txt is the router's dictionary for --users).
# Keep docker/secrets/ and docker/certs/*.key private (they are in .gitignore). Needs openssl.
set -eu
cd "$(dirname "$0")"
mkdir -p certs secrets
[ "$#" -gt 0 ] || set -- router
san=""
for n in "$@"; do
  case "$n" in *[!0-9.]*) san="$san,DNS:$n" ;; *) san="$san,IP:$n" ;; esac
done
san="${san#,}"
openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 365 -subj "/CN=flycam-sitl CA" \
  -keyout certs/ca.key -out certs/ca.pem 2>/dev/null
openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$1" \
  -keyout certs/router.key -out certs/router.csr 2>/dev/null
printf 'subjectAltName=%s\nbasicConstraints=critical,CA:FALSE\nextendedKeyUsage=serverAuth,clientAuth\n' "$san" \
  > certs/router.ext
openssl x509 -req -in certs/router.csr -CA certs/ca.pem -CAkey certs/ca.key -CAcreateserial -days 365 \
  -extfile certs/router.ext -out certs/router.pem 2>/dev/null
rm -f certs/router.csr certs/router.ext certs/ca.srl
umask 077
: > secrets/users.txt
i=0
users=""
while [ "$i" -lt "${CAMERAS:-6}" ]; do users="$users agent$i"; i=$((i + 1)); done
for user in $users target observer router; do
  pw=$(openssl rand -hex 16)
  printf '%s\n' "$pw" > "secrets/$user"
  printf '%s:%s\n' "$user" "$pw" >> secrets/users.txt
done
echo "wrote docker/certs (CA, router certificate for: $*) and docker/secrets (users.txt + one password per user)"
