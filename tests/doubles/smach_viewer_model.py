"""A model of what smach_viewer 4.1.0 does with the introspection messages it receives.

Written from reading the released viewer (ros-visualization/executive_smach_visualization, tag
4.1.0: ``smach_viewer/src/smach_viewer/smach_viewer_base.py`` (``base`` below) and
``smach_viewer/scripts/smach_viewer.py`` (``script``)); it keeps the same books and fails where
the viewer fails, so a test can feed it what tms_ts publishes. Line numbers are 4.1.0's.

* A structure message for an unknown path creates a container and never removes one
  (base 447-457); one whose parent path (the path less its last ``/`` segment) is ``''`` becomes
  a *top container* (base 459-461), again for good.
* A new container asks for a redraw only if its parent is known (base 463-466); a known one
  redraws when its children, edges or outcomes changed (base 51-70).
* A status for a path without a container is dropped (base 487-494).
* Status ``local_data`` is unpickled; 4.1.0 tries the text itself, then base64 of it
  (base 72-81); the later master branch (``e82d7ef``) unpickles the UTF-8 text only.
* The tree view adds one wx root per top container (script 597-603): wx.TreeCtrl allows one,
  so a second top container raises ``wxAssertionError`` and that thread stops updating the
  window.
* The graph at path ``/`` draws the top containers and, recursively, each child a container
  names in ``children`` that has a container of its own as a cluster, any other child as a
  node (base 184-230): a container no parent lists is not drawn, however known.
* A child is highlighted if its label is in its parent's ``active_states`` (base 189-196,
  script 146-150); the label is the path's last segment (base 33-35).
"""
from __future__ import annotations

import base64
import pickle
from dataclasses import dataclass, field
from typing import Any


class SecondRootError(AssertionError):
    """What wx.TreeCtrl.AddRoot raises for a second root (wxAssertionError)."""


@dataclass
class Node:
    path: str
    children: list[str]
    edges: list[tuple[str, str, str]]
    outcomes: list[str]
    initial: list[str] = field(default_factory=list)
    active: list[str] = field(default_factory=list)
    local_data: dict = field(default_factory=dict)
    info: str = ""

    @property
    def label(self) -> str:
        return self.path.split("/")[-1]


def decode_410(text: str) -> Any:
    """local_data as smach_viewer 4.1.0 decodes it: pickle of the text, else of its base64."""
    try:
        return pickle.loads(text)  # a str: TypeError, as in the viewer under Python 3
    except Exception:  # noqa: BLE001 - the viewer's bare except
        return pickle.loads(base64.b64decode(text))


def decode_head(text: str) -> Any:
    """local_data as the viewer's later master branch decodes it: the UTF-8 text is the pickle."""
    return pickle.loads(text.encode("utf-8"), encoding="utf-8")


class ViewerModel:
    """Feed it ``structure(fields)`` / ``status(fields)`` in arrival order; read the books."""

    def __init__(self) -> None:
        self.containers: dict[str, Node] = {}
        self.top: list[str] = []             # top containers, in the order first seen
        self.redraws = 0
        self.dropped_statuses: list[str] = []
        self.late_children: list[str] = []   # created while their parent was unknown
        self.decode_errors: list[str] = []

    # ------------------------------------------------------------------ messages
    def structure(self, f: dict) -> None:
        path = f["path"]
        parent = "/".join(path.split("/")[:-1])
        edges = list(zip(f["internal_outcomes"], f["outcomes_from"], f["outcomes_to"],
                         strict=True))
        node = self.containers.get(path)
        if node is None:
            self.containers[path] = Node(path, list(f["children"]), edges,
                                         list(f["container_outcomes"]))
            if parent == "":
                self.top.append(path)
            if parent in self.containers:
                self.redraws += 1
            elif parent != "":
                self.late_children.append(path)
            return
        if (node.children, node.edges, node.outcomes) != (f["children"], edges,
                                                          f["container_outcomes"]):
            node.children, node.edges = list(f["children"]), edges
            node.outcomes = list(f["container_outcomes"])
            self.redraws += 1

    def status(self, f: dict) -> None:
        node = self.containers.get(f["path"])
        if node is None:
            self.dropped_statuses.append(f["path"])
            return
        node.initial, node.active, node.info = (list(f["initial_states"]),
                                                list(f["active_states"]), f["info"])
        try:
            node.local_data = decode_410(f["local_data"])
        except Exception as exc:  # noqa: BLE001 - recorded; the viewer's callback would die
            self.decode_errors.append(f"{f['path']}: {exc!r}")

    # ------------------------------------------------------------------ what is shown
    def tree(self) -> tuple[str, list]:
        """The tree view: (label, [child...]) of the one root; SecondRootError as wx raises."""
        if len(self.top) > 1:
            raise SecondRootError(f"AddRoot(): tree can have only one root: {self.top}")
        if not self.top:
            return ("", [])

        def item(path: str) -> tuple[str, list]:
            node = self.containers[path]
            kids = [item(f"{path}/{c}") if f"{path}/{c}" in self.containers else (c, [])
                    for c in node.children]
            return (node.label, kids)

        return item(self.top[0])

    def drawn(self) -> list[str]:
        """Paths of the containers drawn as clusters in the graph at ``/``, parents first."""
        out: list[str] = []
        todo = list(reversed(self.top))
        while todo:
            path = todo.pop()
            out.append(path)
            node = self.containers[path]
            todo.extend(reversed([f"{path}/{c}" for c in node.children
                                  if f"{path}/{c}" in self.containers]))
        return out

    def highlighted(self, path: str) -> list[str]:
        """Children of ``path`` drawn as active."""
        node = self.containers[path]
        return [c for c in node.children if c in node.active]

    def dangling(self) -> list[str]:
        """Edges or initial states naming nothing the viewer drew: dot would add a stray node."""
        bad = []
        for node in self.containers.values():
            targets = set(node.children) | set(node.outcomes)
            for outcome, src, dst in node.edges:
                to = outcome if dst == "None" else dst
                if src not in node.children or to not in targets:
                    bad.append(f"{node.path}: {outcome} {src} -> {dst}")
            bad += [f"{node.path}: initial {s}" for s in node.initial if s not in node.children]
        return bad
