"""From a bound task tree to a standalone SMACH script (the paper's step 4, as text).

The script builds exactly the machine :func:`tms_ts.builder.build` builds (same layout from
:func:`tms_ts.builder.plan`, same containers from :mod:`tms_ts.containers`, ``ServiceState``
from :mod:`tms_ts.service_state`); run as ``__main__`` it executes the task once against
``rp_cmd``, prints the outcome and exits 0 on success, 1 otherwise.

Safety: the code is generated from parsed values, never by pasting input text into it. Every
value written into the code is a number (``int()`` / ``float()`` of a parsed value, printed by
:func:`literal_number`), a label made of identifier characters written with ``repr``, or a
``repr``'d string constant (TASK_NAME, TASK_STRING with its whitespace normalised, SERVICE);
text from the database reaches a comment only after it is reduced to the characters
``A-Za-z0-9_.,:;$+|= -``. Trees over :data:`tms_ts.rpn.LIMITS` are refused (by
:func:`tms_ts.builder.plan`).

Containers are built one after another, children first, each in its own flat ``with`` block, so
any nesting depth compiles (Python allows only 20 statically nested blocks).
"""
from __future__ import annotations

import math
import re

from tms_ts import clocks
from tms_ts.builder import INT32_MAX, Block, plan, series_transitions
from tms_ts.rpn import Node, Subtask, format_number, to_rpn

__all__ = ["emit", "literal_number"]

_INDENT = " " * 8  # inside `def build():` and a `with` block
_CONT = " " * 12
MAX_LINE = 100


def literal_number(value: float) -> str:
    """A number as a Python literal: integral values as ints (7001), others with repr; the
    literal evaluates to exactly ``value`` (even -0.0). TypeError for a non-number."""
    value = clocks.real(value, "literal_number: value")
    if not math.isfinite(value):
        raise ValueError(f"{value!r} is not a finite number")
    if value == 0 and math.copysign(1.0, value) < 0:
        return "-0.0"
    return format_number(value)


def _comment_text(text: str, limit: int) -> str:
    """``text`` reduced to characters that are harmless in a one-line comment."""
    text = re.sub(r"[^A-Za-z0-9_.,:;$+|= -]+", "?", " ".join(str(text).split()))
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _wrap(items: list[str], indent: str, width: int = MAX_LINE) -> list[str]:
    """``items`` joined with ', ' into lines of at most ``width`` characters."""
    lines: list[str] = []
    line = ""
    for item in items:
        if line and len(indent) + len(line) + len(item) + 3 > width:  # ", " and ","
            lines.append(indent + line + ",")
            line = item
        else:
            line = f"{line}, {item}" if line else item
    lines.append(indent + line)
    return lines


def _chunks(text: str, size: int = 70) -> list[str]:
    """``text`` cut at spaces into pieces of about ``size`` characters (spaces kept)."""
    pieces, start = [], 0
    while len(text) - start > size:
        cut = text.rfind(" ", start + 1, start + size)
        cut = start + size if cut <= start else cut
        pieces.append(text[start:cut])
        start = cut
    pieces.append(text[start:])
    return pieces


def _constant(name: str, text: str) -> str:
    """``NAME = 'text'`` as a safe literal, split over lines when long."""
    one = f"{name} = {text!r}"
    if len(one) <= MAX_LINE:
        return one
    return "\n".join([f"{name} = ("] + [f"    {p!r}" for p in _chunks(text)] + [")"])


def _list_constant(name: str, items: list[str]) -> str:
    one = f"{name} = [{', '.join(items)}]"
    if len(one) <= MAX_LINE:
        return one
    return "\n".join([f"{name} = ["] + _wrap(items, "    ") + ["]"])


def _transitions(trans: dict[str, str]) -> str:
    # the paper's spelling: {'succeeded':'grasp'}
    return "{" + ", ".join(f"{k!r}:{v!r}" for k, v in trans.items()) + "}"


def _leaf_call(leaf: Subtask, robot_id: int, service_name: str, indent: str) -> list[str]:
    """The paper's ``ServiceState(...)`` expression, broken over lines only when too long."""
    args = [literal_number(a) for a in leaf.args]
    head = f"ServiceState({service_name!r}, rp_cmd,"
    # int(): only the number itself reaches the code, whatever int subclass came in
    call = f"request = rp_cmdRequest({int(leaf.subtask_id)}, {int(robot_id)}, ["
    one = f"{indent}{head} {call}{', '.join(args)}]))"
    if len(one) + 1 <= MAX_LINE:  # +1 for the ',' or ')' that follows
        return [one]
    more = indent + "    "
    two = f"{more}{call}{', '.join(args)}]))"
    if len(two) + 1 <= MAX_LINE:
        return [indent + head, two]
    wrapped = _wrap(args, more + "    ", MAX_LINE - 4)  # room for ']))' and ',' or ')'
    wrapped[-1] += "]))"
    return [indent + head, more + call, *wrapped]


def _block_code(block: Block, var: str, names: dict[int, str], robot_id: int,
                service_name: str) -> list[str]:
    ctor = "parallel" if block.parallel else "series"
    lines = [f"    {var} = containers.{ctor}()", f"    with {var}:"]
    order = [label for label, _ in block.children]
    for i, (label, child) in enumerate(block.children):
        state = (_leaf_call(child, robot_id, service_name, _CONT) if isinstance(child, Subtask)
                 else [_CONT + names[id(child)]])
        if block.parallel:
            lines.append(f"{_INDENT}smach.Concurrence.add({label!r},")
            lines.extend(state)
            lines[-1] += ")"
        else:
            lines.append(f"{_INDENT}smach.StateMachine.add({label!r},")
            lines.extend(state)
            lines[-1] += ","
            lines.append(f"{_CONT}transitions={_transitions(series_transitions(order, i))})")
    return lines


