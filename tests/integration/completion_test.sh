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
# `set` takes parameters, not files: their names with the '=' (from `guidelockctl set --keys`).
set_words=$(complete_words "$ctl" set rat)
grep -qx "ratio=" <<<"$set_words" || fail "guidelockctl set rat: $set_words"
grep -qx "a_act_m_s2=" <<<"$(complete_words "$ctl" --cavity x set ratio=0.1 a_act)" ||
  fail "guidelockctl set ratio=0.1 a_act: $(complete_words "$ctl" --cavity x set ratio=0.1 a_act)"
# guidelock-pki (a script, its own --help) gets its options too.
pki="$src/tools/guidelock-pki/guidelock-pki"
grep -qx -- --cavities <<<"$(complete_words "$pki" --cav)" || fail "guidelock-pki --cav"
grep -q "guidelock-pki" <<<"$(complete -p guidelock-pki 2>/dev/null)" ||
  fail "no completion registered for guidelock-pki"
echo "completion_test: ok"
