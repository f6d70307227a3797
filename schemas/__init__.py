"""The HWROM wire contract: every message and record, as frozen pydantic models.

Paper terms map to names here: the cooperative robot frame CR is
:class:`CooperativeRobot`; goals T are :class:`Task`; relations C are
:class:`Relation`; norms R are :class:`Norms`; the organisation node ROS is
:class:`OrgNode` with its income EU.
"""

from ._base import IDENT_PATTERN, PROTOCOL_VERSION, Frozen
from .codec import Message, ProtocolMessage, RemoteInputError, WorldMessage, decode, encode
from .messages import (
    Ack,
    Award,
    Bid,
    CallForProposals,
    Cancel,
    Candidacy,
    Claim,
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
    GoalRecord,
    Free,
    Handover,
    Sighting,
    SocietyBook,
    TeamState,
    TaskAccepted,
    TaskCancel,
    TaskRejected,
    TaskState,
    TaskStatus,
    TaskSubmit,
    Vote,
    Withdraw,
)
from .robot import Capability, CooperativeRobot, Interface, Motion, Profile, Resource
from .task import Norms, OrgNode, Relation, Task
from .web import WebBorrow, WebLend, WebLoad, WebPolicy
from .world import (
    BodyRequest,
    BodyState,
    FaultInjection,
    Neighbour,
    Sensing,
    Target,
    VelocityCommand,
    WorldEvent,
    WorldSnapshot,
)

__all__ = [
    "IDENT_PATTERN", "GoalRecord", "WebBorrow", "WebLend", "WebLoad", "WebPolicy", "Free", "Handover", "SocietyBook", "TeamState",
    "PROTOCOL_VERSION", "Frozen", "Message", "ProtocolMessage", "WorldMessage", "RemoteInputError",
    "decode", "encode", "Capability", "CooperativeRobot", "Interface", "Motion", "Profile", "Resource",
    "Norms", "OrgNode", "Relation", "Task", "BodyRequest", "BodyState", "FaultInjection", "Neighbour",
    "Sensing", "Target", "VelocityCommand", "WorldEvent", "WorldSnapshot",
    "Ack",
    "Award",
    "Bid",
    "CallForProposals",
    "Cancel",
    "Candidacy",
    "Claim",
    "Confirm",
    "Decline",
    "Done",
    "Elected",
    "Event",
    "Failure",
    "Hello",
    "Propose",
    "Refuse",
    "Reject",
    "Sighting",
    "TaskAccepted",
    "TaskCancel",
    "TaskRejected",
    "TaskState",
    "TaskStatus",
    "TaskSubmit",
    "Vote",
    "Withdraw",
]
