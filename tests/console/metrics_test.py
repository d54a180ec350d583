#!/usr/bin/python3
"""guidelock-console's /metrics, read by a Prometheus text-format parser (Debian's
python3-prometheus-client) and cross-checked with `guidelockctl status --json` read just before
and just after; `promtool check metrics` lints the names where Debian's prometheus is installed.

metrics_test.py GUIDELOCKD GUIDELOCKCTL CONSOLE
"""
import json
import os
import re
import shutil
import subprocess
import sys
import time
import urllib.error
import urllib.request

from prometheus_client.parser import text_string_to_metric_families

daemon_bin, ctl_bin, console_bin = sys.argv[1:4]
cavity = f"met{os.getpid() % 100000}"
failures = []


def check(ok, what):
    print(("ok: " if ok else "FAILED: ") + what, file=sys.stderr)
    if not ok:
        failures.append(what)


def status():
    r = subprocess.run([ctl_bin, "--cavity", cavity, "--timeout", "10", "status", "--json"],
                       capture_output=True, text=True)
    return json.loads(r.stdout) if r.returncode == 0 else None


def until(what, fn, timeout):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        v = fn()
        if v:
            return v
        time.sleep(0.1)
    check(False, f"{what} within {timeout} s")
    return None


procs = []
try:
    procs.append(subprocess.Popen([daemon_bin, "--cavity", cavity, "--seed", "5"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    until("guidelockd's Status", status, 30)
    con = subprocess.Popen([console_bin, "--cavity", cavity, "--listen", "127.0.0.1:0"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    procs.append(con)
    line = con.stdout.readline()
    m = re.search(r"serving (http://\S+)", line)
    if not m:
        raise SystemExit(f"FAILED: the console printed no URL: {line!r} {con.stderr.read()}")
    url = m.group(1)
    subprocess.run([ctl_bin, "--cavity", cavity, "--timeout", "10", "arm"], check=True,
                   capture_output=True)
    until("a lock", lambda: (status() or {}).get("locked"), 60)

    content_types = set()

    def metrics_text():
        with urllib.request.urlopen(url + "metrics", timeout=10) as r:
            content_types.add(r.headers["Content-Type"])
            return r.read().decode()

    # The console's picture lags the daemon by at most a status period: read until it agrees
    # with the statuses read around it.
    for attempt in range(20):
        before = status()
        time.sleep(0.5)
        text = metrics_text()
        after = status()
        if before and after and before["attempts"] == after["attempts"] and \
                before["state"] == after["state"]:
            break
    if not (before and after):
        raise SystemExit("FAILED: status --json did not answer")
    check(content_types == {"text/plain; version=0.0.4; charset=utf-8"},
          f"the exposition's content type ({content_types})")
    families = {f.name: f for f in text_string_to_metric_families(text)}
    check(len(families) > 20, f"{len(families)} metric families parsed")

    def value(name, **labels):
        f = families.get(name) or families.get(name.removesuffix("_total"))
        if f is None:
            return None
        for s in f.samples:
            if s.name == name and all(s.labels.get(k) == v for k, v in labels.items()):
                return s.value
        return None

    # prometheus_client strips _total from counter family names; its samples keep it.
    def counter(name, **labels):
        return value(name + "_total", **labels)

    c = {"cavity": cavity}
    check(value("guidelock_up", **c) == 1, "guidelock_up is 1")
    check(value("guidelock_state", cavity=cavity, state=after["state"]) == 1,
          f"guidelock_state{{state=\"{after['state']}\"}} is 1")
    states_on = [s.labels["state"] for s in families["guidelock_state"].samples if s.value == 1]
    check(states_on == [after["state"]], f"exactly one state is 1 ({states_on})")
    check(value("guidelock_locked", **c) == (1 if after["locked"] else 0), "guidelock_locked")
    for key, name in [("attempts", "guidelock_attempts"), ("locks", "guidelock_locks"),
                      ("lock_losses", "guidelock_lock_losses"), ("faults", "guidelock_faults")]:
        v = counter(name, **c)
        check(v is not None and before[key] <= v <= after[key],
              f"{name}_total {v} within [{before[key]}, {after[key]}] of status --json")
        check(families[name].type == "counter", f"{name} is a counter")
    for key, name in [("overruns", "guidelock_loop_overruns"),
                      ("missed_blocks", "guidelock_loop_missed_blocks"),
                      ("telemetry_dropped", "guidelock_telemetry_dropped"),
                      ("cycles", "guidelock_loop_cycles")]:
        v = counter(name, **c)
        check(v is not None and before["loop"][key] <= v <= after["loop"][key],
              f"{name}_total {v} within [{before['loop'][key]}, {after['loop'][key]}]")
    for reason, n in after["aborts"].items():
        v = counter("guidelock_aborts", cavity=cavity, reason=reason)
        check(v is not None and before["aborts"].get(reason, 0) <= v <= n,
              f"guidelock_aborts_total{{reason=\"{reason}\"}} {v}")
    p99 = value("guidelock_loop_wake_latency_p99_seconds", **c)
    check(p99 is not None and p99 > 0 and p99 < 1, f"wake latency p99 {p99} s, in seconds")
    check(value("guidelock_backend_ok", **c) == (1 if after["backend"]["ok"] else 0),
          "guidelock_backend_ok")
    info = [s for s in families["guidelock_daemon_info"].samples]
    check(len(info) == 1 and info[0].labels["version"] == after["version"],
          f"guidelock_daemon_info carries the version ({info[0].labels if info else None})")
    for f in families.values():
        check(re.fullmatch(r"guidelock_[a-z0-9_]+", f.name) is not None, f"name {f.name}")
    promtool = shutil.which("promtool")
    if promtool:
        r = subprocess.run([promtool, "check", "metrics"], input=text, capture_output=True,
                           text=True)
        check(r.returncode == 0, f"promtool check metrics: {r.stdout}{r.stderr}".strip())
    else:
        print("note: promtool not installed (Debian's prometheus): its lint was not run",
              file=sys.stderr)

    # Requests addressed to another name (DNS rebinding) and sockets opened by another site's
    # page are refused.
    host_port = url.split("/")[2]
    req = urllib.request.Request(url + "api/state", headers={"Host": "evil.example:" + host_port.split(":")[1]})
    try:
        urllib.request.urlopen(req, timeout=10)
        code = 200
    except urllib.error.HTTPError as e:
        code = e.code
    check(code == 403, f"a request with another Host is refused ({code})")
    import socket
    with socket.create_connection(tuple([host_port.split(":")[0], int(host_port.split(":")[1])]), 10) as sock:
        sock.sendall((f"GET /ws HTTP/1.1\r\nHost: {host_port}\r\nUpgrade: websocket\r\n"
                      "Connection: Upgrade\r\nSec-WebSocket-Version: 13\r\n"
                      "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                      "Origin: http://evil.example\r\n\r\n").encode())
        first = sock.recv(200).decode(errors="replace").split("\r\n")[0]
    check(first.startswith("HTTP/1.1 403"), f"a WebSocket from another origin is refused ({first})")

    # A daemon that is killed: guidelock_up goes to 0.
    procs[0].kill()
    until("guidelock_up 0 after the daemon was killed",
          lambda: "guidelock_up{cavity=\"%s\"} 0" % cavity in metrics_text(), 5)
finally:
    for p in procs:
        if p.poll() is None:
            p.terminate()
            p.wait(10)

print("all passed" if not failures else f"{len(failures)} failed", file=sys.stderr)
sys.exit(1 if failures else 0)
