"""The router's access control from the key table: every key covered, each identity exactly its roles, nothing else.

The check is independent of the generator's code path: for every identity, every key of the
table (a concrete instance of it) and every Zenoh message and direction, whether a rule of the
generated block allows it (Zenoh's rule: a rule's key expression includes the message's), against
what the key table's roles say that identity may do.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytest.importorskip("cryptography")

from rfcompass.mesh import keys
from rfcompass.secure import acl, certs, deployment

HOSTS = deployment.hosts()
IDS = {"workstation": "host", "robot": "host", "reader": "host", "alice": "operator", "wall": "monitor",
       "demo": "evaluation"}
# the table's role → the messages (and direction at the router) it needs; the spec of the generator
ROLE_MESSAGES = {
    "put": {("put", "ingress"), ("declare_subscriber", "egress")},
    "sub": {("declare_subscriber", "ingress"), ("put", "egress")},
    "serve": {("declare_queryable", "ingress"), ("reply", "ingress"), ("query", "egress")},
    "get": {("query", "ingress"), ("reply", "egress"), ("declare_queryable", "egress")},
    "serve_token": {("liveliness_token", "ingress")},
    "get_token": {("declare_liveliness_subscriber", "ingress"), ("liveliness_query", "ingress"),
                  ("liveliness_token", "egress")},
}
ALL = {m for ms in ROLE_MESSAGES.values() for m in ms}


# the role → what it needs under a recovered key's {key}/@adv/** (Zenoh's advanced pub/sub)
RECOVERY_MESSAGES = {
    "put": {("put", "ingress"), ("declare_subscriber", "egress"), ("declare_queryable", "ingress"),
            ("reply", "ingress"), ("query", "egress")},
    "sub": {("declare_subscriber", "ingress"), ("put", "egress"), ("query", "ingress"), ("reply", "egress"),
            ("declare_queryable", "egress")},
}


def includes(rule: str, key: str) -> bool:
    """Zenoh inclusion for the expressions used here (``*`` is one chunk, ``**`` only at the end of a rule)."""
    r, k = rule.split("/"), key.split("/")
    if r[-1] == "**":
        return len(k) >= len(r) - 1 and includes("/".join(r[:-1]), "/".join(k[:len(r) - 1]))
    return len(r) == len(k) and all(a == "*" or a == b for a, b in zip(r, k, strict=True))


def adv_examples(spec: keys.KeySpec) -> dict[str, str]:
    """The keys of a recovered row's advanced pub/sub traffic: heartbeat and cache, recovery query."""
    if not (spec.qos.recover and "publication" in spec.kind):
        return {}
    (key,) = examples(spec).values()
    return {"heartbeat": f"{key}/@adv/pub/0123abcd/7/_", "query": f"{key}/@adv/*/0123abcd/7/**"}


def examples(spec: keys.KeySpec) -> dict[str, str]:
    """A concrete key of the row per service that could serve it ("*" stands for any)."""
    names = {"robot": "youbot", "reader": "reader", "part": "table_leg_3", "gripper": "youbot_gripper",
             "body": "youbot", "instance": "main"}
    if "service" not in spec.fields:
        return {"*": spec.key(**{f: names[f] for f in spec.fields})}
    return {s: spec.key(service=s, instance="main") for s in keys.SERVICES}


def expected(actors: set[str], spec: keys.KeySpec, owner: str) -> set[tuple[str, str]]:
    token = spec.kind == "liveliness token"
    out = set()
    for role in ("put", "sub", "serve", "get"):
        who = set(getattr(spec, role))
        if role == "serve" and owner != "*":
            if actors & who and not token:
                out.add(("query", "egress"))  # callers ask rfc/svc/*/*/status: the wildcard query reaches it
            who &= {owner}  # but it declares and answers its own service's key only
        if actors & who:
            out |= ROLE_MESSAGES[role + ("_token" if token and role in ("serve", "get") else "")]
    if spec.qos.recover and "publication" in spec.kind:
        # a publisher's cache replies to a recovery query with the samples on the key itself
        if actors & set(spec.put):
            out.add(("reply", "ingress"))
        if actors & set(spec.sub):
            out.add(("reply", "egress"))
    return out


