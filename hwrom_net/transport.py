"""Zenoh transport: the only module in the product that imports zenoh.

Zenoh invokes callbacks on its own threads. Here every callback only puts an
:class:`Incoming` item on one queue (a :class:`queue.SimpleQueue` unless the
owner brings its own); the process's single loop owns all state and does all
the zenoh calls (puts, replies).
"""

from __future__ import annotations

import json
import logging
import os
import queue
import signal
import socket
import threading
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Literal, NamedTuple, Union

import zenoh

from .keys import Keys

log = logging.getLogger(__name__)

#: every payload of the product is JSON: declared, so Zenoh tools show it as text, not base64
JSON = zenoh.Encoding.APPLICATION_JSON

Mode = Literal["client", "peer", "router"]


Inbox = Union["queue.SimpleQueue[Incoming]", "queue.Queue[Incoming]"]  #: put_nowait, get, get_nowait


class Incoming(NamedTuple):
    """One item for the owner loop. ``tag`` names the subscription that produced it."""

    tag: str
    key: str
    payload: bytes | None = None
    alive: bool | None = None  #: for liveliness items: PUT is True, DELETE is False
    query: Any = None  #: for queryable items: reply with :meth:`Transport.reply`
    encoding: str | None = None  #: the sample's declared encoding, for subscriptions that ask for it


@dataclass(frozen=True)
class NetConfig:
    """How a process joins the Zenoh network.

    ``config_file`` (a Zenoh JSON5 config, e.g. from ``--zenoh-config`` or
    ``ZENOH_CONFIG``) is loaded first; the fields here are then applied on top
    unless ``config_file`` is given and ``override`` is false.
    """

    mode: Mode = "client"
    connect: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    listen: tuple[str, ...] = ()
    lease_ms: int = 1000
    config_file: str | None = None
    override: bool = True
    extra: tuple[tuple[str, str], ...] = field(default=())  #: (key, json5 value) pairs
    #: s a client keeps trying to reach a router when its session opens (0: fail at once)
    wait_router_s: float = 0.0
    #: the id this process writes as (its certificate's CN when secured): shared keys are put one level
    #: down, under it (``Keys.written_by``); None keeps the key as given
    writer: str | None = None

    @classmethod
    def from_env(cls, **kw: Any) -> "NetConfig":
        """Build from keyword arguments, taking ``config_file`` from ``ZENOH_CONFIG`` if unset."""
        if kw.get("config_file") is None and os.environ.get("ZENOH_CONFIG"):
            kw["config_file"] = os.environ["ZENOH_CONFIG"]
        return cls(**kw)

    def to_zenoh(self) -> zenoh.Config:
        if self.config_file:
            path = Path(self.config_file)
            if not path.is_file():
                raise FileNotFoundError(f"zenoh config file not found: {path}")
            cfg = zenoh.Config.from_file(str(path))
            if not self.override:
                return cfg
        else:
            cfg = zenoh.Config()
        cfg.insert_json5("mode", json.dumps(self.mode))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        if self.mode != "router":
            cfg.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.listen:
            cfg.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        elif self.mode == "client":
            cfg.insert_json5("listen/endpoints", "[]")
        cfg.insert_json5("transport/link/tx/lease", str(int(self.lease_ms)))
        if self.mode == "client" and self.wait_router_s > 0:
            cfg.insert_json5("connect/timeout_ms", json.dumps({"client": int(self.wait_router_s * 1000)}))
        for key, value in self.extra:
            cfg.insert_json5(key, value)
        return cfg


class RouterUnreachable(ConnectionError):
    """No Zenoh router answered at any of ``endpoints`` (within ``waited_s``)."""

    #: what a user does about it, the same from every command
    hint = "start one (`hwrom router`, or `hwrom up`) or point --connect at yours"

    def __init__(self, endpoints: tuple[str, ...], waited_s: float) -> None:
        self.endpoints, self.waited_s = endpoints, waited_s
        after = f" after {waited_s:g} s" if waited_s > 0 else ""
        super().__init__(f"no router at {', '.join(endpoints)}{after}")


class ListenError(OSError):
    """A router cannot listen on ``endpoint``: ``reason`` is "in use" or "not an address of this machine"."""

    def __init__(self, endpoint: str, reason: str) -> None:
        self.endpoint, self.reason = endpoint, reason
        super().__init__(f"{endpoint} is {reason}")


def open_session(net: NetConfig) -> Any:
    """``zenoh.open`` for ``net``; a client that has to wait for its router logs a warning first.

    Raises:
        RouterUnreachable: a client reached no router (within ``net.wait_router_s``).
        ListenError: a router's listening address is taken or not this machine's.
        zenoh.ZError: anything else.
    """
    waits = net.mode == "client" and net.wait_router_s > 0
    try:
        return zenoh.open((replace(net, wait_router_s=0.0) if waits else net).to_zenoh())
    except zenoh.ZError as exc:
        _raise_known(net, exc, 0.0)
        if not waits or "Unable to connect" not in str(exc):
            raise
    log.warning("no router at %s yet: waiting up to %g s for one", ", ".join(net.connect), net.wait_router_s)
    try:
        return zenoh.open(net.to_zenoh())
    except zenoh.ZError as exc:
        _raise_known(net, exc, net.wait_router_s)
        raise


