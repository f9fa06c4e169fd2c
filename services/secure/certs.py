"""A deployment's certificate authority and one key + certificate per identity (X.509, ``cryptography``).

Every Zenoh session of a secured deployment authenticates with a certificate of the
deployment's own CA (mutual TLS); the router's access control tells identities apart by the
certificate's common name. Layout of a certificates folder::

    DIR/ca.pem                  the CA certificate (public: every host and tool needs it)
    DIR/ca.key                  the CA private key (0600; keep it offline once the identities exist)
    DIR/<name>/cert.pem         the identity's certificate: CN = name, OU = role
    DIR/<name>/key.pem          its private key (0600)
    DIR/<name>/ca.pem           a copy of the CA certificate, so that one folder is what a host needs

An identity's role is one of :data:`ROLES`, kept in the certificate's organizational unit:
``host`` (a machine running services: its CN is the host name of the deploy profiles),
``operator`` (a person or tool that gives tasks and the e-stop), ``monitor`` (read-only),
``evaluation`` (the simulation's evaluation side: reads the truth, gives tasks). Host
certificates carry subject alternative names (DNS names and IP addresses) that a client checks
against the address it connects to (Zenoh's ``verify_name_on_connect``): the host name, ``rfc-``
and the host name (the deploy files' default address), and any given with ``sans``.

Keys are ECDSA P-256, written unencrypted (Zenoh reads them at start-up) with mode 0600, and
never printed.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import pathlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from ..core.errors import ConfigError, InputError
from ..mesh.keys import check_name

ROLES = ("host", "operator", "monitor", "evaluation")
CA_FILE = "ca.pem"
CA_KEY_FILE = "ca.key"
CERT_FILE = "cert.pem"
KEY_FILE = "key.pem"
ORGANIZATION = "RF-Compass deployment"


def _x509():
    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    except ImportError as exc:
        raise ConfigError("certificates need the 'cryptography' package: pip install 'rf-compass[secure]'") from exc
    return x509, hashes, serialization, ec, ExtendedKeyUsageOID, NameOID


@dataclass(frozen=True)
class Identity:
    """One certificate of a folder, as :func:`list_identities` reads it.

    Attributes
    ----------
    name : str
        Common name (the identity's name; a host's name).
    role : str
        One of :data:`ROLES` (the certificate's OU).
    not_after : datetime.datetime
        Expiry, UTC.
    sans : tuple of str
        Subject alternative names (DNS names and IP addresses).
    fingerprint : str
        SHA-256 of the certificate, hex.
    path : pathlib.Path
        The certificate file.
    """

    name: str
    role: str
    not_after: datetime.datetime
    sans: tuple[str, ...]
    fingerprint: str
    path: pathlib.Path


def _write_private(path: pathlib.Path, data: bytes) -> None:
    """Write a secret: created 0600 (never readable by others, even for a moment)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _write_public(path: pathlib.Path, data: bytes) -> None:
    path.write_bytes(data)
    path.chmod(0o644)


def _now() -> datetime.datetime:
    return datetime.datetime.now(datetime.UTC)


def _name(common_name: str, unit: str, deployment: str):
    x509, _h, _s, _ec, _eku, NameOID = _x509()
    return x509.Name([
        x509.NameAttribute(NameOID.ORGANIZATION_NAME, f"{ORGANIZATION} {deployment}"),
        x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, unit),
        x509.NameAttribute(NameOID.COMMON_NAME, common_name),
    ])


def _san_entries(names: Iterable[str]):
    x509 = _x509()[0]
    out, seen = [], set()
    for n in names:
        if n in seen:
            continue
        seen.add(n)
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(n)))
        except ValueError:
            out.append(x509.DNSName(n))
    return out


def host_sans(name: str, extra: Sequence[str] = ()) -> list[str]:
    """Names a host's certificate answers to: ``name``, ``rfc-name`` and ``extra``."""
    return [name, f"rfc-{name}", *extra]


