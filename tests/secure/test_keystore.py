"""The keystore and ``hwrom keys``: certificates, the signed roster, file modes, one-line errors."""

from __future__ import annotations

import json
import shutil
import stat
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.x509.oid import NameOID
from typer.testing import CliRunner

from hwrom.cli.main import app
from hwrom.secure.keystore import Keystore, KeystoreError
from hwrom.secure.preflight import check_identity
from hwrom_net.roster import Roster
from hwrom_net.secure import Identity, acl_config

runner = CliRunner()


def mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_init_issues_one_certificate_per_member_named_by_its_id(tmp_path: Path) -> None:
    store = Keystore.init(tmp_path / "k", "demo", ["r01", "r02"])
    ids = {m.id: m.cls for m in store.members()}
    assert ids == {"r01": "robot", "r02": "robot", "world": "world", "router": "router", "cli": "tool",
                   "harness": "tool", "viewer": "viewer"}
    ca = x509.load_pem_x509_certificate(store.ca_cert.read_bytes())
    for mid in ids:
        cert = x509.load_pem_x509_certificate(store.cert(mid).read_bytes())
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == mid
        cert.verify_directly_issued_by(ca)
        check_identity(Identity(store.root, mid), store)
    san = x509.load_pem_x509_certificate(store.cert("router").read_bytes()).extensions.get_extension_for_class(
        x509.SubjectAlternativeName).value
    assert "localhost" in san.get_values_for_type(x509.DNSName)
    assert [str(a) for a in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]


def test_private_files_are_0600_and_the_directory_0700(tmp_path: Path) -> None:
    store = Keystore.init(tmp_path / "k", "demo", ["r01"])
    assert mode(store.root) == 0o700
    for p in [store.root / "ca.key", store.root / "society.key", store.key("r01"), store.sign_key("r01")]:
        assert mode(p) == 0o600, p
    assert mode(store.ca_cert) == 0o644


def test_revoke_signs_it_into_the_roster_and_deletes_the_private_keys(tmp_path: Path) -> None:
    store = Keystore.init(tmp_path / "k", "demo", ["r01", "r02"])
    v = store.roster().version
    store.revoke("r02")
    roster = Roster.load(store.roster_path, store.society_pub)
    assert roster.version == v + 1 and roster.is_revoked("r02") and "r02" not in roster.ids()
    assert not store.key("r02").exists() and not store.sign_key("r02").exists()
    with pytest.raises(KeystoreError, match="already revoked"):
        store.revoke("r02")
    with pytest.raises(KeystoreError, match="already revoked"):
        store.add("r02")
    acl = acl_config(roster)
    assert all("r02" not in s.get("cert_common_names", []) for s in acl["subjects"])


def test_a_tampered_roster_does_not_verify(tmp_path: Path) -> None:
    store = Keystore.init(tmp_path / "k", "demo", ["r01"])
    signed = json.loads(store.roster_path.read_text())
    signed["body"]["revoked"] = []
    signed["body"]["members"]["evil"] = dict(signed["body"]["members"]["r01"])
    store.roster_path.write_text(json.dumps(signed))
    with pytest.raises(KeystoreError, match="does not verify"):
        store.roster()


def test_a_certificate_of_another_ca_or_another_name_is_named(tmp_path: Path) -> None:
    store = Keystore.init(tmp_path / "k", "demo", ["r01", "r02"])
    other = Keystore.init(tmp_path / "o", "demo", ["r01"])
    shutil.copy(other.cert("r01"), store.cert("r01"))
    with pytest.raises(KeystoreError, match="not issued by the society's CA"):
        check_identity(Identity(store.root, "r01"), store)
    shutil.copy(store.cert("r02"), tmp_path / "r02.pem")
    shutil.copy(store.key("r01"), store.key("r02"))
    with pytest.raises(KeystoreError, match="is not the key of"):
        check_identity(Identity(store.root, "r02"), store)
    with pytest.raises(KeystoreError, match="hwrom keys add r09"):
        check_identity(Identity(store.root, "r09"), store)


@pytest.mark.parametrize("argv, needle", [
    (["keys", "init", "bad name"], "society 'bad name' must match"),
    (["keys", "add", "r/1"], "id 'r/1' must match"),
    (["keys", "add", "r09", "--class", "king"], "class 'king' must be one of"),
    (["keys", "revoke", "nobody"], "nobody is not a member"),
    (["keys", "init", "demo"], "already holds a keystore"),
    (["keys", "init", "demo2", "--robots", "0"], "at least 1"),
])
def test_bad_input_gets_one_line(tmp_path: Path, argv: list[str], needle: str) -> None:
    Keystore.init(tmp_path / "k", "demo", ["r01"])
    d = tmp_path / "k" if argv[1] != "init" or argv[2] == "demo" else tmp_path / "n"
    res = runner.invoke(app, argv + ["--dir", str(d)])
    assert res.exit_code == 2, res.output
    assert needle in res.output and "Traceback" not in res.output


def test_ls_lists_members_and_their_state(tmp_path: Path) -> None:
    d = tmp_path / "k"
    assert runner.invoke(app, ["keys", "init", "demo", "--dir", str(d), "--robots", "2"]).exit_code == 0
    assert runner.invoke(app, ["keys", "add", "r09", "--dir", str(d)]).exit_code == 0
    assert runner.invoke(app, ["keys", "revoke", "r01", "--dir", str(d)]).exit_code == 0
    out = runner.invoke(app, ["keys", "ls", "--dir", str(d)]).output
    rows = {line.split()[0]: line.split()[1:] for line in out.splitlines()[1:]}
    assert rows["r01"] == ["robot", "revoked"] and rows["r02"] == ["robot", "member"]
    assert rows["r09"] == ["robot", "member"] and rows["viewer"] == ["viewer", "member"]
