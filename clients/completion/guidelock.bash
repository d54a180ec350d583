# bash completion for guidelockctl, guidelockd, guidelock-sim, guidelock-bridge-emu,
# guidelock-console and guidelock-pki (installed under each name in
# share/bash-completion/completions). It asks the program itself: the subcommands and options
# from its --help, the choices of an option from the {a,b,c} its help shows, and the parameters
# of `guidelockctl set` from `guidelockctl set --keys`, so that it never falls behind the
# program.
_guidelock_cli11() {
  local cur=${COMP_WORDS[COMP_CWORD]} prev=${COMP_WORDS[COMP_CWORD-1]} prog=${COMP_WORDS[0]}
  local subs sub="" i help
  subs=$("$prog" --help 2>/dev/null | sed -n '/^Subcommands:/,$p' | awk 'NR > 1 && /^  [a-z]/ { print $1 }' | tr '\n' ' ')
  for ((i = 1; i < COMP_CWORD; i++)); do
    if [[ " $subs " == *" ${COMP_WORDS[i]} "* ]]; then
      sub=${COMP_WORDS[i]}
      break
    fi
  done
  if [ -n "$sub" ]; then help=$("$prog" "$sub" --help 2>/dev/null); else help=$("$prog" --help 2>/dev/null); fi
  # The value of an option whose help lists its choices: "--strategy TEXT:{model,guided2,...}".
  if [[ "$prev" == --* ]]; then
    local choices
    choices=$(printf '%s\n' "$help" | grep -- "^ *$prev " | sed -n 's/.*:{\([^}]*\)}.*/\1/p' | tr ',' ' ')
    if [ -n "$choices" ]; then
      mapfile -t COMPREPLY < <(compgen -W "$choices" -- "$cur")
      return
    fi
    if printf '%s\n' "$help" | grep -q -- "^ *$prev [A-Z]"; then  # it takes a value: a file?
      mapfile -t COMPREPLY < <(compgen -f -- "$cur")
      return
    fi
  fi
  # guidelockctl set KEY=VALUE...: the parameters' names, with the '=' (no space after).
  if [ "$sub" = set ] && [[ "$cur" != -* && "$cur" != *=* ]]; then
    mapfile -t COMPREPLY < <(compgen -W "$("$prog" set --keys 2>/dev/null | sed 's/$/=/')" -- "$cur")
    compopt -o nospace 2>/dev/null || true
    return
  fi
  if [[ "$cur" == -* ]]; then
    mapfile -t COMPREPLY < <(compgen -W "$(printf '%s\n' "$help" | grep -o -- '--[a-z][a-z0-9-]*' | sort -u)" -- "$cur")
  elif [ -z "$sub" ] && [ -n "$subs" ]; then
    mapfile -t COMPREPLY < <(compgen -W "$subs" -- "$cur")
  else
    mapfile -t COMPREPLY < <(compgen -f -- "$cur")
  fi
}
complete -F _guidelock_cli11 guidelockctl guidelockd guidelock-sim guidelock-bridge-emu guidelock-console \
  guidelock-pki
