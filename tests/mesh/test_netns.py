"""Three hosts on one machine: network namespaces for the workstation, the robot and the reader
robot, joined by veth links to a bridge in the workstation's namespace. Each namespace runs the
services its launch profile (deploy/profiles/*.toml) lists, with the deploy/zenoh/*.json5
configurations: mutual TLS with each host's identity of a certificates folder made for the test,
the router's access control generated from the key table. Outsiders and restricted identities
try their luck before the fetch task runs across the three hosts. Needs root and iproute2; the
namespaces are removed whatever happens."""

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

import pytest

pytestmark = [pytest.mark.netns, pytest.mark.mesh, pytest.mark.slow]

ROOT = pathlib.Path(__file__).resolve().parents[2]
HOSTS = {"ws": ("workstation", 1), "rob": ("robot", 2), "rdr": ("reader", 3)}
# The planner gives up after as many scans as the demo's test allows.
PLANNER = ["--set", 'planner.fetch={"max_scans": 40}']


def sh(*cmd, check=True):
    return subprocess.run(cmd, capture_output=True, text=True, check=check, timeout=30)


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


@pytest.mark.full
def test_secured_fetch_across_three_hosts(hosts, tmp_path):
    ws_ns, ws_ip = hosts["ws"]
    rdr_ns = hosts["rdr"][0]
    router = f"tls/{ws_ip}:7447"
    certs, acl = tmp_path / "certs", tmp_path / "acl.json"
    cli = [sys.executable, "-m", "rfcompass.cli"]
    subprocess.run([*cli, "certs", "init", "--out", str(certs), "--hosts", "workstation,robot,reader",
                    "--operators", "operator", "--monitors", "monitor", "--san", f"workstation={ws_ip}"],
                   check=True, capture_output=True, timeout=60)
    subprocess.run([*cli, "acl", "--certs", str(certs), "-o", str(acl)], check=True, capture_output=True, timeout=60)
    stranger = tmp_path / "stranger"  # a CA of its own, with an identity named like a host of ours
    subprocess.run([*cli, "certs", "init", "--out", str(stranger), "--hosts", "robot"], check=True,
                   capture_output=True, timeout=60)
    launchers = {}
    logs = {}
    monitor = None
    try:
        for h, (ns, _ip) in hosts.items():
            profile = ROOT / "deploy" / "profiles" / f"{HOSTS[h][0]}.toml"
            cmd = ["ip", "netns", "exec", ns, sys.executable, str(ROOT / "deploy" / "launch.py"), str(profile),
                   "--connect", router, "--certs", str(certs), "--set", f"router.acl={acl}",
                   *PLANNER, "--set", "planner.scan_timeout=90"]
            if h == "ws":
                cmd += ["--router-listen", router]
            logs[h] = open(tmp_path / f"{h}.log", "w")  # noqa: SIM115 - closed in finally
            launchers[h] = subprocess.Popen(cmd, stdout=logs[h], stderr=subprocess.STDOUT, start_new_session=True)
        # no certificate, or one of another CA: no session at all
        assert not probe(rdr_ns, "connect", router, str(certs / "ca.pem"))["connected"]
        assert not probe(rdr_ns, "connect", router, str(stranger / "ca.pem"), str(stranger), "robot")["connected"]
        assert not probe(rdr_ns, "connect", f"tcp/{ws_ip}:7447", str(certs / "ca.pem"))["connected"]
        # a monitor and the reader host: their puts on cmd and estop and their task requests go nowhere
        for who, ns in (("monitor", rdr_ns), ("reader", rdr_ns)):
            got = probe(ns, "intrude", router, str(certs), who)
            assert got["services_seen"], got
            assert got["before"]["executed"] == got["after"]["executed"] == 0, got
            assert got["after"]["guard"]["accepted"] == 0 and not got["after"]["guard"]["refused"], got  # never seen
            assert got["after"]["guard"]["estop"] is False, got
            assert got["task_replies"] == [] and got["planner_task"] is None, got
        # the monitor watches the fetch (what it may read: estimates among them)
        monitor = subprocess.Popen(["ip", "netns", "exec", rdr_ns, *cli, "monitor", "--once", "--duration", "400",
                                    "--json", "--connect", router, "--certs", str(certs), "--identity", "monitor"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        fetch = subprocess.run(["ip", "netns", "exec", ws_ns, sys.executable, str(ROOT / "deploy" / "fetch.py"),
                                "table_leg_3", "--connect", router, "--certs", str(certs), "--identity", "operator",
                                "--wait", "120", "--timeout", "400"],
                               capture_output=True, text=True, timeout=600)
        out = fetch.stdout + fetch.stderr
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
        assert "result: done" in out and fetch.returncode == 0, f"the fetch did not grasp the part:\n{out}"
        keys_seen = json.loads(seen)["keys"]
        assert any("/estimate/" in k for k in keys_seen), sorted(keys_seen)
        assert not any(k.startswith("rfc/sim/truth") for k in keys_seen), "a monitor read the truth"
    finally:
        if monitor is not None and monitor.poll() is None:
            monitor.kill()
            monitor.wait()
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
