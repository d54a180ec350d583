#!/usr/bin/env bash
# guidelockd and guidelockctl on two test hosts: two network namespaces the test creates, joined
# by a veth pair (host A 10.231.0.1, host B 10.231.0.2, nothing else in either namespace but its
# own lo), each side's Cyclone DDS configuration (config/cyclonedds-network.xml) pinned to its
# veth with the other side as its only peer and no multicast. Everything is removed afterwards,
# on failure too. Exit 77 (ctest: skipped) when namespaces cannot be created.
#
#   netns_test.sh plain|secure GUIDELOCKD GUIDELOCKCTL SOURCE_DIR
#
# plain:  the daemon on A; an operator on B arms it and sees the lock (a LockEvent "locked" and
#         a Status with locks >= 1). A capture on B's veth does contain a command's marker
#         string in plain text (the control that makes the secure case's check meaningful).
# secure: DDS Security with a PKI made by tools/guidelock-pki: the operator's commands work;
#         the observer's Command writer is refused by security (exit 7) while its Status and
#         telemetry subscriptions work; a participant without certificates discovers nothing
#         (exit 5); the capture holds the command traffic (packets counted) but no plaintext of
#         the marker, which the daemon's answer also echoes.
# Both: every captured packet is between 10.231.0.1 and 10.231.0.2.
#
# Opt-in (GUIDELOCK_NETNS_TESTS=1): its participants use the network configuration, not the
# loopback-only one that every participant of make test uses, so by default it skips (77).
set -euo pipefail

if [ "${GUIDELOCK_NETNS_TESTS:-0}" != 1 ]; then
  echo "SKIPPED: DDS off loopback (veth between two namespaces); run with GUIDELOCK_NETNS_TESTS=1"
  exit 77
fi

mode="${1:?usage: netns_test.sh plain|secure GUIDELOCKD GUIDELOCKCTL SOURCE_DIR}"
guidelockd="${2:?}"
guidelockctl="${3:?}"
src="${4:?}"
case "$mode" in plain | secure) ;; *)
  echo "netns_test.sh: mode '$mode' is not valid; valid: plain, secure" >&2
  exit 2
  ;;
esac

readonly addr_a=10.231.0.1 addr_b=10.231.0.2 dev=veth-gl
readonly ns_a="gl-a-$$" ns_b="gl-b-$$"
readonly cavity="nt$$"
readonly net_xml="file://$src/config/cyclonedds-network.xml"
work=$(mktemp -d /tmp/gl-netns-XXXXXX)
created=()

for tool in ip tcpdump; do
  command -v "$tool" >/dev/null || {
    echo "SKIPPED: $tool is not installed (scripts/install-deps installs it)"
    exit 77
  }
done

cleanup() {
  local rc=$?
  set +e
  for ns in "${created[@]}"; do
    pids=$(ip netns pids "$ns" 2>/dev/null)
    # shellcheck disable=SC2086 # one word per process id
    [ -n "$pids" ] && kill -TERM $pids 2>/dev/null
  done
  for _ in $(seq 50); do
    alive=""
    for ns in "${created[@]}"; do alive+=$(ip netns pids "$ns" 2>/dev/null); done
    [ -z "$alive" ] && break
    sleep 0.1
  done
  for ns in "${created[@]}"; do
    pids=$(ip netns pids "$ns" 2>/dev/null)
    # shellcheck disable=SC2086 # one word per process id
    [ -n "$pids" ] && kill -KILL $pids 2>/dev/null
    ip netns del "$ns" 2>/dev/null
  done
  if [ $rc -ne 0 ] && [ $rc -ne 77 ] && [ -f "$work/daemon.log" ]; then
    echo "--- daemon log (host A) ---"
    tail -n 40 "$work/daemon.log"
  fi
  rm -rf "$work"
  exit $rc
}
trap cleanup EXIT
trap 'exit 1' INT TERM

fail() {
  echo "FAIL ($mode): $*"
  exit 1
}

# --- the two hosts ----------------------------------------------------------------------------
if ! err=$(ip netns add "$ns_a" 2>&1); then
  echo "SKIPPED: cannot create network namespaces here (ip netns add: $err); needs root or" \
    "CAP_SYS_ADMIN and a kernel with network namespaces"
  exit 77
