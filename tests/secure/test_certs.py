"""rfcompass certs: a CA and one key + certificate per identity, roles and names inside, keys 0600 and never shown."""

from __future__ import annotations

import stat
import subprocess
import sys

import pytest

x509 = pytest.importorskip("cryptography.x509")

from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID  # noqa: E402

from rfcompass.core.errors import InputError  # noqa: E402
from rfcompass.secure import certs  # noqa: E402

CLI = [sys.executable, "-m", "rfcompass.cli"]


def test_init_and_list_from_the_command_line(tmp_path):
    out = tmp_path / "tls"
    p = subprocess.run([*CLI, "certs", "init", "--out", str(out), "--hosts", "workstation,robot,reader",
                        "--operators", "alice", "--monitors", "wall", "--san", "workstation=192.0.2.10,ws.lab"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert "PRIVATE KEY" not in p.stdout + p.stderr
    for name in ("workstation", "robot", "reader", "alice", "wall"):
        for f, mode in (("key.pem", 0o600), ("cert.pem", 0o644), ("ca.pem", 0o644)):
            assert stat.S_IMODE((out / name / f).stat().st_mode) == mode, (name, f)
    assert stat.S_IMODE((out / "ca.key").stat().st_mode) == 0o600
    ls = subprocess.run([*CLI, "certs", "list", str(out)], capture_output=True, text=True, timeout=60)
    assert ls.returncode == 0
    rows = {line.split()[0]: line.split()[1] for line in ls.stdout.splitlines()[1:]}
    assert rows == {"workstation": "host", "robot": "host", "reader": "host", "alice": "operator", "wall": "monitor"}
    assert "192.0.2.10" in ls.stdout and "PRIVATE KEY" not in ls.stdout
    again = subprocess.run([*CLI, "certs", "init", "--out", str(out), "--hosts", "robot"], capture_output=True,
                           text=True, timeout=60)
    assert again.returncode == 2 and "already has a CA" in again.stderr


def test_certificates_carry_name_role_addresses_and_chain_to_the_ca(tmp_path):
    certs.init(tmp_path, ["workstation", "robot"], ["alice"], sans={"workstation": ["127.0.0.1"]})
    ca = x509.load_pem_x509_certificate((tmp_path / "ca.pem").read_bytes())
    ws = x509.load_pem_x509_certificate((tmp_path / "workstation" / "cert.pem").read_bytes())
    alice = x509.load_pem_x509_certificate((tmp_path / "alice" / "cert.pem").read_bytes())
    assert ws.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "workstation"
    assert ws.subject.get_attributes_for_oid(NameOID.ORGANIZATIONAL_UNIT_NAME)[0].value == "host"
    assert alice.subject.get_attributes_for_oid(NameOID.ORGANIZATIONAL_UNIT_NAME)[0].value == "operator"
    san = ws.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert set(san.get_values_for_type(x509.DNSName)) == {"workstation", "rfc-workstation"}
    assert [str(a) for a in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
    eku = ws.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert ExtendedKeyUsageOID.SERVER_AUTH in eku and ExtendedKeyUsageOID.CLIENT_AUTH in eku
    assert list(alice.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value) == \
        [ExtendedKeyUsageOID.CLIENT_AUTH]
    for c in (ws, alice):
        c.verify_directly_issued_by(ca)
        assert not c.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    ids = {i.name: i for i in certs.list_identities(tmp_path)}
    assert ids["robot"].not_after > ids["robot"].not_after.now(ids["robot"].not_after.tzinfo)


def test_refuses_what_cannot_work(tmp_path):
    with pytest.raises(InputError, match="unique"):
        certs.init(tmp_path / "a", ["robot"], ["robot"])
    with pytest.raises(InputError, match="not among the hosts"):
        certs.init(tmp_path / "b", ["robot"], sans={"ghost": ["10.0.0.1"]})
    with pytest.raises(InputError, match="cannot be used in a key"):
        certs.init(tmp_path / "c", ["bad name"])
    certs.init(tmp_path / "d", ["robot"])
    with pytest.raises(InputError, match="already exists"):
        certs.issue(tmp_path / "d", "robot", "host")
    with pytest.raises(InputError, match="only a host"):
        certs.issue(tmp_path / "d", "bob", "monitor", sans=["10.0.0.1"])
    assert certs.issue(tmp_path / "d", "bob", "monitor").name == "bob"