def _raise_known(net: NetConfig, exc: Exception, waited_s: float) -> None:
    """Turn zenoh's text for a failure the user can fix into our exception (it carries no code)."""
    text = str(exc)
    if "Address already in use" in text or "Cannot assign requested address" in text:
        where = next((e for e in net.listen if e in text), ", ".join(net.listen))
        raise ListenError(where, "in use" if "in use" in text else "not an address of this machine") from None
    if net.mode == "client" and "Unable to connect" in text and (waited_s > 0 or net.wait_router_s <= 0):
        raise RouterUnreachable(net.connect, waited_s) from None


def _signing(cfg: zenoh.Config, counters: "Counter[str] | None") -> tuple[Any, Any]:
    """The signer and verifier a config's ``metadata/hwrom_signing`` asks for, or (None, None)."""
    try:
        meta = json.loads(cfg.get_json("metadata"))
    except (zenoh.ZError, ValueError, TypeError):
        return None, None
    from .signing import SigningFiles, from_files  # PyNaCl only in secured processes

    files = SigningFiles.from_metadata(meta)
    return (None, None) if files is None else from_files(files, counters)


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago on ``host``."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class Publisher:
    """A declared publisher; ``put`` never raises on a closed session (it logs). ``seal``: a secured
    process's signer for a shared protocol key (``hwrom_net.signing``)."""

    def __init__(self, pub: Any, seal: Callable[[bytes], bytes] | None = None) -> None:
        self._pub = pub
        self._seal = seal

    def put(self, data: bytes) -> None:
        try:
            self._pub.put(self._seal(data) if self._seal is not None else data)
        except zenoh.ZError as exc:  # session closing: nothing to deliver to
            log.debug("put failed: %s", exc)