fi
created+=("$ns_a")
ip netns add "$ns_b"
created+=("$ns_b")
# Created directly inside the namespaces: the pair never exists on the machine's own network.
ip link add "$dev" netns "$ns_a" type veth peer name "$dev" netns "$ns_b"
ip -n "$ns_a" addr add "$addr_a/24" dev "$dev"
ip -n "$ns_b" addr add "$addr_b/24" dev "$dev"
for ns in "$ns_a" "$ns_b"; do
  ip -n "$ns" link set lo up
  ip -n "$ns" link set "$dev" up
done

# A program on host A / host B: the network configuration pinned to the veth, the other host as
# the only peer (and nothing inherited that would change it).
on_a() {
  ip netns exec "$ns_a" env -u GUIDELOCK_SECURE_DIR CYCLONEDDS_URI="$net_xml" \
    GUIDELOCK_DDS_INTERFACE="$dev" GUIDELOCK_DDS_PEER="$addr_b" "$@"
}
on_b() {
  ip netns exec "$ns_b" env -u GUIDELOCK_SECURE_DIR CYCLONEDDS_URI="$net_xml" \
    GUIDELOCK_DDS_INTERFACE="$dev" GUIDELOCK_DDS_PEER="$addr_a" "$@"
}
ctl() { # ctl [--secure DIR] ARGS...: guidelockctl on host B; sets $out, $err and $code
  set +e
  on_b "$guidelockctl" --cavity "$cavity" "$@" >"$work/ctl.out" 2>"$work/ctl.err"
  code=$?
  set -e
  out=$(cat "$work/ctl.out")
  err=$(cat "$work/ctl.err")
}
expect() { # expect CODE WHAT
  [ "$code" -eq "$1" ] || fail "$2: guidelockctl exit $code, expected $1; stdout: $out; stderr: $err"
  echo "ok: $2 (exit $code)"
}

# The network configuration never lets Cyclone choose: without GUIDELOCK_DDS_INTERFACE (or
# GUIDELOCK_DDS_PEER) no participant is created, and the error names the variable. Checked inside
# host B, so even a participant that did start could reach nothing outside the namespace.
for var in GUIDELOCK_DDS_INTERFACE GUIDELOCK_DDS_PEER; do
  set +e
  ip netns exec "$ns_b" env -u GUIDELOCK_SECURE_DIR CYCLONEDDS_URI="$net_xml" \
    GUIDELOCK_DDS_INTERFACE="$dev" GUIDELOCK_DDS_PEER="$addr_a" env -u "$var" \
    "$guidelockctl" --cavity "$cavity" --timeout 1 status >"$work/unset.out" 2>"$work/unset.err"
  code=$?
  set -e
  [ "$code" -eq 6 ] && grep -q "$var" "$work/unset.err" ||
    fail "with $var unset guidelockctl exited $code (expected 6, DDS error naming it): $(cat "$work/unset.err")"
  echo "ok: $var unset: no participant, the error names it"
done

# --- the daemon on host A ---------------------------------------------------------------------
pki="$work/pki"
{
  echo "[daemon]"
  echo "cavity = \"$cavity\""
  echo "[loop]"
  echo "# a loaded test machine may stall the loop; do not let that fault this test"
  echo "missed_block_limit = 1000000000"
  if [ "$mode" = secure ]; then
    echo "[dds]"
    echo "security = true"
    echo "secure_dir = \"$pki/daemon\""
  fi
} >"$work/daemon.toml"
sec=()
if [ "$mode" = secure ]; then
  "$src/tools/guidelock-pki/guidelock-pki" --out "$pki" --cavities "$cavity" >/dev/null
  sec=(--secure "$pki/operator")
fi
on_a "$guidelockd" --config "$work/daemon.toml" >"$work/daemon.log" 2>&1 &
daemon_pid=$!

# The capture on host B's veth: every packet of the test from here on.
pcap="$work/veth.pcap"
ip netns exec "$ns_b" tcpdump -i "$dev" -n -U -w "$pcap" udp 2>"$work/tcpdump.err" &
tcpdump_pid=$!
for _ in $(seq 100); do
  grep -q "listening on" "$work/tcpdump.err" 2>/dev/null && break
  sleep 0.05
done
grep -q "listening on" "$work/tcpdump.err" || fail "tcpdump did not start: $(cat "$work/tcpdump.err")"

