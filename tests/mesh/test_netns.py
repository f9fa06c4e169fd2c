"""Three hosts on one machine: network namespaces for the workstation, the robot and the reader
robot, joined by veth links to a bridge in the workstation's namespace. Each namespace runs the
services its launch profile (deploy/profiles/*.toml) lists, with the deploy/zenoh/*.json5
configurations: mutual TLS with each host's identity of a certificates folder made for the test,
the router's access control generated from the key table. Outsiders and restricted identities
try their luck before the fetch task runs across the three hosts. Needs root and iproute2; the
namespaces are removed whatever happens.

The network faults of a deployment on Wi-Fi, each during a whole fetch task across the three
hosts, on the world's realistic defaults (the product as a user runs it; the ideal world had
its own failure on this scene, a part tag left out of every scan): the reader host's link down
for 5 s, 10 % loss and 50 ± 20 ms delay on the robot's and the reader's links (``tc netem``;
skipped where the kernel has no netem), the router killed mid-task (its host's supervisor starts
it again), proximity stopped (SIGSTOP) for 10 s. The link down alone is in the ``full`` tier (``pytest -m
full``, with the other whole tasks); the whole matrix, and a run without a fault to compare with,
is marked ``faults``::

    pytest -m faults tests/mesh/test_netns.py

``RFC_FAULT_LOG=FILE`` appends one JSON line per run (outcome, robot and wall time, passes,
scans, what tag_sensing lost or recovered, restarts): ``tools/bench_faults.py`` runs the matrix
several times and prints the table of docs/mesh.md."""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import random
import shutil
import signal
import subprocess
import sys
import threading
import time

import pytest

from rfcompass.demo.watch import robot_costs

pytestmark = [pytest.mark.netns, pytest.mark.mesh, pytest.mark.slow]

ROOT = pathlib.Path(__file__).resolve().parents[2]
HOSTS = {"ws": ("workstation", 1), "rob": ("robot", 2), "rdr": ("reader", 3)}
# The planner gives up after as many scans as the demo's test allows.
PLANNER = ["--set", 'planner.fetch={"max_scans": 40}']


def sh(*cmd, check=True):
    return subprocess.run(cmd, capture_output=True, text=True, check=check, timeout=30)


LINKS: dict[str, str] = {}  # namespace -> its end of the veth link to the bridge


def ns_pids(ns: str) -> list[int]:
    p = sh("ip", "netns", "pids", ns, check=False)
    return [int(x) for x in p.stdout.split()]


@pytest.fixture
def hosts():
    if os.geteuid() != 0:
        pytest.skip("needs root to create network namespaces (ip netns)")
    if shutil.which("ip") is None:
        pytest.skip("needs iproute2 ('ip'); install it with apt-get install iproute2")
    tag = f"rfc{os.getpid() % 1000}{random.randrange(100):02d}"
    net = f"10.{random.randrange(100, 250)}.{random.randrange(1, 250)}"
    names = {h: f"{tag}{h}" for h in HOSTS}
    try:
        for ns in names.values():
            sh("ip", "netns", "add", ns)
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        ws = names["ws"]
        sh("ip", "-n", ws, "link", "add", "br0", "type", "bridge")
        sh("ip", "-n", ws, "addr", "add", f"{net}.1/24", "dev", "br0")
        sh("ip", "-n", ws, "link", "set", "br0", "up")
        for h in ("rob", "rdr"):
            # one veth per host: one end in the host's namespace, the other on the bridge
            a, b = f"{tag}{h}a", f"{tag}{h}b"
            sh("ip", "link", "add", a, "type", "veth", "peer", "name", b)
            sh("ip", "link", "set", a, "netns", names[h])
            sh("ip", "link", "set", b, "netns", ws)
            sh("ip", "-n", ws, "link", "set", b, "master", "br0")
            sh("ip", "-n", ws, "link", "set", b, "up")
            sh("ip", "-n", names[h], "addr", "add", f"{net}.{HOSTS[h][1]}/24", "dev", a)
            sh("ip", "-n", names[h], "link", "set", a, "up")
            LINKS[names[h]] = a
        yield {h: (names[h], f"{net}.{HOSTS[h][1]}") for h in HOSTS}
    finally:
        for ns in names.values():
            for pid in ns_pids(ns):  # only processes this test started live in its namespaces
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
            sh("ip", "netns", "del", ns, check=False)
        left = sh("ip", "netns", "list", check=False).stdout
        assert not any(ns in left for ns in names.values()), f"namespaces left behind: {left}"


PROBE = pathlib.Path(__file__).with_name("netns_probe.py")


