#!/usr/bin/env bash
# guidelockd on the dsk backend against guidelock-bridge-emu over a pty, end to end, through
# the same DDS interface an operator uses (guidelockctl on the loopback Cyclone configuration).
#
#   dsk_bridge_test.sh BUILD_DIR SCENARIO
#     lock           arm guided2; the lock is acquired
#     stall          the link freezes for 0.6 s
#     disconnect     the pty goes away for 1 s (a new one appears under the same link)
#     corrupt        bit flips at 2e-3 per byte for 1 s
#     drop           bytes dropped at 1e-3 per byte for 1 s
#     wrong-version  the bridge speaks protocol version 2 for 1 s
# Every fault scenario checks: no fault before the fault; the fault is reported within 1 s
# (state fault, the output forced to zero: safe_state, and the counter that names it); after
# the fault ends the link is up again (reconnected if it had to), `reset` clears the fault and
# blocks flow at the device's rate; the daemon exits 0 on SIGTERM (it did not crash). A
# re-armed guided2 attempt is tried and its outcome printed, not asserted: a fresh stall of
# this machine's pty path can refuse it. (No telemetry flows while in fault, so the zero
# output is the daemon's safe_state, not read from samples.)
set -euo pipefail

build="$1"
scenario="$2"
emu="$build/tools/guidelock-bridge-emu/guidelock-bridge-emu"
daemon="$build/daemon/guidelockd"
ctl="$build/clients/guidelockctl"
: "${CYCLONEDDS_URI:?CYCLONEDDS_URI must name the loopback configuration}"

work=$(mktemp -d /tmp/gl-dsk-test.XXXXXX)
cavity="dsk-$(echo "$scenario" | tr -cd 'a-z')-$$"
emu_pid=""
daemon_pid=""
watch_pid=""
events_pid=""
cleanup() {
  [ -n "$watch_pid" ] && kill "$watch_pid" 2>/dev/null || true
  [ -n "$events_pid" ] && kill "$events_pid" 2>/dev/null || true
  [ -n "$daemon_pid" ] && kill "$daemon_pid" 2>/dev/null || true
  [ -n "$emu_pid" ] && kill "$emu_pid" 2>/dev/null || true
  wait 2>/dev/null || true
  [ -n "${KEEP:-}" ] && echo "kept $work" >&2 || rm -rf "$work"
}
trap cleanup EXIT

fail() {
  echo "FAIL [$scenario]: $*" >&2
  echo "status: $(status | jq -c '{state, fault, attempts, locks, backend}' 2>&1)" >&2
  echo "--- guidelockd log (last 40 lines) ---" >&2
  tail -n 40 "$work/daemon.log" >&2 || true
  echo "--- emulator log ---" >&2
  cat "$work/emu.err" >&2 || true
  exit 1
}

# One long-lived status watcher (a DDS participant per poll would load the machine more than
# the system under test); status() is its newest complete sample.
status() {
  tac "$work/status.jsonl" 2>/dev/null | grep -v '"event"' | head -n 3 | while IFS= read -r l; do
    if jq -e . >/dev/null 2>&1 <<<"$l"; then
      echo "$l"
      break
    fi
  done || true  # the early break makes tac and grep die of SIGPIPE, which pipefail reports
}
field() { status | jq -r "$1"; }

# Waits up to $1 seconds for the jq expression $2 on the status to be true.
wait_for() {
  local limit=$1 expr=$2 t0
  t0=$(date +%s.%N)
  while :; do
    if [ "$(status 2>/dev/null | jq -r "$expr" 2>/dev/null)" = "true" ]; then return 0; fi
    if awk -v t0="$t0" -v now="$(date +%s.%N)" -v l="$limit" 'BEGIN { exit !(now - t0 > l) }'; then
      return 1
    fi
    sleep 0.1
  done
}

# --- the fault this scenario injects (seconds from the stream's start) ---------------------
fault_at=3
case "$scenario" in
  lock) fault=() ;;
  stall) fault=(--stall "$fault_at+0.6") ;;
  disconnect) fault=(--disconnect "$fault_at+1") ;;
  corrupt) fault=(--corrupt "2e-3@$fault_at+1") ;;
  drop) fault=(--drop "1e-3@$fault_at+1") ;;
  wrong-version) fault=(--wrong-version "$fault_at+1") ;;
  *) echo "unknown scenario $scenario" >&2; exit 2 ;;
esac

# --- configuration: the emulated cavity's calibration, the dsk backend on the link ---------
"$emu" --print-lock-config >"$work/lock.toml"
cat >"$work/guidelock.toml" <<EOF
[daemon]
cavity = "$cavity"
backend = "dsk"
[dsk]
device = "$work/bridge"
dac_lead_samples = 40
# The pty path of this shared test machine stalls for several ms under load (the kernel
# worker that moves pty bytes runs at normal priority): 50 ms without DAC blocks before the
# bridge reports the host gone.
dac_timeout_s = 0.05
read_timeout_s = 0.1
[servo]
# Output latency 20 + 40 + 1 samples (305 us): the servo's margins allow 200 Hz.
ugf_hz = 200
boost_corner_hz = 10
EOF
grep -v '^#' "$work/lock.toml" >>"$work/guidelock.toml"

