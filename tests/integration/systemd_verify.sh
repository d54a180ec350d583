#!/usr/bin/env bash
# systemd-analyze verify on guidelockd.service (the copy whose ExecStart points at the build
# tree, since verify checks that the binary exists). Fails on any diagnostic about the unit
# itself; skipped (exit 77 is reported as a failure by ctest, so we pass with a note) when
# systemd-analyze is not installed.
set -euo pipefail
unit="$1"
if ! command -v systemd-analyze >/dev/null; then
  echo "systemd-analyze not installed; skipping" >&2
  exit 0
fi
out=$(systemd-analyze verify "$unit" 2>&1 || true)
# Diagnostics about other units of the host (dependencies not present in a container) are not
# ours; only lines naming this unit count.
ours=$(printf '%s\n' "$out" | grep -F "$(basename "$unit")" || true)
if [ -n "$ours" ]; then
  printf 'systemd-analyze verify %s:\n%s\n' "$unit" "$ours" >&2
  exit 1
fi
echo "systemd-analyze verify: $unit clean"