_HEADER = '''\
#!/usr/bin/env python3
# SMACH script of ROS-TMS task {task}
# for robot {robot}, generated by tms_ts.emitter.
# Task string: {rpn}
# Needs a ROS master and an rp_cmd server. Run it to execute the task once: it prints the
# outcome and exits 0 when the task succeeded, 1 otherwise.
"""A ROS-TMS task as a SMACH state machine of rp_cmd ServiceStates (generated; do not edit)."""
import argparse
import functools
import math
import sys

import rospy
from tms_msg_rp.srv import rp_cmd, rp_cmdRequest
from tms_ts import containers
from tms_ts.service_state import ServiceState as _ServiceState
from tms_ts.smach_compat import route_smach_logs_to_rospy, smach

TASK_ID = {task_id}
{task_name}
{rpn_literal}
ROBOT_ID = {robot}
{service}
{labels}


def build(wait_timeout=5.0, call_timeout=60.0, observer=None):
    """The task's state machine (the structure tms_ts.builder.build() makes)."""
    ServiceState = functools.partial(_ServiceState, wait_timeout=wait_timeout,
                                     call_timeout=call_timeout, observer=observer)

'''

_FOOTER = '''\
    _label_leaves(sm)
    return sm


def _label_leaves(sm):
    """Tell each ServiceState its label in the machine (its log lines and observer use it)."""
    todo = [sm]
    while todo:
        for label, state in todo.pop().get_children().items():
            if isinstance(state, smach.Container):
                todo.append(state)
            else:
                state.label = label


def _seconds(text):
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number of seconds")
    return value


def main(argv=None):
    """Execute the task once; 0 when it succeeded, 1 otherwise."""
    parser = argparse.ArgumentParser(description=f"ROS-TMS task {TASK_ID} ({TASK_NAME}) "
                                     f"for robot {ROBOT_ID}: {TASK_STRING}")
    parser.add_argument("--wait-timeout", type=_seconds, default=5.0,
                        help="seconds to wait for the service to appear (default 5)")
    parser.add_argument("--call-timeout", type=_seconds, default=60.0,
                        help="seconds one subtask call may take (default 60)")
    args = parser.parse_args(rospy.myargv(sys.argv)[1:] if argv is None else argv)
    rospy.init_node("tms_ts_task_script", anonymous=True)
    route_smach_logs_to_rospy(info_as_debug=True)
    smach.set_shutdown_check(rospy.is_shutdown)
    sm = build(args.wait_timeout, args.call_timeout)
    rospy.on_shutdown(sm.request_preempt)  # Ctrl-C ends a call in flight
    outcome = sm.execute()
    print(outcome)
    return 0 if outcome == "succeeded" else 1


if __name__ == "__main__":
    sys.exit(main())
'''


def emit(tree: Node, robot_id: int, names: dict[int, str], *, task_id: int | None = None,
         task_name: str = "", rpn: str = "", service_name: str = "rp_cmd") -> str:
    """The Python source of a standalone SMACH script running the bound ``tree``.

    Raises :class:`~tms_ts.rpn.RpnError` for unbound placeholders or bad ids (as
    :func:`~tms_ts.builder.build` does), ValueError for a bad robot or task id and TypeError
    for ``names`` that is not a mapping.
    """
    if isinstance(robot_id, bool) or not isinstance(robot_id, int) or not (
            0 <= robot_id <= INT32_MAX):
        raise ValueError(f"robot_id {robot_id!r} is not a valid id")
    if task_id is not None and (isinstance(task_id, bool) or not isinstance(task_id, int)):
        raise ValueError(f"task_id {task_id!r} is not an integer")
    if not isinstance(service_name, str) or not service_name:
        raise ValueError(f"service_name {service_name!r} is not a service name")
    robot_id = int(robot_id)
    task_id = int(task_id) if task_id is not None else None
    layout = plan(tree, names)
    text = rpn if isinstance(rpn, str) and rpn.strip() else to_rpn(tree)
    task = f"{task_id}" if task_id is not None else "(no id)"
    if task_name:
        task += f" {_comment_text(task_name, 60)}"
    out = [_HEADER.format(
        task=task, robot=robot_id, rpn=_comment_text(text, MAX_LINE - len("# Task string: ")),
        task_id=task_id if task_id is not None else "None",
        task_name=_constant("TASK_NAME", str(task_name)),
        rpn_literal=_constant("TASK_STRING", " ".join(text.split())),
        service=_constant("SERVICE", service_name),
        labels=_list_constant("LABELS", [repr(label) for label in layout.labels]))]
    var: dict[int, str] = {}
    for index, block in enumerate(layout.blocks):
        var[id(block)] = "sm" if index == 0 else f"{'par' if block.parallel else 'seq'}_{index}"
    body: list[str] = []
    for block in reversed(layout.blocks):  # children before parents
        body.extend(_block_code(block, var[id(block)], var, robot_id, service_name))
    out.append("\n".join(body))
    out.append("\n")
    out.append(_FOOTER)
    return "".join(out)

