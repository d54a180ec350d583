#!/usr/bin/env bash
# make demo's script (scripts/demo) on this build: it locks, and it leaves nothing behind (no
# snapshot directory, no state file, no CSV whose path it printed), wherever the temporary
# directory is: it runs here with TMPDIR a fresh directory that must be empty afterwards.
# Usage: demo_test.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
build=$1
src=$2
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
out=$(TMPDIR=$tmp bash "$src/scripts/demo" "$build" 2>&1) || {
  echo "demo failed:" >&2
  echo "$out" >&2
  exit 1
}
grep -q "demo: locked" <<<"$out" || { echo "no lock: $out" >&2; exit 1; }
left=$(find "$tmp" -mindepth 1 | head -20)
if [ -n "$left" ]; then
  echo "demo left behind:" >&2
  echo "$left" >&2
  exit 1
fi
# What it says it arms is what it arms.
grep -q "arm --strategy model" <<<"$out" && grep -q "arm (state armed" <<<"$out" ||
  { echo "the demo does not arm what it says: $out" >&2; exit 1; }
if grep -q "the model strategy" "$src/scripts/demo" && grep -q "guided2, D" "$src/scripts/demo"; then
  echo "scripts/demo's comment names another strategy than it arms" >&2
  exit 1
fi
echo "demo: locked, nothing left in $tmp"
