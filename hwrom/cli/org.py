"""The live organisation: assemble each robot's own node into one tree, and show it."""

from __future__ import annotations

from rich.markup import escape
from rich.tree import Tree

from schemas import OrgNode


def assemble(nodes: list[OrgNode]) -> OrgNode | None:
    """The organisation tree rooted at the society (level 0) node.

    Each robot reports only its own nodes, naming the holders of its team's
    goals as placeholders; each placeholder is replaced by the holder's own
    report, recursively.
    """
    reports: dict[tuple[str, str | None], OrgNode] = {}
    root = None
    for n in nodes:
        if n.level == 0:
            if root is None or n.term > root.term:
                root = n
        else:
            reports[(n.id_ros, n.leader)] = n
    if root is None:
        return None

    def expand(node: OrgNode, depth: int) -> OrgNode:
        if depth > 64:
            return node
        kids = []
        for child in node.children:
            full = reports.get((child.id_ros, child.leader))
            if full is not None and full.level == node.level + 1:
                child = full.model_copy(update={"position": child.position})
            kids.append(expand(child, depth + 1))
        return node.model_copy(update={"children": tuple(kids)})

    return expand(root, 0)


def levels(node: OrgNode | None) -> int:
    return 0 if node is None else node.depth()


def as_rich(node: OrgNode) -> Tree:
    def label(n: OrgNode) -> str:
        goals = ", ".join(n.goals[:6]) + (" ..." if len(n.goals) > 6 else "")
        paid = f" paid {n.paid:.2f}" if n.paid else ""
        return (f"[bold]{escape(n.id_ros)}[/] level {n.level} leader [cyan]{escape(str(n.leader))}[/] "
                f"term {n.term} income {n.income:.2f}{paid} goals {escape('[' + goals + ']')}")

    tree = Tree(label(node))

    def add(parent: Tree, n: OrgNode) -> None:
        for c in n.children:
            add(parent.add(label(c)), c)

    add(tree, node)
    return tree