@pytest.fixture(scope="module")
def block(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs")
    certs.init(d / "tls", ["workstation", "robot", "reader"], ["alice"], ["wall"], evaluation=["demo"])
    p = subprocess.run([sys.executable, "-m", "rfcompass.cli", "acl", "--certs", str(d / "tls")], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def allowed(block: dict, identity: str, message: str, flow: str, key: str) -> bool:
    policy = next((p for p in block["policies"] if identity in p["subjects"]), None)
    rules = {r["id"]: r for r in block["rules"]}
    return policy is not None and any(
        message in rules[rid]["messages"] and flow in rules[rid]["flows"] and rules[rid]["permission"] == "allow"
        and any(includes(ke, key) for ke in rules[rid]["key_exprs"]) for rid in policy["rules"])


def test_default_deny_one_subject_per_certificate(block):
    assert block["enabled"] is True and block["default_permission"] == "deny"
    assert {s["id"]: s["cert_common_names"] for s in block["subjects"]} == {n: [n] for n in IDS}
    assert all(r["permission"] == "allow" for r in block["rules"])


@pytest.mark.parametrize("identity", sorted(IDS))
def test_each_identity_may_do_exactly_what_the_key_table_says(block, identity):
    actors = set(acl.actors_of(identity, IDS[identity], HOSTS))
    wrong = []
    for spec in acl.governed():
        for owner, key in examples(spec).items():
            want = expected(actors, spec, owner)
            for message, flow in ALL:
                if allowed(block, identity, message, flow, key) != ((message, flow) in want):
                    wrong.append(f"{message} {flow} {key}: {'allowed' if (message, flow) not in want else 'refused'}")
        want = set().union(*(RECOVERY_MESSAGES[r] for r in ("put", "sub") if actors & set(getattr(spec, r))))
        for key in adv_examples(spec).values():
            for message, flow in ALL:
                if allowed(block, identity, message, flow, key) != ((message, flow) in want):
                    wrong.append(f"{message} {flow} {key}: {'allowed' if (message, flow) not in want else 'refused'}")
    assert not wrong, "\n".join(wrong)


def test_what_a_monitor_subscribes_to_is_our_messages_not_zenohs_recovery_traffic():
    readable = acl.readable(acl.actors_of("wall", "monitor", HOSTS), next(iter(HOSTS.values())))
    assert keys.READS.key(reader="reader") in readable and "rfc/youbot/estimate/*" in readable
    assert not [ke for ke in readable if "@adv" in ke], readable


def test_recovered_keys_are_the_data_a_lost_message_would_cost_a_pass_of_and_never_commands():
    recovered = {k.name for k in acl.governed() if k.qos.recover}
    assert {"reads", "sweep", "proximity", "estimate", "wheel"} <= recovered
    assert not recovered & {"cmd", "estop", "task"}  # a late command or stop is no longer the robot's to execute


def test_every_key_is_covered_and_nothing_outside_the_table(block):
    outside = {k.name for k in keys.KEYS} - {k.name for k in acl.governed()}
    assert outside == {k.name for k in keys.KEYS if not k.template.startswith("{prefix}/")}  # ROS 2's rows
    patterns = {}
    for spec in acl.governed():
        for key in (*examples(spec).values(), *adv_examples(spec).values()):
            patterns.setdefault(spec.name, []).append(key)
    recovered = {next(iter(examples(k).values())) for k in acl.governed() if adv_examples(k)}
    used = set()
    for rule in block["rules"]:
        for ke in rule["key_exprs"]:
            assert ke.startswith("rfc/"), ke
            # '**' only as Zenoh's advanced pub/sub namespace under a recovered key
            assert "**" not in ke or (ke.endswith("/@adv/**") and
                                      any(includes(ke[:-len("/@adv/**")], k) for k in recovered)), ke
            hits = [name for name, ks in patterns.items() if any(includes(ke, k) for k in ks)]
            assert len(hits) == 1, f"{ke} matches {hits or 'no key of the table'}"
            used |= set(hits)
    assert used == {k.name for k in acl.governed()}


def test_the_safety_relevant_cases(block):
    cmd, estop, task = keys.CMD.key(robot="youbot"), keys.ESTOP.key(robot="youbot"), keys.TASK.key(robot="youbot")
    assert allowed(block, "workstation", "put", "ingress", cmd)
    for who in ("robot", "reader", "alice", "wall", "demo"):
        assert not allowed(block, who, "put", "ingress", cmd), who
    assert allowed(block, "alice", "put", "ingress", estop)
    for who in ("workstation", "robot", "reader", "wall", "demo"):
        assert not allowed(block, who, "put", "ingress", estop), who
    assert allowed(block, "alice", "query", "ingress", task) and not allowed(block, "wall", "query", "ingress", task)
    truth = keys.TRUTH.key(body="youbot")
    assert allowed(block, "demo", "put", "egress", truth) and not allowed(block, "wall", "put", "egress", truth)
    assert allowed(block, "wall", "put", "egress", keys.ESTIMATE.key(robot="youbot", part="table_leg_3"))
    assert not allowed(block, "robot", "liveliness_token", "ingress", keys.SVC_TOKEN.key(service="planner",
                                                                                         instance="main"))


def test_restarted_services_may_ask_the_router_for_the_kept_state_and_nobody_may_answer_for_it(block):
    """The router keeps task state, odometry, arm and e-stop (local to it: no rule); the hosts whose
    services take them up after a restart may ask, the answers come back to them, and no host may
    declare a queryable of its own on them (a false kept state)."""
    asks = {"workstation": (keys.TASK_STATE, keys.ARM, keys.ESTOP), "robot": (keys.ODOM,)}
    for who, specs in asks.items():
        for spec in specs:
            key = spec.key(robot="youbot")
            assert allowed(block, who, "query", "ingress", key), (who, spec.name)
            assert allowed(block, who, "reply", "egress", key), (who, spec.name)
    for spec in keys.KEPT:
        for who in ("workstation", "robot", "reader"):
            assert not allowed(block, who, "declare_queryable", "ingress", spec.key(robot="youbot")), (who, spec.name)
    assert not allowed(block, "reader", "query", "ingress", keys.TASK_STATE.key(robot="youbot"))


def test_hosts_without_a_certificate_or_profile_are_refused():
    from rfcompass.core.errors import ConfigError

    with pytest.raises(ConfigError, match="no host certificate"):
        acl.access_control({"workstation": "host", "robot": "host"}, HOSTS)
    with pytest.raises(ConfigError, match="no launch profile"):
        acl.access_control({**{h: "host" for h in HOSTS}, "toaster": "host"}, HOSTS)


class _Recorder:
    """What a service's ``main`` declares, without a session (for the checks below)."""

    def __init__(self, *args, **kwargs):
        self.subscribed: list[str] = []
        self.log = __import__("logging").getLogger("test")
        self.extra = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def subscribe(self, keyexpr, handler, *, expect=None):
        self.subscribed.append(keyexpr)

    def call_every(self, *args):
        pass

    def ready(self, *args):
        pass


def test_proximity_subscribes_only_to_what_its_hosts_certificate_may_read(block, monkeypatch):
    """Under the access control a subscription the rules do not include is refused whole: the
    proximity service once subscribed to ``rfc/*/arm`` and so never had the hand's pose in a
    secured deployment (the hand tags then located as unknowns, the secure demo's estimates off)."""
    from rfcompass.catalog import client
    from rfcompass.catalog.model import default_catalog
    from rfcompass.proximity import service as proximity

    made = []

    def recorder(*args, **kwargs):
        made.append(_Recorder())
        return made[-1]

    monkeypatch.setattr(proximity, "Service", recorder)
    monkeypatch.setattr(client, "run_with_catalog", lambda svc, start: start(default_catalog()))
    proximity.main(proximity.Settings(method="multitrack"), None)
    (svc,) = made
    assert keys.ARM.key(robot="youbot") in svc.subscribed
    host = next(h for h, hs in HOSTS.items() if "proximity" in hs.services)
    refused = [ke for ke in svc.subscribed if not allowed(block, host, "declare_subscriber", "ingress", ke)]
    assert not refused, f"{host} may not subscribe to {refused}"


def test_proximity_watches_the_arm_of_a_robot_added_to_the_catalog_later(monkeypatch):
    """A robot added to the catalog after the proximity service started gets its hand pose too:
    the new robot's own arm key is subscribed once the changed catalog arrives, nothing twice."""
    import dataclasses

    from rfcompass.catalog import client
    from rfcompass.catalog.model import Catalog, default_catalog
    from rfcompass.proximity import service as proximity

    made, nodes = [], []

    def recorder(*args, **kwargs):
        made.append(_Recorder())
        return made[-1]

    monkeypatch.setattr(proximity, "Service", recorder)
    monkeypatch.setattr(client, "run_with_catalog", lambda svc, start: nodes.append(start(default_catalog())))
    proximity.main(proximity.Settings(method="multitrack"), None)
    (svc,), (node,) = made, nodes
    arm = [k for k in svc.subscribed if k.endswith("/arm")]
    assert arm == [keys.ARM.key(robot="youbot")]
    cat = default_catalog()
    yb = cat.robot("youbot")
    second = dataclasses.replace(yb, name="youbot2", tags=tuple(
        dataclasses.replace(t, epc=f"{int(t.epc, 16) + 0x1000:024X}") for t in yb.tags))
    node.set_catalog(Catalog({**cat.robots, "youbot2": second}, cat.parts, cat.grippers))
    node.set_catalog(Catalog({**cat.robots, "youbot2": second}, cat.parts, cat.grippers))  # again: nothing new
    arm = [k for k in svc.subscribed if k.endswith("/arm")]
    assert arm == [keys.ARM.key(robot="youbot"), keys.ARM.key(robot="youbot2")]