prio=()
[ "$(id -u)" -eq 0 ] && prio=(--rt-priority 70)
# GUIDELOCK_EMU_ARGS: extra emulator options for experiments (e.g. --no-hold); empty in ctest.
read -r -a extra <<<"${GUIDELOCK_EMU_ARGS:-}"
"$emu" --link "$work/bridge" "${prio[@]}" "${fault[@]}" "${extra[@]}" >"$work/emu.out" 2>"$work/emu.err" &
emu_pid=$!
for _ in $(seq 50); do [ -e "$work/bridge" ] && break; sleep 0.05; done
[ -e "$work/bridge" ] || fail "the emulator did not create $work/bridge"

"$daemon" --config "$work/guidelock.toml" >"$work/daemon.log" 2>&1 &
daemon_pid=$!
"$ctl" --cavity "$cavity" --timeout 20 status --watch --every --json >"$work/status.jsonl" 2>"$work/watch.err" &
watch_pid=$!
wait_for 15 '.backend.name == "dsk" and .backend.link_up' || fail "no status from guidelockd on dsk"

counter() { field ".backend.counters.$1"; }

# The README's recipe: the [lock] section --print-lock-config wrote is what the daemon runs
# with, the model strategy's velocity and rise curves and the suspension included.
params=$("$ctl" --cavity "$cavity" --timeout 10 params --json)
for key in curve1_c0 curve2_t_hi rise_speed_c0 rise_u_hi pendulum_hz pendulum_q velocity_error; do
  [ "$(jq -r ".parameters.$key.source" <<<"$params")" = file ] ||
    fail "$key does not come from the printed lock config: $(jq -c ".parameters.$key" <<<"$params")"
done

# The device paces this loop: there is no wake-up latency to measure, and Status says so rather
# than "p99 0.0 us"; the health line counts the bridge's own errors beside the link's.
[ "$(field '.loop.wake_latency_p99_us')" = null ] ||
  fail "an unmeasured wake latency is not null: $(status | jq -c .loop)"
line=$("$ctl" --cavity "$cavity" --timeout 10 status)
[[ "$line" == *"loop wake latency not measured (paced by the device)"* && "$line" != *"p99 0.0 us"* ]] ||
  fail "the status line reads an unmeasured latency as a figure: $line"
[[ "$(field '.backend.health')" == *"read/write errors, "*" device errors"* ]] ||
  fail "the health line does not count the device's errors: $(field '.backend.health')"

if [ "$scenario" = lock ]; then
  # Every attempt record, as it is published (a history read at the end could miss the one
  # that locked: the daemon re-arms after a loss, and later attempts follow it).
  "$ctl" --cavity "$cavity" --timeout 20 events --follow --json >"$work/events.jsonl" 2>"$work/events.err" &
  events_pid=$!
  # What this test asserts is the acquisition: a guided2 attempt ends locked (Status.locks counts
  # them, and never goes down). Whether the lock then holds is reported, not asserted: this
  # machine's pty path delays DAC blocks by up to a few ms now and then (the bridge reports
  # them late, and holds the servo's last value over them: DAC_HOLD, at most 5 ms), and a
  # longer gap can still cost a lock that the servo holds on a steady link (the sim-backend
  # tests assert that).
  # A stall that loses data is a fault (rightly); such a fault is not what this test is about:
  # it is reported, reset and re-armed, at most twice.
  for try in 1 2 3; do
    "$ctl" --cavity "$cavity" arm --strategy guided2 >/dev/null || fail "arm refused"
    if wait_for 20 '.locks >= 1 or .state == "fault"' && status | jq -e '.locks >= 1' >/dev/null; then break; fi
    [ "$(field .state)" = fault ] || fail "guided2 did not lock within 20 s: $(status | jq -c '{state,fault,attempts,aborts}')"
    [ "$try" -lt 3 ] || fail "three link faults without injection: $(status | jq -c .backend)"
    echo "[$scenario] a link fault without injection (try $try): $(status | jq -c .backend.counters); reset" >&2
    "$ctl" --cavity "$cavity" reset >/dev/null || fail "reset refused"
    wait_for 3 '.state != "fault"' || fail "still in fault after reset"
  done
  # (jq -s and any(): with -e over several inputs, jq 1.6 reports only on the last one.)
  record='.outcome == "locked" and .strategy == "guided2"'
  has_record() { jq -s -e "any(.[]; $record)" "$work/events.jsonl" >/dev/null 2>&1; }
  for _ in $(seq 50); do has_record && break; sleep 0.1; done
  has_record ||
    fail "Status counts a lock but no locked guided2 attempt record arrived within 5 s: $(cat "$work/events.err")"
  sleep 1
  echo "[$scenario] locked by attempt $(jq -s -c "map(select($record)) | first | .attempt" "$work/events.jsonl");" \
    "1 s later: $(status | jq -c '{state,attempts,locks,lock_losses,late_dac:.backend.counters.bridge_late_dac}')"
