"""The sans-IO protocol core: contract net, society election, and later formation.

Nothing here does I/O or reads a clock; see :class:`RobotCore`.
"""

from .effects import Abort, Effect, Execute, Record, Send
from .manager import GoalState, Manager, ProtocolError
from .node import RobotCore
from .roster import Quorum
from .society import ElectionTimes, Role

__all__ = ["Abort", "Effect", "Execute", "Record", "Send", "GoalState", "Manager", "ProtocolError",
           "RobotCore", "ElectionTimes", "Quorum", "Role"]