class Transport:
    """One Zenoh session of a process, feeding one queue.

    Args:
        net: how to connect.
        inbox: the queue callbacks feed; a new one if omitted.
        counters: where refusals of a secured process's verifier are counted (``refused.<reason>``).
    Raises:
        RouterUnreachable: a client reached no router (within ``net.wait_router_s``).
        zenoh.ZError: the session could not be opened for another reason.
        ValueError: the config's ``metadata/hwrom_signing`` names files that cannot be read.
    """

    def __init__(self, net: NetConfig, inbox: "Inbox | None" = None, counters: "Counter[str] | None" = None) -> None:
        self.net = net
        cfg = net.to_zenoh()
        self._signer, self._verifier = _signing(cfg, counters)
        # SimpleQueue by default: its put is one C call under the GIL, where queue.Queue's
        # takes a lock and notifies a Condition, which a profile of a robot through an
        # auction round showed costing about 30 us per message on zenoh's callback threads.
        # Its put is also safe from a signal handler.
        self.inbox: Inbox = inbox if inbox is not None else queue.SimpleQueue()
        self._session = open_session(net)
        self._entities: list[Any] = []
        self._publishers: dict[str, Publisher] = {}
        self._closed = False
        self._lock = threading.Lock()

    # --- receiving ------------------------------------------------------------
    def subscribe(self, key: str, tag: str, *, with_encoding: bool = False, remote_only: bool = False) -> None:
        """Deliver every sample on ``key`` to the inbox as ``Incoming(tag, key, payload)``.

        ``with_encoding`` also fills ``Incoming.encoding`` (for tools and tests; the
        product's loops do not read it, so they do not pay for it). ``remote_only``
        leaves out what this session itself publishes on ``key`` (a robot handles
        its own broadcasts in-process; their echo would only be decoded and dropped).
        """
        put = self.inbox.put_nowait
        heard = Keys.heard_on(key)
        if self._verifier is not None and heard != key:  # a shared protocol key: only signed messages pass
            open_ = self._verifier.open

            def on_sample(sample: zenoh.Sample) -> None:
                payload = open_(sample.payload.to_bytes())
                if payload is not None:
                    put(Incoming(tag, str(sample.key_expr), payload,
                                 encoding=str(sample.encoding) if with_encoding else None))
        elif with_encoding:
            def on_sample(sample: zenoh.Sample) -> None:
                put(Incoming(tag, str(sample.key_expr), sample.payload.to_bytes(), encoding=str(sample.encoding)))
        else:
            def on_sample(sample: zenoh.Sample) -> None:
                put(Incoming(tag, str(sample.key_expr), sample.payload.to_bytes()))

        origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        self._entities.append(self._session.declare_subscriber(heard, on_sample, allowed_origin=origin))

    def watch_alive(self, key: str, tag: str) -> None:
        """Deliver liveliness PUT/DELETE of tokens matching ``key``; existing tokens replay as PUT."""
        put = self.inbox.put_nowait

        def on_sample(sample: zenoh.Sample) -> None:
            put(Incoming(tag, str(sample.key_expr), alive=sample.kind == zenoh.SampleKind.PUT))

        self._entities.append(self._session.liveliness().declare_subscriber(key, on_sample, history=True))

    def queryable(self, key: str, tag: str) -> None:
        """Deliver queries on ``key``; the loop answers with :meth:`reply` then :meth:`finish`."""
        put = self.inbox.put_nowait

        def on_query(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else None
            put(Incoming(tag, str(query.key_expr), payload, query=query))

        self._entities.append(self._session.declare_queryable(key, on_query))

    # --- sending ----------------------------------------------------------------
    def publisher(self, key: str, *, express: bool = False, drop_when_congested: bool = False) -> Publisher:
        """A publisher for ``key``, declared once and cached.

        ``drop_when_congested`` suits high-rate streams (sensing, commands);
        protocol messages keep the default, which blocks rather than drops.
        """
        pub = self._publishers.get(key)
        if pub is None:
            cc = zenoh.CongestionControl.DROP if drop_when_congested else zenoh.CongestionControl.BLOCK
            out = Keys.written_by(key, self.net.writer)
            seal = self._signer.seal if self._signer is not None and Keys.heard_on(key) != key else None
            pub = Publisher(self._session.declare_publisher(out, encoding=JSON, congestion_control=cc,
                                                            express=express), seal)
            self._publishers[key] = pub
        return pub

    def put(self, key: str, data: bytes) -> None:
        """Publish ``data`` on ``key`` (a publisher is declared on first use)."""
        self.publisher(key).put(data)

    def token(self, key: str) -> None:
        """Declare a liveliness token held until the session closes."""
        self._entities.append(self._session.liveliness().declare_token(key))

    @staticmethod
    def reply(query: Any, key: str, data: bytes) -> None:
        try:
            query.reply(key, data, encoding=JSON)
        except zenoh.ZError as exc:
            log.debug("reply failed: %s", exc)

    @staticmethod
    def finish(query: Any) -> None:
        """End a query: the asker stops waiting for this replier."""
        try:
            query.drop()
        except Exception as exc:  # already finalised
            log.debug("query drop: %s", exc)

    def get(self, selector: str, payload: bytes | None = None, timeout_s: float = 2.0) -> list[tuple[str, bytes]]:
        """Query ``selector`` and block until every replier has answered or ``timeout_s`` passes.

        Returns (key, payload) of each good reply; error replies are logged and skipped.
        """
        out: list[tuple[str, bytes]] = []
        replies = self._session.get(
            selector,
            payload=payload,
            encoding=JSON if payload is not None else None,
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=timeout_s,
        )
        for reply in replies:
            if reply.ok is not None:
                out.append((str(reply.ok.key_expr), reply.ok.payload.to_bytes()))
            else:
                log.debug("error reply: %s", reply.err.payload.to_string())
        return out

    def alive_now(self, key: str, timeout_s: float = 2.0) -> list[str]:
        """Keys of the liveliness tokens matching ``key`` right now."""
        found = []
        for reply in self._session.liveliness().get(key, timeout=timeout_s):
            if reply.ok is not None:
                found.append(str(reply.ok.key_expr))
        return found

    # --- life -------------------------------------------------------------------
    def close(self) -> None:
        """Undeclare everything and close the session; safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except Exception as exc:
                log.debug("undeclare: %s", exc)
        self._entities.clear()
        try:
            self._session.close()
        except Exception as exc:
            log.debug("close: %s", exc)

    def __enter__(self) -> "Transport":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class EmbeddedRouter:
    """A Zenoh session in router mode on loopback: a local run needs no zenohd."""

    def __init__(self, port: int = 0, host: str = "127.0.0.1", lease_ms: int = 1000,
                 config_file: str | None = None, connect: tuple[str, ...] = (), *, protocol: str = "tcp",
                 extra: tuple[tuple[str, str], ...] = ()) -> None:
        """``connect``: endpoints of other routers to link with (their clients then reach ours).
        ``protocol`` ``tls`` with ``extra`` from :func:`hwrom_net.secure.router_pairs`: a secured router.

        Raises:
            ListenError: ``host:port`` is in use or not an address of this machine.
        """
        self.port = port or free_tcp_port(host)
        self.endpoint = f"{protocol}/{host}:{self.port}"
        extra = ((("connect/endpoints", json.dumps(list(connect))),) if connect else ()) + tuple(extra)
        net = NetConfig(mode="router", listen=(self.endpoint,), lease_ms=lease_ms, config_file=config_file,
                        extra=extra)
        self._session = open_session(net)

    def close(self) -> None:
        try:
            self._session.close()
        except Exception as exc:
            log.debug("router close: %s", exc)

    def __enter__(self) -> "EmbeddedRouter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def install_stop_handlers(on_stop: Callable[[], None]) -> None:
    """Call ``on_stop`` on SIGTERM and SIGINT (from the main thread), so loops exit and close."""

    def handler(signum: int, frame: object) -> None:
        on_stop()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
