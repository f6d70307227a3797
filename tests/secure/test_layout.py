"""The key layout that names every writer, and the TLS configuration that names key files only."""

from __future__ import annotations

import json
from pathlib import Path

from hwrom.secure.keystore import Keystore
from hwrom_net.keys import Keys
from hwrom_net.secure import Identity, config_dict, tls_pairs


def test_tls_pairs_nest_into_a_config_that_names_key_files_only(tmp_path: Path) -> None:
    store = Keystore.init(tmp_path / "k", "demo", ["r01"])
    doc = config_dict(tls_pairs(Identity(store.root, "r01"), listen=False))
    tls = doc["transport"]["link"]["tls"]
    assert tls["enable_mtls"] is True and tls["connect_private_key"].endswith("members/r01/key.pem")
    assert "PRIVATE" not in json.dumps(doc)


def test_shared_keys_are_written_one_level_down_under_the_writer() -> None:
    k = Keys("demo")
    assert Keys.written_by(k.bcast, "r01") == "hwrom/demo/bcast/r01"
    assert Keys.written_by(k.inbox("r02"), "r01") == "hwrom/demo/inbox/r02/r01"
    assert Keys.written_by(k.submit, "cli") == "hwrom/demo/tasks/submit/cli"
    assert Keys.written_by(k.status, "r01") == "hwrom/demo/tasks/status/r01"
    assert Keys.written_by(k.cmd("r01"), "r01") == k.cmd("r01")  # already names its writer
    assert Keys.written_by(k.bcast, None) == k.bcast
    assert Keys.heard_on(k.inbox("r02")) == "hwrom/demo/inbox/r02/**"
    assert Keys.heard_on(k.sense("r01")) == k.sense("r01")
    assert Keys.heard_on("hwrom/demo/inbox/*") == "hwrom/demo/inbox/*/**"
    assert Keys.heard_on("hwrom/demo/inbox/**") == "hwrom/demo/inbox/**"  # already every writer