def probe(ns: str, *args: str) -> dict:
    p = subprocess.run(["ip", "netns", "exec", ns, sys.executable, str(PROBE), *args], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


CLI = [sys.executable, "-m", "rfcompass.cli"]


LOSSY = ("--loss", "0.1", "--delay", "0.05", "--jitter", "0.02")  # netem's loss 10% delay 50ms 20ms


@contextlib.contextmanager
def deployment(hosts, tmp_path, extra=(), lossy=False):
    """Certificates and the access control for the three hosts, and each host's launcher; yields
    ``(router endpoint, certs folder, launchers)``. The launchers are stopped whatever happens.

    ``lossy``: the robot's and the reader's hosts reach the router through ``tools/lossy_link.py``
    in the workstation's namespace (``quic`` to the relay, which drops 10 % of the datagrams each
    way and delays the rest 50 ± 20 ms; the router listens on ``quic`` beside ``tls``)."""
    ws_ip = hosts["ws"][1]
    router = f"tls/{ws_ip}:7447"
    remote = f"quic/{ws_ip}:7449" if lossy else router  # where the robot and the reader connect
    certs, acl = tmp_path / "certs", tmp_path / "acl.json"
    subprocess.run([*CLI, "certs", "init", "--out", str(certs), "--hosts", "workstation,robot,reader",
                    "--operators", "operator", "--monitors", "monitor", "--san", f"workstation={ws_ip}"],
                   check=True, capture_output=True, timeout=60)
    subprocess.run([*CLI, "acl", "--certs", str(certs), "-o", str(acl)], check=True, capture_output=True, timeout=60)
    launchers, logs = {}, {}
    try:
        if lossy:
            logs["relay"] = open(tmp_path / "relay.log", "w")  # noqa: SIM115 - closed in finally
            launchers["relay"] = subprocess.Popen(
                ["ip", "netns", "exec", hosts["ws"][0], sys.executable, str(ROOT / "tools" / "lossy_link.py"),
                 "--listen", f"{ws_ip}:7449", "--to", f"{ws_ip}:7448", *LOSSY, "--seconds", "1500"],
                stdout=logs["relay"], stderr=subprocess.STDOUT, start_new_session=True)
        for h, (ns, _ip) in hosts.items():
            profile = ROOT / "deploy" / "profiles" / f"{HOSTS[h][0]}.toml"
            cmd = ["ip", "netns", "exec", ns, sys.executable, str(ROOT / "deploy" / "launch.py"), str(profile),
                   "--connect", router if h == "ws" else remote, "--certs", str(certs), "--set", f"router.acl={acl}",
                   *PLANNER, "--set", "planner.scan_timeout=90", *extra]
            if h == "ws":
                cmd += ["--router-listen", router] + (["--router-listen", f"quic/{ws_ip}:7448"] if lossy else [])
            logs[h] = open(tmp_path / f"{h}.log", "w")  # noqa: SIM115 - closed in finally
            launchers[h] = subprocess.Popen(cmd, stdout=logs[h], stderr=subprocess.STDOUT, start_new_session=True)
        yield router, certs, launchers
    finally:
        for p in launchers.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in launchers.values():
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for f in logs.values():
            f.close()


def fetch_cmd(ws_ns: str, router: str, certs) -> list[str]:
    return ["ip", "netns", "exec", ws_ns, sys.executable, str(ROOT / "deploy" / "fetch.py"), "table_leg_3",
            "--connect", router, "--certs", str(certs), "--identity", "operator", "--wait", "120", "--timeout", "400"]


@pytest.mark.full
def test_secured_fetch_across_three_hosts(hosts, tmp_path):
    rdr_ns = hosts["rdr"][0]
    stranger = tmp_path / "stranger"  # a CA of its own, with an identity named like a host of ours
    subprocess.run([*CLI, "certs", "init", "--out", str(stranger), "--hosts", "robot"], check=True,
                   capture_output=True, timeout=60)
    monitor = None
    with deployment(hosts, tmp_path) as (router, certs, launchers):
        ws_ip = hosts["ws"][1]
        try:
            # no certificate, or one of another CA: no session at all
            assert not probe(rdr_ns, "connect", router, str(certs / "ca.pem"))["connected"]
            assert not probe(rdr_ns, "connect", router, str(stranger / "ca.pem"), str(stranger), "robot")["connected"]
            assert not probe(rdr_ns, "connect", f"tcp/{ws_ip}:7447", str(certs / "ca.pem"))["connected"]
            # a monitor and the reader host: their puts on cmd and estop and their task requests go nowhere
            for who, ns in (("monitor", rdr_ns), ("reader", rdr_ns)):
                got = probe(ns, "intrude", router, str(certs), who)
                assert got["services_seen"], got
                assert got["before"]["executed"] == got["after"]["executed"] == 0, got
                assert got["after"]["guard"]["accepted"] == 0 and not got["after"]["guard"]["refused"], got
                assert got["after"]["guard"]["estop"] is False, got
                assert got["task_replies"] == [] and got["planner_task"] is None, got
            # the monitor watches the fetch (what it may read: estimates among them)
            monitor = subprocess.Popen(["ip", "netns", "exec", rdr_ns, *CLI, "monitor", "--once", "--duration",
                                        "400", "--json", "--connect", router, "--certs", str(certs), "--identity",
                                        "monitor"],
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                       start_new_session=True)
            lines, returncode, _did, _wall = fetch_with_fault(hosts, router, certs, "none")
            out = "\n".join(lines)
            monitor.send_signal(signal.SIGTERM)
            seen, _err = monitor.communicate(timeout=30)
            # each namespace holds the services its profile lists
            for h, (ns, _ip) in hosts.items():
                assert launchers[h].poll() is None, f"{h} launcher died:\n{(tmp_path / f'{h}.log').read_text()[-2000:]}"
                cmdlines = [pathlib.Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
                            for pid in ns_pids(ns) if pathlib.Path(f"/proc/{pid}/cmdline").exists()]
                for svc in {"ws": ["router", "catalog", "proximity", "localization", "grasp", "planner"],
                            "rob": ["world", "odometry"], "rdr": ["tag_sensing"]}[h]:
                    assert any(f"run {svc} " in c and "--certs" in c for c in cmdlines), \
                        f"{svc} is not running with its identity in {h}'s namespace"
            steps = [line for line in out.splitlines() if " observation " in line]
            assert len(steps) >= 2, f"no measurement crossed the namespaces:\n{out}"
            # the robot profile's scene (small_lab, seed 1, 2 m) with the default chain: grasped
            assert "result: done" in out and returncode == 0, f"the fetch did not grasp the part:\n{out}"
            keys_seen = json.loads(seen)["keys"]
            assert any("/estimate/" in k for k in keys_seen), sorted(keys_seen)
            assert not any(k.startswith("rfc/sim/truth") for k in keys_seen), "a monitor read the truth"
        finally:
            if monitor is not None and monitor.poll() is None:
                monitor.kill()
                monitor.wait()


# -- network faults ------------------------------------------------------------------------------

def service_pid(ns: str, service: str) -> int | None:
    """The pid of ``rfcompass run SERVICE`` in a namespace (None when it is not running)."""
    for pid in ns_pids(ns):
        with contextlib.suppress(OSError):
            cmd = pathlib.Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            if f" run {service} " in cmd:
                return pid
    return None


def has_netem(ns: str) -> bool:
    link = LINKS[ns]
    p = sh("ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", link, "root", "netem", "delay", "1ms", check=False)
    sh("ip", "netns", "exec", ns, "tc", "qdisc", "del", "dev", link, "root", check=False)
    return p.returncode == 0


def link_down(hosts, seconds=5.0) -> str:
    ns = hosts["rdr"][0]
    sh("ip", "-n", ns, "link", "set", LINKS[ns], "down")
    try:
        time.sleep(seconds)
    finally:
        sh("ip", "-n", ns, "link", "set", LINKS[ns], "up")
    return f"reader host's link down for {seconds:g} s"


def router_restart(hosts) -> str:
    pid = service_pid(hosts["ws"][0], "router")
    assert pid is not None, "no router to kill"
    os.kill(pid, signal.SIGKILL)
    return f"router (pid {pid}) killed; its host's supervisor starts it again"


def sigstop(hosts, seconds=10.0) -> str:
    pid = service_pid(hosts["ws"][0], "proximity")
    assert pid is not None, "no proximity to stop"
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        os.kill(pid, signal.SIGCONT)
    return f"proximity (pid {pid}) stopped for {seconds:g} s, then continued"


FAULTS = {"link_down": link_down, "router_restart": router_restart, "sigstop": sigstop}
NETEM = ("loss", "10%", "delay", "50ms", "20ms", "distribution", "normal")


def fetch_with_fault(hosts, router: str, certs, fault: str) -> tuple[list[str], int, list[str], float]:
    """``deploy/fetch.py`` as the operator, with ``fault`` (of :data:`FAULTS`; others: none) started
    after the first measurement. Returns its lines, exit code, what the fault did and the wall time."""
    t0 = time.monotonic()
    fetch = subprocess.Popen(fetch_cmd(hosts["ws"][0], router, certs), stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines, did, worker = [], [], None
    try:
        for line in fetch.stdout:
            lines.append(line.rstrip())
            if worker is None and fault in FAULTS and " observation " in line:
                # mid-task: after the first measurement, while the robot moves and the next scan is made
                worker = threading.Thread(target=lambda: did.append(FAULTS[fault](hosts)), daemon=True)
                worker.start()
        fetch.wait(30)
    finally:
        if fetch.poll() is None:
            fetch.kill()
            fetch.wait()
        if worker is not None:
            worker.join(30)
    return lines, fetch.returncode, did, time.monotonic() - t0


def run_fault(hosts, tmp_path, fault: str) -> dict:
    """One fetch across the three hosts with ``fault`` during it (``none``: without); the outcome and costs."""
    netem = []
    with deployment(hosts, tmp_path, lossy=fault == "lossy") as (router, certs, _launchers):
        if fault == "netem":
            if not has_netem(hosts["rob"][0]):
                pytest.skip("this kernel has no netem qdisc (tc qdisc add ... netem fails)")
            for h in ("rob", "rdr"):
                ns = hosts[h][0]
                sh("ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", LINKS[ns], "root", "netem", *NETEM)
                netem.append(ns)
        try:
            before = probe(hosts["rdr"][0], "status", router, str(certs), "monitor",
                           ",".join(["router", "catalog", "world", "tag_sensing", "odometry", "proximity",
                                     "localization", "grasp", "planner"]))
            lines, code, did, wall = fetch_with_fault(hosts, router, certs, fault)
            stats = probe(hosts["rdr"][0], "status", router, str(certs), "monitor")
        finally:
            for ns in netem:
                sh("ip", "netns", "exec", ns, "tc", "qdisc", "del", "dev", LINKS[ns], "root", check=False)
    world = stats.get("world/main", {}).get("extra", {})
    world0 = before.get("world/main", {}).get("extra", {})
    sensing = stats.get("tag_sensing/main", {}).get("extra", {})
    result = next((ln for ln in reversed(lines) if ln.startswith("result:")), lines[-1] if lines else "")
    return {
        "fault": fault, "did": did[0] if did else ("netem " + " ".join(NETEM) if netem else
                                                   "lossy_link " + " ".join(LOSSY) if fault == "lossy" else "none"),
        "grasped": result.startswith("result: done"), "result": result, "exit_code": code, "wall_s": round(wall, 1),
        **{k: round(v, 1) if isinstance(v, float) else v for k, v in robot_costs(world0, world).items()},
        "retries": sum(" retry " in ln for ln in lines), "waits": sum(" waiting " in ln for ln in lines),
        "recovered": sum(" recovered " in ln for ln in lines),
        "sensing": {k: sensing.get(k) for k in ("gaps", "stalls", "late", "passes_incomplete", "passes_recovered",
                                                "passes_lost", "abandoned_passes")},
        "restarts": {name.split("/")[0]: st["restarts"] for name, st in stats.items() if st["restarts"]},
        "missed": {name.split("/")[0]: st["counters"].get("missed", 0) for name, st in stats.items()
                   if st["counters"].get("missed")},
        "relay": relay_report(tmp_path) if fault == "lossy" else None,
        "lines": lines[-60:],
    }


def relay_report(tmp_path) -> dict | None:
    """What the lossy link did (its last line: datagrams forwarded and dropped each way)."""
    lines = (tmp_path / "relay.log").read_text().splitlines() if (tmp_path / "relay.log").exists() else []
    return json.loads(lines[-1]) if lines and lines[-1].startswith("{\"clients\"") else None


def _record(row: dict) -> None:
    path = os.environ.get("RFC_FAULT_LOG")
    if path:
        with open(path, "a") as f:
            f.write(json.dumps({k: v for k, v in row.items() if k != "lines"}) + "\n")


def _check(row: dict) -> None:
    _record(row)
    log = "\n".join(row["lines"])
    assert row["grasped"], f"{row['fault']}: the task did not grasp ({row['result']}):\n{log}"
    assert row["exit_code"] == 0, f"{row['fault']}: the fetch tool exited {row['exit_code']}:\n{log}"
    assert row["fault"] not in FAULTS or row["did"] != "none", "the fault never happened"


@pytest.mark.full
def test_reader_link_down_for_5_s_mid_task_and_the_task_grasps(hosts, tmp_path):
    """The representative fault of the default suite (the others: ``-m faults``)."""
    _check(run_fault(hosts, tmp_path, "link_down"))


@pytest.mark.faults
@pytest.mark.parametrize("fault", ["none", "link_down", "netem", "lossy", "router_restart", "sigstop"])
def test_fault_matrix(hosts, tmp_path, fault):
    row = run_fault(hosts, tmp_path, fault)
    _check(row)
    if fault == "router_restart":
        assert row["restarts"].get("router", 0) >= 1, row["restarts"]
