"""The role column of `hwrom cluster ps`, from the organisation nodes the robots report."""

from hwrom.cli.cluster import role_of
from schemas import OrgNode


def test_roles_from_org_nodes():
    member = OrgNode(id_ros="ros-t1.1", leader="r3", level=2, goals=("t1.1",))
    team = OrgNode(id_ros="ros-t1", leader="r2", level=1, goals=("t1",), children=(
        OrgNode(id_ros="ros-t1.1", leader="r3", level=2, goals=("t1.1",)),))
    idle = OrgNode(id_ros="robot-r4", leader="r4", level=1)
    nodes = [OrgNode(id_ros="society", leader="r1", level=0), team, member, idle]
    assert role_of("r1", "r1", nodes) == "society leader"
    assert role_of("r2", "r1", nodes) == "team leader"
    assert role_of("r3", "r1", nodes) == "member (holds t1.1)"
    assert role_of("r4", "r1", nodes) == "member"
    assert role_of("r5", None, nodes) == "-"  # knows no leader: not joined
