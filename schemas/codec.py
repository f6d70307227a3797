"""The one codec for every wire message: JSON bytes <-> frozen models."""

from __future__ import annotations

from typing import Annotated, Union

from pydantic import Field, TypeAdapter, ValidationError

from .messages import (
    Ack,
    Award,
    Bid,  # noqa: F401  (re-exported for convenience)
    CallForProposals,
    Cancel,
    Candidacy,
    Confirm,
    Decline,
    Done,
    Elected,
    Event,
    Failure,
    Hello,
    Propose,
    Refuse,
    Reject,
    TaskAccepted,
    TaskCancel,
    TaskRejected,
    TaskStatus,
    TaskSubmit,
    Vote,
    Withdraw,
    Claim,
    GoalRecord,  # noqa: F401
    Free,
    Handover,
    Sighting,
    SocietyBook,
    TeamState,
)
from .web import WebBorrow, WebLend, WebLoad
from .world import BodyRequest, FaultInjection, Sensing, VelocityCommand, WorldEvent, WorldSnapshot

ProtocolMessage = Union[
    CallForProposals,
    Propose,
    Refuse,
    Award,
    Reject,
    Confirm,
    Decline,
    Done,
    Failure,
    Withdraw,
    Cancel,
    Hello,
    Candidacy,
    Vote,
    Elected,
    Ack,
    Claim,
    Sighting,
    TeamState,
    SocietyBook,
    Handover,
    Free,
    WebLoad,
    WebBorrow,
    WebLend,
    TaskSubmit,
    TaskCancel,
    TaskAccepted,
    TaskRejected,
    TaskStatus,
]
WorldMessage = Union[Sensing, VelocityCommand, BodyRequest, FaultInjection, WorldSnapshot, WorldEvent]
Message = Annotated[Union[ProtocolMessage, WorldMessage, Event], Field(discriminator="kind")]

_ADAPTER: TypeAdapter[Message] = TypeAdapter(Message)

#: ``kind`` of every robot-to-robot protocol message (what may arrive on bcast, inbox and submit keys).
PROTOCOL_KINDS = frozenset(m.model_fields["kind"].default for m in ProtocolMessage.__args__)

#: Payloads larger than this are refused before parsing (bytes).
MAX_PAYLOAD = 1 << 20


class RemoteInputError(ValueError):
    """Bytes from the network that are not a valid message: the sender's fault.

    Raised by :func:`decode`; receivers count it, log it and drop the payload.
    """


def encode(msg: Message) -> bytes:
    """Serialise a message to JSON bytes."""
    return msg.model_dump_json().encode()


def decode(data: bytes | bytearray | memoryview) -> Message:
    """Parse and validate one message.

    Raises:
        RemoteInputError: the payload is too large, not JSON, or not a valid message.
    """
    if len(data) > MAX_PAYLOAD:
        raise RemoteInputError(f"payload of {len(data)} bytes exceeds {MAX_PAYLOAD}")
    try:
        return _ADAPTER.validate_json(bytes(data))
    except ValidationError as exc:
        first = exc.errors()[0] if exc.errors() else {}
        where = ".".join(str(p) for p in first.get("loc", ())) or "<root>"
        raise RemoteInputError(f"invalid message at {where}: {first.get('msg', exc)}") from None
