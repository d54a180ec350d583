#!/bin/bash
# guidelock-pki's input checks (tools/guidelock-pki): an impossible date is refused with exit 2
# before anything is written, and with explicit dates far in the future the CAs outlive the
# identities they sign.
set -euo pipefail
pki="$1/tools/guidelock-pki/guidelock-pki"  # $1: the source tree (the tool is a script)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
fail() { echo "pki_cli_test: $*" >&2; exit 1; }

rc=0
"$pki" --out "$work/bad" --not-before 20261399000000Z --not-after 20301231000000Z \
  2>"$work/err" || rc=$?
[ "$rc" -eq 2 ] || fail "month 13 gave exit $rc, not 2"
grep -q "20261399000000Z' is not a valid date" "$work/err" || fail "error text: $(cat "$work/err")"
[ ! -e "$work/bad" ] || fail "something was written for a refused date: $(ls -R "$work/bad")"

"$pki" --out "$work/far" --not-before 20260101000000Z --not-after 20600101000000Z >/dev/null
ca_end=$(date -u -d "$(openssl x509 -in "$work/far/ca/identity_ca.pem" -noout -enddate | cut -d= -f2)" +%s)
id_end=$(date -u -d "$(openssl x509 -in "$work/far/daemon/cert.pem" -noout -enddate | cut -d= -f2)" +%s)
[ "$ca_end" -ge "$id_end" ] || fail "the identity CA ends before the identity it signs"
# --version names the project version of the tree it belongs to.
project_version=$(sed -n 's/^project(guidelock VERSION \([0-9.]*\).*/\1/p' "$1/CMakeLists.txt")
[ "$("$pki" --version)" = "guidelock-pki $project_version" ] ||
  fail "--version says '$("$pki" --version)', the project is $project_version"
echo "pki_cli_test: ok"
