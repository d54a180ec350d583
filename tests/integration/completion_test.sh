#!/usr/bin/env bash
# The bash completion (clients/completion/guidelock.bash) against the programs as built: it
# offers their subcommands, their options and an option's choices, from their own --help.
set -euo pipefail
build="$1" src="$2"
source "$src/clients/completion/guidelock.bash"
fail() { echo "completion_test: $*" >&2; exit 1; }
complete_words() {  # complete_words WORD...: COMPREPLY for the last word
  COMP_WORDS=("$@")
  COMP_CWORD=$(( $# - 1 ))
  COMPREPLY=()
  _guidelock_cli11
  printf '%s\n' "${COMPREPLY[@]}"
}
ctl="$build/clients/guidelockctl"
sim="$build/tools/guidelock-sim/guidelock-sim"
[ "$(complete_words "$ctl" ar)" = "arm" ] || fail "guidelockctl ar: $(complete_words "$ctl" ar)"
[ "$(complete_words "$ctl" --cavity x te)" = "telemetry" ] || fail "after --cavity x: $(complete_words "$ctl" --cavity x te)"
grep -qx -- --strategy <<<"$(complete_words "$ctl" arm --st)" || fail "arm --st: $(complete_words "$ctl" arm --st)"
[ "$(complete_words "$ctl" arm --strategy guided | sort | tr '\n' ' ')" = "guided1 guided2 " ] ||
  fail "arm --strategy guided: $(complete_words "$ctl" arm --strategy guided)"
[ "$(complete_words "$ctl" arm --mode d)" = "decel" ] || fail "arm --mode d"
# Every subcommand the program lists is offered.
offered=$(complete_words "$ctl" "")  # (not piped into grep -q: pipefail and SIGPIPE)
for s in $("$ctl" --help | sed -n '/^Subcommands:/,$p' | awk 'NR > 1 && /^  [a-z]/ { print $1 }'); do
  grep -qx "$s" <<<"$offered" || fail "guidelockctl: $s not offered"
done
[ "$(complete_words "$sim" velocity-s)" = "velocity-sweep" ] || fail "guidelock-sim velocity-s"
grep -qx -- --strategy <<<"$(complete_words "$sim" lock --str)" || fail "guidelock-sim lock --str"
echo "completion_test: ok"
