#!/usr/bin/env bash
# cmake --install into a temporary prefix, then as a packager does (DESTDIR with prefix /usr):
# every file lands under the prefix (or DESTDIR), the unit's ExecStart and --config name the
# installed binary and configuration, the installed unit passes systemd-analyze verify, and a
# reinstall keeps a configuration the commissioners have edited.
set -euo pipefail
build="$1"
here=$(cd "$(dirname "$0")" && pwd)
tmp=$(mktemp -d /tmp/gl-install-test.XXXXXX)
trap 'rm -rf "$tmp"' EXIT
fail() { echo "install_test: $*" >&2; exit 1; }

prefix="$tmp/prefix"
out=$(cmake --install "$build" --prefix "$prefix" 2>&1) || fail "cmake --install failed: $out"
outside=$(printf '%s\n' "$out" | sed -n 's/^-- \(Installing\|Up-to-date\): //p' | grep -v "^$prefix/" || true)
[ -z "$outside" ] || fail "installed outside the prefix $prefix:"$'\n'"$outside"
unit="$prefix/lib/systemd/system/guidelockd.service"
[ -f "$unit" ] || fail "no unit at $unit"
exec_line=$(grep '^ExecStart=' "$unit")
[ "$exec_line" = "ExecStart=$prefix/sbin/guidelockd --config $prefix/etc/guidelock/guidelock.toml" ] ||
  fail "unexpected $exec_line"
[ -x "$prefix/sbin/guidelockd" ] || fail "no $prefix/sbin/guidelockd"
for f in guidelock.toml guidelock.toml.dist cyclonedds-network.xml; do
  [ -f "$prefix/etc/guidelock/$f" ] || fail "no $prefix/etc/guidelock/$f"
done
for b in guidelockctl guidelock-sim guidelock-pki guidelock-bridge-emu guidelock-console; do
  [ -x "$prefix/bin/$b" ] || fail "no $prefix/bin/$b"
done
for m in man8/guidelockd.8 man1/guidelockctl.1 man1/guidelock-sim.1 man1/guidelock-bridge-emu.1 \
  man1/guidelock-console.1 man1/guidelock-pki.1; do
  [ -f "$prefix/share/man/$m" ] || fail "no man page $prefix/share/man/$m"
  # (grep reads a variable, not a pipe: with pipefail, grep -q's early exit fails the pipe)
  page=$(MANWIDTH=80 man -l "$prefix/share/man/$m" 2>/dev/null)
  grep -q '^NAME' <<<"$page" || fail "$m does not render"
  # The footer: "PROGRAM VERSION  DATE  TITLE", its fields apart (a long source ran into the date).
  footer=$(tail -n 1 <<<"$page")
  [[ "$footer" =~ ^[a-z-]+\ [0-9]+\.[0-9]+\.[0-9]+\ +[A-Z][a-z]+\ [0-9]{4}\ + ]] ||
    fail "$m's footer is garbled: '$footer'"
done
# The documentation the man pages point at.
for d in README.md docs/method.md docs/security.md docs/snapshots.md docs/results.md; do
  [ -f "$prefix/share/doc/guidelock/$d" ] || fail "no $prefix/share/doc/guidelock/$d"
done
# A prefix install keeps its configuration in the prefix: the unit must not make /etc/guidelock.
! grep -q '^ConfigurationDirectory=' "$unit" ||
  fail "the unit of a prefix install creates /etc/guidelock (ConfigurationDirectory=)"
grep -q -- '--strategy' <<<"$(man -l "$prefix/share/man/man1/guidelockctl.1" 2>/dev/null)" ||
  fail "guidelockctl.1 lacks its subcommands' options"
for c in guidelockctl guidelockd guidelock-sim guidelock-bridge-emu guidelock-console guidelock-pki; do
  [ -f "$prefix/share/bash-completion/completions/$c" ] || fail "no bash completion for $c"
done
"$prefix/sbin/guidelockd" --check-config "$prefix/etc/guidelock/guidelock.toml" >/dev/null ||
  fail "the installed configuration does not check"
bash "$here/systemd_verify.sh" "$unit"

# A reinstall keeps an edited configuration.
echo "# edited" >> "$prefix/etc/guidelock/guidelock.toml"
cmake --install "$build" --prefix "$prefix" >/dev/null
tail -n 1 "$prefix/etc/guidelock/guidelock.toml" | grep -q '^# edited$' ||
  fail "a reinstall replaced the edited guidelock.toml"

# A packager: DESTDIR moves the files, the unit names the final paths.
dest="$tmp/dest"
DESTDIR="$dest" cmake --install "$build" --prefix /usr >/dev/null
[ -x "$dest/usr/sbin/guidelockd" ] || fail "DESTDIR: no $dest/usr/sbin/guidelockd"
[ -f "$dest/etc/guidelock/guidelock.toml" ] || fail "DESTDIR: no $dest/etc/guidelock/guidelock.toml"
grep -qx 'ExecStart=/usr/sbin/guidelockd --config /etc/guidelock/guidelock.toml' \
  "$dest/usr/lib/systemd/system/guidelockd.service" || fail "DESTDIR: the unit names the wrong paths"
grep -qx 'ConfigurationDirectory=guidelock' "$dest/usr/lib/systemd/system/guidelockd.service" ||
  fail "DESTDIR with prefix /usr: the unit has no ConfigurationDirectory=guidelock"
echo "install_test: ok ($prefix, DESTDIR=$dest with prefix /usr)"
