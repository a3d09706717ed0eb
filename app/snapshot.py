"""The tree as a person and a UI see it: py_trees' unicode display as text, and a JSON
list of nodes (name, kind, status, feedback, depth, parent)."""

from __future__ import annotations

from typing import Any

import py_trees
from py_trees.behaviour import Behaviour


def nodes(root: Behaviour) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []

    def walk(node: Behaviour, depth: int, parent: str | None) -> None:
        out.append({"id": str(node.id), "name": node.name, "kind": type(node).__name__,
                    "status": node.status.value, "feedback": node.feedback_message,
                    "depth": depth, "parent": parent})
        for child in node.children:
            walk(child, depth + 1, str(node.id))

    walk(root, 0, None)
    return out


def snapshot(root: Behaviour, task: str | None) -> dict[str, Any]:
    return {"task": task, "text": py_trees.display.unicode_tree(root, show_status=True),
            "nodes": nodes(root)}


def signature(root: Behaviour) -> tuple[str, ...]:
    """Changes whenever any node's status changes (publish the snapshot then)."""
    return tuple(n.status.value for n in root.iterate())