def _ca_paths(folder: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    return folder / CA_FILE, folder / CA_KEY_FILE


def create_ca(folder: pathlib.Path, deployment: str, days: int = 3650) -> None:
    """Make the CA key and self-signed certificate in ``folder`` (which must not hold one yet)."""
    x509, hashes, serialization, ec, _eku, _oid = _x509()
    cert_path, key_path = _ca_paths(folder)
    if cert_path.exists() or key_path.exists():
        raise InputError(f"{folder} already has a CA ({CA_FILE}); use 'rfcompass certs add' to issue more identities")
    key = ec.generate_private_key(ec.SECP256R1())
    name = _name(f"{deployment} CA", "ca", deployment)
    now = _now()
    ski = x509.SubjectKeyIdentifier.from_public_key(key.public_key())
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                         crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(ski, critical=False)
            .sign(key, hashes.SHA256()))
    folder.mkdir(parents=True, exist_ok=True)
    _write_private(key_path, key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                               serialization.NoEncryption()))
    _write_public(cert_path, cert.public_bytes(serialization.Encoding.PEM))


def _load_ca(folder: pathlib.Path):
    x509, _h, serialization, _ec, _eku, _oid = _x509()
    cert_path, key_path = _ca_paths(folder)
    try:
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
    except FileNotFoundError as exc:
        raise InputError(f"{folder} has no CA ({exc.filename} missing); run 'rfcompass certs init' first") from exc
    except ValueError as exc:
        raise InputError(f"the CA in {folder} cannot be read: {exc}") from exc
    return cert, key


def issue(folder: pathlib.Path, name: str, role: str, sans: Sequence[str] = (), days: int = 365) -> pathlib.Path:
    """Issue ``name``'s key and certificate with the CA of ``folder``; returns the identity's folder.

    Parameters
    ----------
    folder : path
        A certificates folder with a CA (:func:`create_ca`).
    name : str
        Identity name, the certificate's common name (letters, digits, ``_``, ``-``, ``.``).
    role : str
        One of :data:`ROLES`.
    sans : sequence of str
        Extra DNS names or IP addresses of a host (``host`` only; the host name and
        ``rfc-<name>`` are always there).
    days : int
        Validity, days.
    """
    x509, hashes, serialization, ec, EKU, NameOID = _x509()
    check_name(name, "identity name")
    if role not in ROLES:
        raise InputError(f"role must be one of {ROLES}, got {role!r}")
    if sans and role != "host":
        raise InputError(f"only a host's certificate carries addresses; {name!r} is a {role}")
    ca_cert, ca_key = _load_ca(folder)
    out = folder / name
    if out.exists():
        raise InputError(f"identity {name!r} already exists in {folder}")
    deployment = ca_cert.subject.get_attributes_for_oid(NameOID.ORGANIZATION_NAME)[0].value
    deployment = deployment.removeprefix(ORGANIZATION).strip()
    key = ec.generate_private_key(ec.SECP256R1())
    now = _now()
    not_after = min(now + datetime.timedelta(days=days), ca_cert.not_valid_after_utc)
    usages = [EKU.CLIENT_AUTH] + ([EKU.SERVER_AUTH] if role == "host" else [])
    b = (x509.CertificateBuilder().subject_name(_name(name, role, deployment)).issuer_name(ca_cert.subject)
         .public_key(key.public_key()).serial_number(x509.random_serial_number())
         .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(not_after)
         .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
         .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                      data_encipherment=False, key_agreement=False, key_cert_sign=False,
                                      crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
         .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
         .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
         .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False))
    if role == "host":
        b = b.add_extension(x509.SubjectAlternativeName(_san_entries(host_sans(name, sans))), critical=False)
    cert = b.sign(ca_key, hashes.SHA256())
    out.mkdir(mode=0o755)
    _write_private(out / KEY_FILE, key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                                     serialization.NoEncryption()))
    _write_public(out / CERT_FILE, cert.public_bytes(serialization.Encoding.PEM))
    _write_public(out / CA_FILE, (folder / CA_FILE).read_bytes())
    return out


