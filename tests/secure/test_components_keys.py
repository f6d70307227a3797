"""``--keys`` on ``hwrom router``, ``robot``, ``world`` and the cluster file's ``keys``/``secure``/``insecure``:
every refusal is one line naming the field or the member, before any session opens or process starts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hwrom.cli.cluster_file import ClusterFileError, is_loopback, load_cluster
from hwrom.cli.main import app
from hwrom.secure.component import member_config, router_extra
from hwrom.secure.keystore import Keystore, KeystoreError

ROOT = Path(__file__).resolve().parents[2]
runner = CliRunner()

HOSTS = """
name = "fleet"
society = "demo"
{extra}
[hosts.a]
address = "127.0.0.1"
[hosts.b]
address = "10.77.0.2"
[robots.scouts]
replicas = 2
spread = ["a", "b"]
"""


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Keystore:
    return Keystore.init(tmp_path_factory.mktemp("ks") / "keys", "demo", ["r01"])


def cluster(tmp_path: Path, extra: str) -> Path:
    f = tmp_path / "c.toml"
    f.write_text(HOSTS.format(extra=extra))
    return f


def one_line(r) -> str:
    lines = [line for line in r.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), r.output
    return lines[0]


def test_hosts_beyond_loopback_without_keys_are_refused_naming_the_host_field(tmp_path: Path):
    with pytest.raises(ClusterFileError, match=r"field hosts\.b\.address: 10\.77\.0\.2 is not loopback.*keys = "
                                               r"\"DIR\".*insecure = true"):
        load_cluster(cluster(tmp_path, ""))
    assert load_cluster(cluster(tmp_path, "insecure = true")).endpoint("b") == "tcp/10.77.0.2:7447"
    cf = load_cluster(cluster(tmp_path, 'keys = "keys"'))
    assert cf.secured and cf.endpoint("b") == "tls/10.77.0.2:7447"
    assert cf.keys == str((tmp_path / "keys").resolve()), "keys is relative to the cluster file"


def test_contradictions_and_throwaway_keys_across_hosts_are_refused(tmp_path: Path):
    with pytest.raises(ClusterFileError, match=r"field insecure: contradicts keys \(a secured file cannot be insecure too\): drop one"):
        load_cluster(cluster(tmp_path, 'keys = "k"\ninsecure = true'))
    with pytest.raises(ClusterFileError, match=r"field keys: secure = true across hosts \(b at 10\.77\.0\.2\) needs"):
        load_cluster(cluster(tmp_path, "secure = true"))


def test_loopback_is_127_8_and_ipv6_one_and_localhost_only():
    assert is_loopback("127.0.0.1") and is_loopback("127.1.2.3") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("10.0.0.1") and not is_loopback("0.0.0.0") and not is_loopback("robots.example")


def test_the_shipped_cluster_files_load_and_the_secure_one_is_secured():
    secure = load_cluster(ROOT / "deploy" / "cluster-secure.toml")
    assert secure.secured and secure.keys == str((ROOT / "deploy" / "keys").resolve())
    assert secure.endpoint("local").startswith("tls/127.0.0.1:")
    hosts = load_cluster(ROOT / "deploy" / "cluster-hosts.toml")
    assert hosts.insecure and not hosts.secured


def test_cluster_up_with_another_societys_keystore_says_so_before_starting(tmp_path: Path):
    Keystore.init(tmp_path / "keys", "elsewhere", [])
    f = tmp_path / "c.toml"
    f.write_text('name = "x"\nsociety = "demo"\nkeys = "keys"\n[router]\nport = 0\n[robots.s]\nreplicas = 1\n')
    r = runner.invoke(app, ["cluster", "up", "-f", str(f), "--runs-dir", str(tmp_path / "runs")])
    assert r.exit_code == 2
    assert "field keys: keystore" in one_line(r) and "elsewhere's, not demo's" in r.output
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").iterdir()), "nothing was started"


def test_robot_with_keys_refuses_a_missing_member_a_tcp_endpoint_and_a_second_config(store: Keystore):
    base = ["robot", "--society", "demo", "--keys", str(store.root)]
    r = runner.invoke(app, [*base, "--id", "r99", "--connect", "tls/127.0.0.1:9"])
    assert r.exit_code == 2 and "--keys: r99:" in one_line(r) and "hwrom keys add r99" in r.output
    r = runner.invoke(app, [*base, "--id", "r01", "--connect", "tcp/127.0.0.1:9"])
    assert r.exit_code == 2 and "listen on tls/ endpoints, not tcp/127.0.0.1:9" in one_line(r)
    r = runner.invoke(app, [*base, "--id", "r01", "--zenoh-config", "x.json5"])
    assert r.exit_code == 2 and "--keys or --zenoh-config, not both" in one_line(r)
    r = runner.invoke(app, ["robot", "--society", "other", "--keys", str(store.root), "--id", "r01"])
    assert r.exit_code == 2 and "demo's, not other's" in one_line(r)
    r = runner.invoke(app, [*base, "--id", "world", "--connect", "tls/127.0.0.1:9"])
    assert r.exit_code == 2 and "world is a world of the keystore, not a robot" in one_line(r)


def test_world_and_router_with_keys_refuse_the_wrong_member(store: Keystore):
    r = runner.invoke(app, ["world", "--society", "nope", "--keys", str(store.root)])
    assert r.exit_code == 2 and "--keys: keystore" in one_line(r)
    r = runner.invoke(app, ["router", "--port", "1", "--keys", str(store.root), "--as", "r01"])
    assert r.exit_code == 2 and "r01 is a robot of the keystore, not a router" in one_line(r)
    r = runner.invoke(app, ["router", "--keys", str(store.root / "nowhere")])
    assert r.exit_code == 2 and "is not a keystore" in one_line(r)


def test_a_members_config_names_its_files_holds_no_key_and_a_router_gets_the_acl(store: Keystore, tmp_path: Path):
    cfg = json.loads(Path(member_config(store.root, "r01", "demo", ["tls/127.0.0.1:7447"], tmp_path, "robot"))
                     .read_text())
    tls = cfg["transport"]["link"]["tls"]
    assert tls["connect_certificate"].endswith("members/r01/cert.pem") and tls["enable_mtls"] is True
    assert cfg["metadata"]["hwrom_signing"]["member"] == "r01"
    assert "PRIVATE KEY" not in json.dumps(cfg)
    extra = dict(router_extra(store.root))
    acl = json.loads(extra["access_control"])
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    with pytest.raises(KeystoreError, match="not a router"):
        router_extra(store.root, "cli")


def test_chaos_with_keys_of_another_society_or_on_the_sim_is_refused_in_one_line(tmp_path: Path):
    Keystore.init(tmp_path / "k", "elsewhere", [])
    r = runner.invoke(app, ["chaos", "-s", "visit", "--nemesis", "transport", "--keys", str(tmp_path / "k"),
                            "--runs-dir", str(tmp_path / "runs")])
    assert r.exit_code == 2 and "--keys: keystore" in r.output and "elsewhere's, not" in r.output, r.output
    r = runner.invoke(app, ["chaos", "-s", "visit", "--sim", "--secure"])
    assert r.exit_code == 2 and "drop --sim" in one_line(r)