ctl "${sec[@]}" --timeout 20 status --json
expect 0 "operator on B sees the daemon on A"
kill -0 "$daemon_pid" 2>/dev/null || fail "the daemon exited"

marker="GLMARK$(od -An -N5 -tx1 /dev/urandom | tr -d ' \n')"
ctl "${sec[@]}" set "$marker=1"
expect 3 "a set with the marker reaches the daemon and is rejected with the reason"
[[ "$err" == *"$marker"* ]] || fail "the rejection does not name the marker key: $err"

if [ "$mode" = plain ]; then
  ctl arm --strategy guided2 --ratio 0.1
  expect 0 "operator on B arms the daemon on A"
  on_b "$guidelockctl" --cavity "$cavity" events --follow --json >"$work/events.out" 2>&1 &
  follow_pid=$!
  locked=0
  for _ in $(seq 450); do # 90 s of the real-time simulation at most
    if grep -q '"outcome":"locked"' "$work/events.out"; then
      locked=1
      break
    fi
    sleep 0.2
  done
  kill "$follow_pid" 2>/dev/null || true
  [ $locked -eq 1 ] || fail "no locked attempt seen on B within 90 s: $(tail -5 "$work/events.out")"
  echo "ok: B sees the lock in the LockEvents"
  ctl status --json
  expect 0 "status after the lock"
  [[ "$out" =~ \"locks\":([0-9]+) ]] && [ "${BASH_REMATCH[1]}" -ge 1 ] ||
    fail "status does not count the lock: $out"
else
  ctl "${sec[@]}" arm --strategy guided2 --ratio 0.1
  expect 0 "operator's arm is executed"
  ctl "${sec[@]}" status --json
  expect 0 "operator's status"
  [[ "$out" == *'"armed":true'* ]] || fail "the daemon is not armed after the operator's arm: $out"

  ctl --secure "$pki/observer" arm
  expect 7 "observer's Command writer is refused by DDS Security"
  [[ "$err" == *"Not Allowed By Security"* && "$err" == *guidelock_v5_Command* ]] ||
    fail "the refusal does not say what was refused: $err"
  ctl --secure "$pki/observer" telemetry --duration 1
  expect 0 "observer's telemetry subscription"
  [[ "$out" =~ ([0-9]+)\ batches ]] && [ "${BASH_REMATCH[1]}" -ge 10 ] ||
    fail "observer got too few telemetry batches: $out"
  ctl --secure "$pki/observer" status
  expect 0 "observer's status subscription"

  ctl --timeout 2 status
  expect 5 "a participant without certificates discovers no daemon"
  ctl --timeout 2 arm
  expect 5 "a participant without certificates cannot command"
fi

# --- the capture --------------------------------------------------------------------------------
sleep 0.3
kill -INT "$tcpdump_pid"
wait "$tcpdump_pid" 2>/dev/null || true
tcpdump -r "$pcap" -n -q 2>/dev/null >"$work/packets.txt"
packets=$(wc -l <"$work/packets.txt")
[ "$packets" -ge 20 ] || fail "the capture holds only $packets packets; it did not see the traffic"
# (UDP with ports, or the later fragments of a large datagram, "ip-proto-17", without them)
strays=$(grep -v -E "^[0-9:.]+ IP ($addr_a|$addr_b)(\.[0-9]+)? > ($addr_a|$addr_b)(\.[0-9]+)?: " \
  "$work/packets.txt" || true)
[ -z "$strays" ] || fail "packets other than between $addr_a and $addr_b: $(echo "$strays" | head -3)"
echo "ok: $packets packets captured, all between $addr_a and $addr_b"
hits=$(grep -c -a -F "$marker" "$pcap" || true)
if [ "$mode" = plain ]; then
  [ "$hits" -ge 1 ] || fail "without security the marker should be visible in the capture"
  echo "ok: without security the marker $marker is in the capture in plain text"
else
  [ "$hits" -eq 0 ] || fail "the marker $marker is in the capture in plain text ($hits packets)"
  echo "ok: the marker $marker is nowhere in the capture (Command and CommandAck encrypted)"
fi
kill -0 "$daemon_pid" 2>/dev/null || fail "the daemon died during the test"
echo "netns $mode: all checks passed"