def init(folder: str | pathlib.Path, hosts: Sequence[str], operators: Sequence[str] = (),
         monitors: Sequence[str] = (), sans: Mapping[str, Sequence[str]] | None = None,
         deployment: str = "rfc", days: int = 365, evaluation: Sequence[str] = ()) -> list[pathlib.Path]:
    """A new certificates folder: the CA and one identity per host, operator, monitor and evaluation side.

    Raises :class:`InputError` when a name is given twice, a ``sans`` entry names no host, or the
    folder already holds a CA.
    """
    folder = pathlib.Path(folder)
    names = [*hosts, *operators, *monitors, *evaluation]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise InputError(f"identity names must be unique; given more than once: {twice}")
    if not hosts:
        raise InputError("a deployment needs at least one host (--hosts workstation,robot,reader)")
    sans = dict(sans or {})
    unknown = sorted(set(sans) - set(hosts))
    if unknown:
        raise InputError(f"--san names {unknown}, which are not among the hosts {list(hosts)}")
    for n in names:
        check_name(n, "identity name")
    create_ca(folder, deployment, days=max(days, 3650))
    out = [issue(folder, h, "host", sans.get(h, ()), days) for h in hosts]
    out += [issue(folder, n, "operator", (), days) for n in operators]
    out += [issue(folder, n, "monitor", (), days) for n in monitors]
    out += [issue(folder, n, "evaluation", (), days) for n in evaluation]
    return out


def read_identity(path: pathlib.Path) -> Identity:
    """The identity a certificate file names (CN, OU, expiry, SANs)."""
    x509, hashes, _s, _ec, _eku, NameOID = _x509()
    try:
        cert = x509.load_pem_x509_certificate(path.read_bytes())
    except (OSError, ValueError) as exc:
        raise InputError(f"{path} is not a PEM certificate: {exc}") from exc
    cn = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    ou = cert.subject.get_attributes_for_oid(NameOID.ORGANIZATIONAL_UNIT_NAME)
    if not cn or not ou or ou[0].value not in ROLES:
        raise InputError(f"{path} is not an identity of an rfcompass deployment (CN and an OU of {ROLES})")
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        sans = tuple(str(v) for v in san.get_values_for_type(x509.DNSName)) + tuple(
            str(v) for v in san.get_values_for_type(x509.IPAddress))
    except x509.ExtensionNotFound:
        sans = ()
    return Identity(str(cn[0].value), str(ou[0].value), cert.not_valid_after_utc, sans,
                    cert.fingerprint(hashes.SHA256()).hex(), path)


def list_identities(folder: str | pathlib.Path) -> list[Identity]:
    """Every identity of a certificates folder, by role then name."""
    folder = pathlib.Path(folder)
    if not (folder / CA_FILE).exists():
        raise InputError(f"{folder} is not a certificates folder (no {CA_FILE}); run 'rfcompass certs init'")
    out = [read_identity(p) for p in sorted(folder.glob(f"*/{CERT_FILE}"))]
    return sorted(out, key=lambda i: (ROLES.index(i.role), i.name))


def paths(folder: str | pathlib.Path, name: str) -> dict[str, pathlib.Path]:
    """Files of one identity (``ca``, ``cert``, ``key``), checked to exist."""
    d = pathlib.Path(folder) / name
    out = {"ca": d / CA_FILE, "cert": d / CERT_FILE, "key": d / KEY_FILE}
    missing = [str(p) for p in out.values() if not p.exists()]
    if missing:
        raise ConfigError(f"identity {name!r} has no certificate files in {folder} (missing {', '.join(missing)}); "
                          f"'rfcompass certs list {folder}' shows who is there")
    return out
