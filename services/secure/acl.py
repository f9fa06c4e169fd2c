"""The router's access control, generated from the key table (``rfcompass.mesh.keys``).

Zenoh's ``access_control`` (default deny) allows, per subject (a certificate common name), a
set of messages in a direction on key expressions. Ingress is what a remote sends into the
router, egress what the router forwards to it. Each role of a key row becomes messages:

==========================  ==========================================================================
role on a key               allowed
==========================  ==========================================================================
``put``                     ``put`` ingress; ``declare_subscriber`` egress (a client sends a
                            publication only where it knows a subscriber)
``sub``                     ``declare_subscriber`` ingress, ``put`` egress (the data reaches it)
``serve`` (queryable)       ``declare_queryable`` and ``reply`` ingress; ``query`` egress
``get`` (queryable)         ``query`` ingress; ``reply`` and ``declare_queryable`` egress (a client
                            sends a query only where it knows a queryable)
``serve`` (token)           ``liveliness_token`` ingress
``get`` (token)             ``declare_liveliness_subscriber`` and ``liveliness_query`` ingress,
                            ``liveliness_token`` egress
==========================  ==========================================================================

A key the table recovers (its QoS ``recover``) also gets ``{key}/@adv/**``, where Zenoh's
advanced publisher and subscriber exchange heartbeats and the samples a subscriber missed
(:func:`recovery_grants`).

Who holds which roles: a host identity holds the roles of every service its launch profile
runs (:mod:`rfcompass.secure.deployment`); a monitor the table's ``monitor`` roles (read
only); an operator those and the ``operator`` roles (tasks, the e-stop); an evaluation identity
(the simulation's evaluation side, the only reader of the truth) the monitor's and the
``evaluation`` roles. Keys are the table's templates with the deployment's prefix, robot and
reader filled in and every other field a ``*``; a service's own token and status key also name
the service (a host declares only its services' tokens). A queryable receives queries on the
whole pattern (``{prefix}/svc/*/*/status``): Zenoh matches a rule when it includes the query's
key expression, and callers ask with wildcards.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping

from ..core.errors import ConfigError
from ..mesh import keys
from .deployment import ROUTER, Host

# identity role (certificate OU) -> the table's actors it stands for (besides a host's services)
ACTORS: dict[str, tuple[str, ...]] = {
    "operator": (keys.OPERATOR, keys.MONITOR),
    "monitor": (keys.MONITOR,),
    "evaluation": (keys.EVALUATION, keys.MONITOR),
}

FLOWS = ("ingress", "egress")
PER_SERVICE = (keys.SVC_TOKEN, keys.SVC_STATUS)  # keys that name the service that serves them
ADV = "@adv"  # Zenoh's namespace of an advanced publisher's heartbeat and cache under its key (zenoh.ext)


def actors_of(name: str, role: str, hosts: Mapping[str, Host]) -> tuple[str, ...]:
    """The key table's actors an identity stands for (services of a host, or its role's)."""
    if role == "host":
        if name not in hosts:
            raise ConfigError(f"host identity {name!r} has no launch profile (known hosts: {sorted(hosts)})")
        return tuple(s for s in hosts[name].services if s != ROUTER)
    if role not in ACTORS:
        raise ConfigError(f"identity {name!r} has role {role!r}; roles are host, {', '.join(ACTORS)}")
    return ACTORS[role]


def _pattern(spec: keys.KeySpec, host: Host, service: str = "*") -> str:
    names = {f: "*" for f in spec.fields}
    # the deployment's robot and reader own the keys under {prefix}/{robot}/ and {prefix}/{reader}/
    # (catalog entries named by a field stay a wildcard: callers ask for all of them)
    first = spec.template.split("/")[1]
    for field, value in (("robot", host.robot), ("reader", host.reader)):
        if first == "{" + field + "}":
            names[field] = value
    if "service" in names:
        names["service"] = service
    return spec.template.format(prefix=host.prefix, **names)


def governed() -> tuple[keys.KeySpec, ...]:
    """The rows of the key table under the deployment's prefix: the access control covers these.

    The ROS 2 rows (rmw_zenoh's keys, outside the prefix, of the optional ``ros2`` service that no
    launch profile runs) get no rule, so a secured router carries no ROS 2 traffic.
    """
    return tuple(k for k in keys.KEYS if k.template.startswith("{prefix}/"))


def grants(actors: Iterable[str], host: Host) -> set[tuple[str, str, str]]:
    """Every ``(message, flow, key expression)`` the table gives ``actors``.

    Parameters
    ----------
    actors : iterable of str
        Service names and/or :data:`rfcompass.mesh.keys.OPERATOR`, ``MONITOR``, ``EVALUATION``.
    host : Host
        Any host of the deployment (for its prefix, robot and reader).
    """
    actors = set(actors)
    out: set[tuple[str, str, str]] = set()
    for spec in governed():
        generic = _pattern(spec, host)
        token = spec.kind == "liveliness token"
        for who in sorted(actors):
            own = _pattern(spec, host, who) if spec in PER_SERVICE else generic
            if who in spec.put:
                out |= {("put", "ingress", generic), ("declare_subscriber", "egress", generic)}
            if who in spec.sub:
                out |= {("declare_subscriber", "ingress", generic), ("put", "egress", generic)}
            if who in spec.serve:
                out |= ({("liveliness_token", "ingress", own)} if token else
                        {("declare_queryable", "ingress", own), ("reply", "ingress", own),
                         ("query", "egress", generic)})
            if who in spec.get:
                out |= ({("declare_liveliness_subscriber", "ingress", generic),
                         ("liveliness_query", "ingress", generic), ("liveliness_token", "egress", generic)}
                        if token else {("query", "ingress", generic), ("reply", "egress", generic),
                                       ("declare_queryable", "egress", generic)})
            if spec.qos.recover and "publication" in spec.kind:
                out |= recovery_grants(who, spec, generic)
    return out


def recovery_grants(who: str, spec: keys.KeySpec, generic: str) -> set[tuple[str, str, str]]:
    """What a recovered key's publishers and subscribers exchange under ``{key}/@adv/**``.

    Zenoh's advanced publisher (``zenoh.ext``) publishes its heartbeat and answers from its cache on
    ``{key}/@adv/pub/{zid}/{eid}/_``; the advanced subscriber subscribes to the heartbeats and asks
    ``{key}/@adv/*/{zid}/{eid}/**`` for what it missed, and the cache replies with the samples as
    they were published, on the key itself. The publisher's side is the mirror of a publication's
    and a queryable's; the subscriber's of a subscription's and a query's.
    """
    adv = f"{generic}/{ADV}/**"
    out: set[tuple[str, str, str]] = set()
    if who in spec.put:
        out |= {("put", "ingress", adv), ("declare_subscriber", "egress", adv),
                ("declare_queryable", "ingress", adv), ("reply", "ingress", adv), ("query", "egress", adv),
                ("reply", "ingress", generic)}
    if who in spec.sub:
        out |= {("declare_subscriber", "ingress", adv), ("put", "egress", adv),
                ("query", "ingress", adv), ("reply", "egress", adv), ("declare_queryable", "egress", adv),
                ("reply", "egress", generic)}
    return out


def access_control(identities: Mapping[str, str], hosts: Mapping[str, Host]) -> dict:
    """The ``access_control`` block of the router's Zenoh configuration.

    Parameters
    ----------
    identities : mapping name -> role
        Every certificate of the deployment (common name → its role, ``host``, ``operator``,
        ``monitor`` or ``evaluation``).
    hosts : mapping name -> Host
        The launch profiles (:func:`rfcompass.secure.deployment.hosts`).

    Returns
    -------
    dict
        ``{"enabled": True, "default_permission": "deny", "rules": [...], "subjects": [...],
        "policies": [...]}``: one subject per identity (its common name), one rule per message
        and flow it may use, one policy tying them.
    """
    if not hosts:
        raise ConfigError("no hosts: the access control needs the launch profiles")
    missing = sorted(h for h in hosts if identities.get(h) != "host")
    if missing:
        raise ConfigError(f"hosts {missing} of the launch profiles have no host certificate; "
                          "issue them with 'rfcompass certs add DIR --hosts ...'")
    any_host = next(iter(hosts.values()))
    rules, subjects, policies = [], [], []
    for name in sorted(identities):
        role = identities[name]
        granted = grants(actors_of(name, role, hosts), any_host)
        by_action: dict[tuple[str, str], set[str]] = defaultdict(set)
        for message, flow, ke in granted:
            by_action[(message, flow)].add(ke)
        ids = []
        for (message, flow), kes in sorted(by_action.items()):
            rid = f"{name}.{message}.{flow}"
            rules.append({"id": rid, "messages": [message], "flows": [flow], "permission": "allow",
                          "key_exprs": sorted(kes)})
            ids.append(rid)
        subjects.append({"id": name, "cert_common_names": [name]})
        if ids:
            policies.append({"id": name, "rules": ids, "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def readable(actors: Iterable[str], host: Host) -> list[str]:
    """Key expressions ``actors`` may subscribe to (a monitor subscribes to these, not to ``rfc/**``,
    which the access control would refuse). The recovery traffic under ``{key}/@adv/**`` is left
    out: it is Zenoh's own (heartbeats of sequence numbers), not our messages."""
    return sorted({ke for m, f, ke in grants(actors, host)
                   if (m, f) == ("declare_subscriber", "ingress") and f"/{ADV}/" not in ke})


def readable_for(certs_dir, identity: str, profiles=None) -> list[str]:
    """What ``identity`` of a certificates folder may subscribe to, as key expressions.

    A tool under the access control subscribes to these rather than to ``{prefix}/**``, which
    the router would refuse as a whole.
    """
    from . import certs, deployment

    role = certs.read_identity(certs.paths(certs_dir, identity)["cert"]).role
    hosts = deployment.hosts(profiles)
    return readable(actors_of(identity, role, hosts), next(iter(hosts.values())))
