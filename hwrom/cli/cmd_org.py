"""``hwrom org``: the live organisation tree of a running society."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from .common import (DEFAULT_CONNECT, Connect, KeysDir, LeaseMs, Member, Society, ZenohConfig, err, fail, keys_for,
                     net_for, open_client_or_fail)
from .attach import Run, resolve
from .org import as_rich, assemble, levels


def org(
    as_json: Annotated[bool, typer.Option("--json", help="Print the tree as JSON on stdout")] = False,
    timeout_s: Annotated[float, typer.Option("--timeout-s", min=0.1)] = 2.0,
    society: Society = "default",
    connect: Connect = DEFAULT_CONNECT,
    lease_ms: LeaseMs = 1000,
    zenoh_config: ZenohConfig = None,
    keys_dir: KeysDir = None,
    member: Member = "viewer",
    run: Run = None,
) -> None:
    """Ask every robot for its own organisation node and print the assembled tree (``--json``: its ``levels``,
    ``robots`` answered, their ``ids``, and the ``tree``)."""
    society, connect, _ = resolve(run, society, connect)
    net = net_for(connect, lease_ms, zenoh_config, keys_dir, member, keys_for(society).society)
    transport, client = open_client_or_fail(net, keys_for(society), "cli-org", keys_dir, member)
    try:
        nodes = client.org_nodes(timeout_s)
    finally:
        transport.close()
    tree = assemble(nodes)
    if tree is None:
        fail(f"no society leader answered ({len(nodes)} robots answered)", 1)
    if as_json:
        ids = sorted({n.leader for n in nodes if n.leader})  # each robot's own nodes name it as their leader
        print(json.dumps({"levels": levels(tree), "robots": len(nodes), "ids": ids,
                          "tree": tree.model_dump(mode="json")}, indent=2))
    else:
        err.print(as_rich(tree))