else
  # Before the fault: running, no fault. The status is read first, the emulator's announcement
  # after: a fault with no announcement yet is one before any injection. On a busy machine the
  # start-up can take until the injection itself (at 3 s of the stream): then the state cannot
  # be told apart from the injected fault, and the check is said to be skipped.
  sleep 1
  before=$(status)
  if grep -q "^fault .* on" "$work/emu.out"; then
    echo "[$scenario] the fault had started before the check (a slow start-up): not checked" >&2
  else
    [ "$(jq -r .state <<<"$before")" != fault ] ||
      fail "fault before any fault was injected: $(jq -c . <<<"$before")"
  fi
  # The emulator announces the fault window on stdout; the fault must be reported (state
  # fault, output forced to zero) within 1 s of it.
  for _ in $(seq 200); do grep -q "^fault .* on" "$work/emu.out" && break; sleep 0.05; done
  grep -q "^fault .* on" "$work/emu.out" || fail "the emulator never started the fault"
  wait_for 1 '.state == "fault" and .fault == "backend" and .safe_state' ||
    fail "the fault was not reported within 1 s: $(status | jq -c '{state,fault,backend}')"
  case "$scenario" in
    stall) c=$(counter timeouts) ; name=timeouts ;;
    disconnect) c=$(counter link_losses) ; name=link_losses ;;
    corrupt) c=$(counter crc_errors) ; name=crc_errors ;;
    drop) c=$(($(counter crc_errors) + $(counter sequence_gaps) + $(counter bad_headers))) ; name="crc_errors+sequence_gaps+bad_headers" ;;
    wrong-version) c=$(counter version_mismatches) ; name=version_mismatches ;;
  esac
  [ "$c" -ge 1 ] || fail "counter $name is $c after the fault: $(status | jq -c .backend)"
  # The log says why the device failed, not only that it did. A closed pty shows on whichever
  # side touches it first: the read (hang-up, end of file, EIO) or, on a busy machine, the
  # write of the next DAC block (EIO).
  case "$scenario" in
    disconnect) cause='backend error: device_error \((the device hung up|end of file|reading from the device failed|writing to the device failed)' ;;
    stall) cause='(no frame from the bridge for dsk.lost_after_s|DAC timed out|ADC blocks were lost|sequence gap)' ;;
    *) cause='' ;;
  esac
  if [ -n "$cause" ]; then
    for _ in $(seq 40); do grep -Eq "$cause" "$work/daemon.log" && break; sleep 0.05; done
    grep -Eq "$cause" "$work/daemon.log" || fail "the log does not name the cause ($cause)"
  fi
  # Recovery: the link comes back (reconnecting if it had to), reset clears the fault.
  sleep 2.5
  wait_for 10 '.backend.link_up' || fail "link not up again: $(status | jq -c .backend)"
  [ "$scenario" = disconnect ] && { [ "$(counter reconnects)" -ge 1 ] || fail "no reconnection counted"; }
  # One fault, however many blocks failed in it (Status.faults counts faults latched).
  faults=$(($(status | jq .faults) - $(jq .faults <<<"$before")))
  [ "$faults" -eq 1 ] || fail "Status.faults grew by $faults for one injected fault"
  "$ctl" --cavity "$cavity" reset >/dev/null || fail "reset refused after the fault ended"
  wait_for 3 '.state != "fault"' || fail "still in fault after reset"
  # Blocks flow again at the device's rate (10 000 per second at 20 samples per block).
  b0=$(status | jq '.backend.health | capture("(?<b>[0-9]+) blocks read").b | tonumber')
  sleep 1
  b1=$(status | jq '.backend.health | capture("(?<b>[0-9]+) blocks read").b | tonumber')
  [ $((b1 - b0)) -ge 5000 ] || fail "only $((b1 - b0)) blocks read in the second after recovery"
  # And the loop can lock again (reported; a fresh pty stall here is not this test's subject).
  relocked=no
  if "$ctl" --cavity "$cavity" arm --strategy guided2 >/dev/null; then
    wait_for 20 '.locked' && relocked=yes
  else
    relocked="no (arm refused: a new link fault)"
  fi
  echo "[$scenario] $name=$c; recovered (blocks flowing, reset accepted), locked again: $relocked;" \
    "counters $(status | jq -c '.backend.counters')"
fi

kill -TERM "$daemon_pid"
rc=0
wait "$daemon_pid" || rc=$?
daemon_pid=""
[ "$rc" -eq 0 ] || fail "guidelockd exited $rc on SIGTERM"
grep -q "output ramped to zero" "$work/daemon.log" || fail "no ramp to zero on stop"
echo "[$scenario] ok"
