"""``rosrun tms_bringup report <bag> [<bag> ...] [--out DIR]``: a run report from bags, no master.

For each bag (:func:`tms_bringup.bagdata.read_bag`) the report folder gets PNG figures and one
self-contained ``index.html`` (figures embedded as data URIs, and written beside it). The page
starts with a summary of every run of every bag (task, robot, outcome, sim and wall seconds,
real-time factor, path length, where the object ended), then per bag:

- a top-down map of the room: floor, furniture footprints, the VICON tracks of the robots, the
  wagon and the person, each robot's odometry (dashed) beside its VICON track;
- a timeline of every task run: a bar per subtask coloured by outcome, parallel subtasks on their
  own rows, the failure message where one failed;
- the snapshot frames of each run in order, captioned like the paper's Fig. 7/8: those of the
  camera that follows the acting robot (``follow/<robot>``) where the bag has them;
- a table per run (task, robot, outcome, durations, path length, message) with its emitted
  script, collapsed.

Durations say their clock: "sim" (the simulator's time, ROS time under it) or "wall". A run's
figures are the scheduler's own from its final status (:mod:`tms_bringup.metrics`).

Figures are drawn with matplotlib's Agg canvas directly (no pyplot, no display needed). All text
from a bag is HTML-escaped.
"""
from __future__ import annotations

import argparse
import base64
import bisect
import html
import io
import math
import re
import sys
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from tms_bringup.bagdata import BagError, BagRun, Snapshot, read_bag, repaired_name, salvage
from tms_bringup.metrics import (  # _checked: TypeError/ValueError for records it cannot walk
    UNFINISHED,
    RunSummary,
    _checked,
    run_summaries,
    vicon_until,
)

__all__ = ["OUTCOME_COLOURS", "build_report", "fmt_metres", "fmt_seconds", "main",
           "run_frames", "summary_rows"]

OUTCOME_COLOURS = {"succeeded": "#2e9d44", "aborted": "#d62728", "preempted": "#ff8c1a",
                   UNFINISHED: "#9a9a9a"}
_SIM_TIME_LIMIT = 1e8  # s; stamps below this are sim time (from 0), above it wall clock
_MATCH = 1e-6  # s; a snapshot belongs to the events with its stamp
_DPI = 110
_MSG_SHOWN = 70  # characters of a failure message drawn on the timeline
_TRACK_COLOURS = ["#1f77b4", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f"]
_CSS = """
body{font-family:sans-serif;margin:1.5em auto;max-width:72em;color:#222;line-height:1.35}
h1{font-size:1.6em}h2{border-bottom:2px solid #ccc;padding-bottom:.2em;margin-top:2em}
h3{margin-top:1.5em}table{border-collapse:collapse;margin:.5em 0}
td,th{border:1px solid #ccc;padding:.25em .6em;text-align:left;vertical-align:top}
th{background:#f2f2f2}img{max-width:100%}pre{background:#f7f7f7;padding:.6em;overflow-x:auto;
font-size:.85em;border:1px solid #ddd}.outcome{font-weight:bold;color:#fff;padding:0 .4em;
border-radius:3px}.warn{color:#a33}figure{margin:.5em 0}figcaption{font-size:.9em;color:#444}
ol.frames{columns:2;font-size:.9em}.num{text-align:right;font-variant-numeric:tabular-nums}
details>summary{cursor:pointer;color:#345}table.summary td,table.summary th{font-size:.92em}
"""
_FOLLOW = "follow/"  # frame_id prefix of the camera that follows a robot (tms_sim)


def _known(value: float | None) -> float | None:
    """``value`` as a finite float, or None (unknown, NaN, infinite, beyond float64)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        if value is None:
            return None
        raise TypeError(f"expected a number or None, got {type(value).__name__}")
    try:
        value = float(value)
    except OverflowError:
        return None
    return value if math.isfinite(value) else None


def fmt_seconds(value: float | None, clock: str = "") -> str:
    """A duration as the report prints it: ``'11.55 s sim'`` / ``'3.80 s wall'`` with its
    ``clock`` ('sim' or 'wall'; ``'11.55 s'`` without), '—' when unknown."""
    if clock not in ("", "sim", "wall"):
        raise ValueError(f"fmt_seconds: clock {clock!r}: use 'sim', 'wall' or ''")
    known = _known(value)
    if known is None:
        return "—"
    return f"{known:.2f} s" + (f" {clock}" if clock else "")


def _num(value: float | None, digits: int = 2) -> str:
    known = _known(value)
    return "—" if known is None else f"{known:.{digits}f}"


def fmt_metres(value: float | None) -> str:
    """A length as the report prints it: ``'2.15 m'`` ('—' when unknown)."""
    known = _known(value)
    return "—" if known is None else f"{known:.2f} m"


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


def _letter(i: int) -> str:
    """0 -> 'a', 25 -> 'z', 26 -> 'aa', ..."""
    out = ""
    i += 1
    while i:
        i, r = divmod(i - 1, 26)
        out = chr(ord("a") + r) + out
    return out


def _stem(path: Path) -> str:
    name = path.name
    for suffix in (".active", ".bag"):
        if name.endswith(suffix) and len(name) > len(suffix):
            name = name[:-len(suffix)]
    return name


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "bag"


def _origin(bag: BagRun) -> float:
    """Zero of the report's time axis: sim time is shown as is, wall clock from the bag start."""
    return 0.0 if bag.start < _SIM_TIME_LIMIT else bag.start


def _time_axis_label(bag: BagRun) -> str:
    return "sim time [s]" if _origin(bag) == 0.0 else "time since the bag started [s]"


def _clock(bag: BagRun) -> str:
    """The clock of the bag's stamps: 'sim' under the simulator, else 'wall'."""
    return "sim" if _origin(bag) == 0.0 else "wall"


# --- figures ------------------------------------------------------------------------------------

def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(width, height), dpi=_DPI)
    FigureCanvasAgg(fig)
    return fig


def _label(text: object, limit: int = 60) -> str:
    """``text`` as a figure shows it: literally (a task string's ``9001$oid ... $`` is not
    mathtext: ``$`` escaped), on one line, at most ``limit`` characters."""
    return _shorten(str(text), limit).replace("$", r"\$")


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI)
    return buf.getvalue()


def _rgba(value: object) -> tuple[float, float, float, float]:
    try:
        r, g, b, *rest = (float(v) for v in value)  # type: ignore[union-attr]
        a = rest[0] if rest else 1.0
        return tuple(min(max(c, 0.0), 1.0) for c in (r, g, b, a))  # type: ignore[return-value]
    except (TypeError, ValueError):
        return (0.6, 0.6, 0.6, 1.0)


def _footprint(x: float, y: float, yaw: float, sx: float, sy: float) -> list[tuple[float, float]]:
    c, s = math.cos(yaw), math.sin(yaw)
    return [(x + c * dx - s * dy, y + s * dx + c * dy)
            for dx, dy in ((-sx / 2, -sy / 2), (sx / 2, -sy / 2), (sx / 2, sy / 2),
                           (-sx / 2, sy / 2))]


def _decimate(track: Sequence[tuple[float, ...]], limit: int = 4000) -> list[tuple[float, ...]]:
    """At most ``limit`` samples for drawing (first and last kept)."""
    if len(track) <= limit:
        return list(track)
    step = math.ceil(len(track) / limit)
    out = list(track[::step])
    if out[-1] is not track[-1]:
        out.append(track[-1])
    return out


def map_figure(bag: BagRun) -> bytes | None:
    """Top-down map PNG (None when the bag has neither a world nor VICON tracks)."""
    world = bag.world or {}
    if not world and not bag.vicon:
        return None
    from matplotlib.patches import Polygon, Rectangle
    xs: list[float] = []
    ys: list[float] = []
    size = (world.get("room") or {}).get("size")
    try:
        rw, rh = float(size[0]), float(size[1])
    except (TypeError, ValueError, IndexError):
        rw = rh = None
    if rw is None:  # no room: the tracks' extent sets the figure's aspect
        pts = [p for track in bag.vicon.values() for p in track[::10]]
        dx = max(max(p[1] for p in pts) - min(p[1] for p in pts), 1.0) if pts else 1.0
        dy = max(max(p[2] for p in pts) - min(p[2] for p in pts), 1.0) if pts else 1.0
    else:
        dx, dy = max(rw, 0.1), max(rh, 0.1)
    fig = _figure(10.0, min(max(7.0 * dy / dx + 1.2, 3.5), 9.0))
    ax = fig.add_subplot(1, 1, 1)
    if rw is not None:
        ax.add_patch(Rectangle((0, 0), rw, rh, facecolor="#fbfaf5", edgecolor="#333",
                               linewidth=1.5, zorder=0))
        xs += [0.0, rw]
        ys += [0.0, rh]
    for f in world.get("furniture") or []:
        try:
            x, y, yaw = float(f["x"]), float(f["y"]), float(f.get("yaw", 0.0))
            sx, sy = float(f["size"][0]), float(f["size"][1])
        except (KeyError, TypeError, ValueError, IndexError):
            continue
        r, g, b, a = _rgba(f.get("rgba"))
        ax.add_patch(Polygon(_footprint(x, y, yaw, sx, sy), closed=True,
                             facecolor=(r, g, b, 0.55 * a), edgecolor=(r * 0.6, g * 0.6, b * 0.6),
                             linewidth=0.8, zorder=1))
        ax.text(x, y, _label(f.get("name", ""), 30), fontsize=6, ha="center", va="center",
                zorder=2,
                color="#222")
        xs.append(x)
        ys.append(y)
    robots = [str(r.get("name")) for r in world.get("robots") or [] if isinstance(r, dict)]
    subjects = sorted(bag.vicon, key=lambda s: (s not in robots, s))
    colours = {s: _TRACK_COLOURS[i % len(_TRACK_COLOURS)] for i, s in enumerate(subjects)}
    for subject in subjects:
        track = _decimate(bag.vicon[subject])
        if not track:
            continue
        tx, ty = [p[1] for p in track], [p[2] for p in track]
        is_robot = subject in robots
        ax.plot(tx, ty, color=colours[subject], linewidth=2.0 if is_robot else 1.2, zorder=4,
                label=_label(f"{subject} (VICON)", 40))
        ax.plot(tx[0], ty[0], "o", color=colours[subject], markersize=7, zorder=5,
                markeredgecolor="k")
        ax.plot(tx[-1], ty[-1], "s", color=colours[subject], markersize=7, zorder=5,
                markeredgecolor="k")
        xs += [min(tx), max(tx)]
        ys += [min(ty), max(ty)]
    for robot, track in sorted(bag.odom.items()):
        track = _decimate(track)
        if not track:
            continue
        colour = colours.get(robot, "#555")
        tx, ty = [p[1] for p in track], [p[2] for p in track]
        ax.plot(tx, ty, "--", color=colour, linewidth=1.2, alpha=0.9, zorder=3,
                label=_label(f"{robot} (odometry)", 40))
        xs += [min(tx), max(tx)]
        ys += [min(ty), max(ty)]
    # marker legend entries without data
    ax.plot([], [], "o", color="w", markeredgecolor="k", label="start")
    ax.plot([], [], "s", color="w", markeredgecolor="k", label="end")
    if xs:
        pad = 0.3
        ax.set_xlim(min(xs) - pad, max(xs) + pad)
        ax.set_ylim(min(ys) - pad, max(ys) + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    title = "room" if not world.get("world") else f"room {world.get('world')}"
    if world.get("scenario"):
        title += f" — scenario {world.get('scenario')}"
    ax.set_title(_label(title, 80))
    ax.grid(True, linewidth=0.3, alpha=0.5)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    fig.tight_layout()
    return _png(fig)


def _shorten(text: str, limit: int = _MSG_SHOWN) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit - 1] + "…"


@_checked
def timeline_figure(bag: BagRun, runs: Sequence[RunSummary]) -> bytes | None:
    """Timeline PNG of every run's subtasks (None without runs)."""
    if not runs:
        return None
    from matplotlib.patches import Patch, Rectangle
    origin = _origin(bag)
    total_rows = sum(r.rows for r in runs)
    fig = _figure(11.0, max(2.4, 1.1 + 0.42 * total_rows + 0.25 * len(runs)))
    ax = fig.add_subplot(1, 1, 1)
    y, ticks, tick_labels = 0.0, [], []
    t_min = min(r.start for r in runs) - origin
    t_max = max(r.end for r in runs) - origin
    span_all = max(t_max - t_min, 1e-3)
    x_range = span_all * 1.27  # the x limits below
    axes_inches = fig.get_figwidth() * 0.78  # about what tight_layout leaves the axes
    for run in runs:
        top = y
        ax.axhspan(top - 0.45, top + run.rows - 0.55, xmin=0, xmax=1, color="#f4f4f4", zorder=0)
        ax.add_patch(Rectangle((run.start - origin, top - 0.47), run.end - run.start,
                               run.rows - 0.06, facecolor="#e2e7ee", edgecolor="#8795a8",
                               linewidth=0.8, zorder=1))
        for sub in run.subtasks:
            row_y = top + sub.row
            left, width = sub.start - origin, max(sub.end - sub.start, span_all * 0.002)
            ax.barh(row_y, width, left=left, height=0.7,
                    color=OUTCOME_COLOURS.get(sub.outcome, "#9a9a9a"), edgecolor="#333",
                    linewidth=0.6, zorder=2)
            # inside the bar when it fits, else above it (beside it would cover the next bar)
            inches = width / x_range * axes_inches
            size = next((fs for fs in (7.0, 6.0) if len(sub.label) * fs * 0.6 / 72 < inches),
                        None)
            if size is not None:
                ax.text(left + width / 2, row_y, _label(sub.label), ha="center", va="center",
                        fontsize=size, color="white", zorder=3, clip_on=True)
            else:
                ax.text(left, row_y - 0.37, _label(sub.label), ha="left", va="bottom", fontsize=6,
                        zorder=3)
            if sub.outcome in ("aborted", "preempted") and sub.message:
                ax.text(left + width + span_all * 0.004, row_y + 0.33,
                        _label(sub.message, _MSG_SHOWN), ha="left", va="center", fontsize=6.5,
                        color="#a01010", zorder=3)
        ticks.append(top + (run.rows - 1) / 2)
        name = _label(f"run {run.run_id}: {run.task_name or run.task_id}")
        who = _label(run.robot or (str(run.robot_id) if run.robot_id else ""), 30)
        tick_labels.append(f"{name}\n{who} — {_label(run.outcome, 20)}")
        y = top + run.rows + 0.35
    ax.set_yticks(ticks)
    ax.set_yticklabels(tick_labels, fontsize=7.5)
    ax.set_ylim(y - 0.35 + 0.1, -0.9)  # first run on top
    ax.set_xlim(t_min - span_all * 0.02, t_max + span_all * 0.25)
    ax.set_xlabel(_time_axis_label(bag))
    ax.grid(True, axis="x", linewidth=0.3, alpha=0.6)
    ax.legend(handles=[Patch(color=c, label=o) for o, c in OUTCOME_COLOURS.items()],
              loc="lower right", fontsize=7, ncol=4, frameon=False,
              bbox_to_anchor=(1.0, 1.0))
    ax.set_title("task runs", loc="left")
    fig.tight_layout()
    return _png(fig)


@dataclass
class Frame:
    """One snapshot of a run with the events it shows."""

    snapshot: Snapshot
    what: list[str]  # e.g. ["move succeeded", "grasp started"]
    caption: str = ""
    file: str = ""


def _check(bag: object, run: object = None) -> None:
    if not isinstance(bag, BagRun):
        raise TypeError(f"bag: expected a BagRun (tms_bringup.bagdata.read_bag), got "
                        f"{type(bag).__name__}")
    if run is not None and not isinstance(run, RunSummary):
        raise TypeError(f"run: expected a RunSummary, got {type(run).__name__}")


def _pick_snapshot(shots: Sequence[Snapshot], robot: str) -> Snapshot | None:
    """Of the frames sharing a stamp: the one that follows ``robot``, else one of a fixed camera
    (never one that follows another robot)."""
    mine = next((s for s in shots if s.frame_id == _FOLLOW + robot), None) if robot else None
    return mine or next((s for s in shots if not s.frame_id.startswith(_FOLLOW)), None)


def run_frames(bag: BagRun, run: RunSummary) -> list[Frame]:
    """The run's snapshots in stamp order, each with the events that share its stamp: the frame
    of the camera that follows the run's robot where there is one (see :func:`_pick_snapshot`).
    TypeError unless ``bag`` is a BagRun and ``run`` a RunSummary."""
    _check(bag, run)
    shots = sorted(bag.snapshots, key=lambda s: s.stamp)
    stamps = [s.stamp for s in shots]
    groups: dict[float, list[str]] = {}
    for ev in bag.events:
        if ev.run_id == run.run_id:
            groups.setdefault(ev.stamp, []).append(f"{ev.label} {ev.event}")
    frames: list[Frame] = []
    origin = _origin(bag)
    for stamp in sorted(groups):
        lo = bisect.bisect_left(stamps, stamp - _MATCH)
        hi = bisect.bisect_right(stamps, stamp + _MATCH)
        shot = _pick_snapshot(shots[lo:hi], run.robot)
        if shot is not None:
            frames.append(Frame(shot, groups[stamp]))
    for n, frame in enumerate(frames):
        frame.caption = (f"({_letter(n)}) {', '.join(frame.what)} — "
                         f"t = {frame.snapshot.stamp - origin:.1f} s {_clock(bag)}")
    return frames


def _decode(snapshot: Snapshot):
    import matplotlib.image as mpimg
    fmt = (snapshot.format.split(";")[0].strip().lower() or "png")
    fmt = {"jpg": "jpeg"}.get(fmt, fmt)
    return mpimg.imread(io.BytesIO(snapshot.data), format=fmt)


def frames_figure(frames: Sequence[Frame], title: str) -> tuple[bytes | None, list[str]]:
    """A sheet of the frames with their captions; also returns what could not be decoded."""
    if not frames:
        return None, []
    cols = min(3, len(frames))
    rows = math.ceil(len(frames) / cols)
    fig = _figure(4.0 * cols, 3.1 * rows + 0.4)
    problems = []
    for i, frame in enumerate(frames):
        ax = fig.add_subplot(rows, cols, i + 1)
        ax.set_axis_off()
        try:
            ax.imshow(_decode(frame.snapshot))
        except Exception as exc:  # a bad image must not stop the report
            ax.text(0.5, 0.5, "frame could not be decoded", ha="center", va="center",
                    transform=ax.transAxes, fontsize=8)
            problems.append(f"{frame.caption}: {type(exc).__name__}: {exc}")
        caption = "\n".join(textwrap.wrap(frame.caption, 58)[:3]).replace("$", r"\$")
        ax.set_title(caption, fontsize=8, y=-0.16,
                     va="top")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _png(fig), problems


# --- HTML ---------------------------------------------------------------------------------------

def _img(data: bytes, alt: str, mime: str = "image/png") -> str:
    return (f'<img alt="{_e(alt)}" src="data:{mime};base64,'
            f'{base64.b64encode(data).decode("ascii")}">')


def _outcome(outcome: str) -> str:
    colour = OUTCOME_COLOURS.get(outcome, "#9a9a9a")
    return f'<span class="outcome" style="background:{colour}">{_e(outcome)}</span>'


class _Files:
    """Names figure files in the report folder, never twice the same."""

    def __init__(self, out: Path) -> None:
        self.out, self.used = out, set()

    def write(self, name: str, data: bytes) -> str:
        base, dot, ext = name.rpartition(".")
        candidate, n = name, 2
        while candidate in self.used:
            candidate, n = f"{base}_{n}{dot}{ext}", n + 1
        self.used.add(candidate)
        path = self.out / candidate
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        return candidate


def _bag_summary(bag: BagRun, runs: Sequence[RunSummary]) -> list[str]:
    origin = _origin(bag)
    try:
        size = f"{bag.path.stat().st_size / 1e6:.1f} MB"
    except OSError:
        size = "?"
    total = sum(bag.counts.values())
    out = ["<table>",
           f"<tr><th>file</th><td>{_e(bag.path)}</td></tr>",
           f"<tr><th>size</th><td>{_e(size)}</td></tr>",
           f"<tr><th>recorded</th><td>{bag.start - origin:.2f} s – {bag.end - origin:.2f} s "
           f"({_e(_time_axis_label(bag).split(' [')[0])}), "
           f"{fmt_seconds(bag.duration, _clock(bag))}</td></tr>",
           f"<tr><th>messages</th><td>{total} on {len(bag.counts)} topics</td></tr>",
           f"<tr><th>task runs</th><td>{len(runs)}; requests {len(bag.request_events)}, "
           f"rp_cmd calls {len(bag.rp_events)}, DB writes {len(bag.db_writes)}, "
           f"snapshots {len(bag.snapshots)}</td></tr>"]
    if bag.world:
        desc = " — ".join(str(bag.world.get(k)) for k in ("world", "scenario", "description")
                          if bag.world.get(k))
        out.append(f"<tr><th>world</th><td>{_e(desc)}</td></tr>")
    out.append("</table>")
    if bag.sim_status is not None:
        in_bag = vicon_until(bag.vicon, bag.sim_status.sim_time)
        total = bag.vicon_counts
        out.append("<h3>VICON messages: published by the simulator bridge and in the bag</h3>")
        out.append("<table><tr><th>subject</th><th>published</th><th>in bag</th>"
                   "<th>missing</th><th>in bag after that status</th></tr>")
        for subject, published in bag.sim_status.vicon_published.items():
            have = in_bag.get(subject, 0)
            out.append(f"<tr><td>{_e(subject)}</td><td class=num>{published}</td>"
                       f"<td class=num>{have}</td><td class=num>{published - have}</td>"
                       f"<td class=num>{total.get(subject, 0) - have}</td></tr>")
        out.append(f"</table><p>published: the bridge's count in its last status, at "
                   f"{bag.sim_status.stamp - origin:.2f} s; in bag: the messages stamped before "
                   "that instant.</p>")
    rows = "".join(f"<tr><td>{_e(t)}</td><td>{_e(bag.types.get(t, ''))}</td>"
                   f"<td class=num>{n}</td></tr>" for t, n in sorted(bag.counts.items()))
    out.append(f"<details><summary>messages per topic</summary><table><tr><th>topic</th>"
               f"<th>type</th><th>messages</th></tr>{rows}</table></details>")
    if bag.warnings:
        out.append("<ul class=warn>" + "".join(f"<li>{_e(w)}</li>" for w in bag.warnings)
                   + "</ul>")
    return out


def _run_durations(run: RunSummary) -> str:
    """'59.63 s sim, 19.55 s wall (3.05x real time)' / '3.20 s wall'."""
    if not run.sim_time:
        return fmt_seconds(run.wall_duration if run.wall_duration is not None
                           else run.duration, "wall")
    text = fmt_seconds(run.duration, "sim")
    if run.wall_duration is not None:
        text += f", {fmt_seconds(run.wall_duration, 'wall')}"
        if run.real_time_factor is not None:
            text += f" ({run.real_time_factor:.2f}x real time)"
    return text


def _run_table(bag: BagRun, run: RunSummary, anchor: str) -> list[str]:
    origin, clock = _origin(bag), _clock(bag)
    task = f"{run.task_id} {run.task_name}".strip()
    robot = f"{run.robot} ({run.robot_id})" if run.robot else str(run.robot_id)
    out = ["<table>",
           f"<tr><th>task</th><td>{_e(task)}</td></tr>",
           f"<tr><th>robot</th><td>{_e(robot)}</td></tr>",
           f"<tr><th>outcome</th><td>{_outcome(run.outcome)}</td></tr>",
           f"<tr><th>start – end</th><td>{run.start - origin:.2f} s – "
           f"{run.end - origin:.2f} s {clock}</td></tr>",
           f"<tr><th>duration</th><td>{_e(_run_durations(run))}</td></tr>",
           f"<tr><th>path length (VICON)</th><td>{_e(fmt_metres(run.path_length))}</td></tr>",
           f"<tr><th>object at the end</th><td>{_e(run.object_end or '—')}</td></tr>",
           f"<tr><th>message</th><td>{_e(run.message)}</td></tr>",
           "</table>"]
    if run.subtasks:
        out.append(f"<table><tr><th>row</th><th>subtask</th><th>id</th><th>start</th>"
                   f"<th>end</th><th>{clock} s</th>"
                   + ("<th>wall s</th>" if clock == "sim" else "")
                   + "<th>outcome</th><th>message</th></tr>")
        for sub in run.subtasks:
            wall = f"<td class=num>{_num(sub.wall_duration)}</td>" if clock == "sim" else ""
            out.append(f"<tr><td class=num>{sub.row}</td><td>{_e(sub.label)}</td>"
                       f"<td>{sub.subtask_id}</td><td class=num>{sub.start - origin:.2f} s</td>"
                       f"<td class=num>{sub.end - origin:.2f} s</td>"
                       f"<td class=num>{_num(sub.duration)}</td>{wall}"
                       f"<td>{_outcome(sub.outcome)}</td><td>{_e(sub.message)}</td></tr>")
        out.append("</table>")
    script = bag.scripts.get(run.run_id)
    if script is not None:
        where = f" (written to {_e(script.path)})" if script.path else ""
        lines = script.text.count("\n") + (0 if script.text.endswith("\n") else 1)
        out.append(f"<p>task string <code>{_e(script.rpn)}</code></p>"
                   f'<details id="{anchor}-script"><summary>emitted SMACH script, {lines} '
                   f"lines{where}</summary><pre>{_e(script.text)}</pre></details>")
    else:
        out.append("<p>no emitted script in the bag for this run.</p>")
    return out


def summary_rows(bag: BagRun) -> list[RunSummary]:
    """Every run of the bag, with its object's end (see metrics.run_summaries). TypeError
    unless ``bag`` is a BagRun (``read_bag``)."""
    _check(bag)
    return run_summaries(bag.statuses, bag.events, bag.vicon, bag.world, until=bag.end,
                         requests=bag.request_events, objects=bag.objects,
                         db_writes=bag.db_writes)


def _summary_table(sections: Sequence[tuple[str, BagRun, list[RunSummary]]],
                   many: bool) -> list[str]:
    """One row per run of every bag, linked to its section."""
    rows = [(anchor, bag, run) for anchor, bag, runs in sections for run in runs]
    if not rows:
        return ["<p>no task runs in the bag(s).</p>"]
    head = ("<tr>" + ("<th>bag</th>" if many else "") + "<th>run</th><th>task</th><th>robot</th>"
            "<th>outcome</th><th>sim s</th><th>wall s</th><th>real-time factor</th>"
            "<th>path m</th><th>where the object ended</th></tr>")
    out = ['<table class="summary" id="summary">', head]
    for anchor, bag, run in rows:
        sim = run.duration if run.sim_time else None
        wall = run.wall_duration if run.wall_duration is not None or run.sim_time \
            else run.duration
        rtf = run.real_time_factor
        robot = run.robot or (str(run.robot_id) if run.robot_id else "—")
        out.append(
            "<tr>" + (f"<td>{_e(bag.path.name)}</td>" if many else "")
            + f'<td class=num><a href="#{anchor}-run{run.run_id}">{run.run_id}</a></td>'
            f"<td>{_e(f'{run.task_id} {run.task_name}'.strip())}</td><td>{_e(robot)}</td>"
            f"<td>{_outcome(run.outcome)}</td><td class=num>{_num(sim)}</td>"
            f"<td class=num>{_num(wall)}</td><td class=num>{_num(rtf)}</td>"
            f"<td class=num>{_num(run.path_length)}</td><td>{_e(run.object_end or '—')}</td>"
            "</tr>")
    out.append("</table>")
    out.append("<p>sim s: the run's simulated time from running to its end; wall s: the same "
               "on the wall clock; both as the task scheduler reported them in the run's final "
               "status (what <code>rosrun tms_ur history</code> shows). A bag from before the "
               "status carried them: the span of the status stamps, no wall figure. "
               "real-time factor = sim s / wall s. path m: the robot's VICON track over the "
               "run. where the object ended: the simulator's object states right after the "
               "run, else the database's last write.</p>")
    return out


def _section(bag: BagRun, anchor: str, runs: list[RunSummary], files: _Files,
             many: bool) -> str:
    """The HTML of one bag's section; writes its figures."""
    prefix = _safe(_stem(bag.path))
    parts = [f'<h2 id="{anchor}">{_e(bag.path.name)}</h2>' if many
             else f'<h2 id="{anchor}">bag</h2>']
    parts += _bag_summary(bag, runs)
    map_png = map_figure(bag)
    if map_png is not None:
        name = files.write(f"{prefix}_map.png", map_png)
        parts += ["<h3>map</h3>", f"<figure>{_img(map_png, 'map of the room')}<figcaption>"
                  "VICON tracks (solid; ○ start, □ end) and odometry placed in the world frame "
                  f"(dashed); furniture footprints as placed by the scenario. File: "
                  f"{_e(name)}</figcaption></figure>"]
    else:
        parts.append("<p>no map: the bag has no world description and no VICON tracks "
                     "(recorded without the simulator).</p>")
    timeline_png = timeline_figure(bag, runs)
    if timeline_png is not None:
        name = files.write(f"{prefix}_timeline.png", timeline_png)
        parts += ["<h3>timeline</h3>", f"<figure>{_img(timeline_png, 'timeline of the runs')}"
                  "<figcaption>one bar per subtask from its start to its end, coloured by "
                  "outcome; parallel subtasks on their own rows; the box behind a run's bars "
                  f"spans it from running to its final state. File: {_e(name)}</figcaption>"
                  "</figure>"]
    else:
        parts.append("<p>no task runs in this bag.</p>")
    for run in runs:
        title = f"run {run.run_id}: {run.task_name or run.task_id}"
        parts.append(f'<h3 id="{anchor}-run{run.run_id}">{_e(title)} '
                     f"{_outcome(run.outcome)}</h3>")
        parts += _run_table(bag, run, f"{anchor}-run{run.run_id}")
        frames = run_frames(bag, run)
        if frames:
            sheet, problems = frames_figure(frames, title)
            links = []
            for n, frame in enumerate(frames):
                ext = _safe(frame.snapshot.format.split(";")[0].strip().lower()) or "png"
                frame.file = files.write(f"frames/{prefix}_run{run.run_id}_{_letter(n)}.{ext}",
                                         frame.snapshot.data)
                links.append(f'<li><a href="{_e(frame.file)}">{_e(frame.caption)}</a></li>')
            name = files.write(f"{prefix}_frames_run{run.run_id}.png", sheet)
            parts += [f"<figure>{_img(sheet, 'snapshots of ' + title)}<figcaption>"
                      f"frames at the subtask events of {_e(title)} (file {_e(name)}):"
                      f"</figcaption></figure><ol class=frames>{''.join(links)}</ol>"]
            if problems:
                parts.append("<ul class=warn>" + "".join(f"<li>{_e(p)}</li>" for p in problems)
                             + "</ul>")
        elif bag.snapshots or bag.has_sim:
            parts.append("<p>no snapshot frames for this run.</p>")
    return "\n".join(parts)


def build_report(bags: Sequence[Path | str | BagRun], out_dir: Path | str | None = None) -> Path:
    """Write the report folder of ``bags`` (paths, or bags already read with ``read_bag``;
    default ``<first bag stem>_report/`` beside the first bag) and return its index.html.
    BagError for a bag that cannot be read."""
    if not bags:
        raise BagError("no bag given", kind="missing")
    # every bag read before anything is written
    data = [b if isinstance(b, BagRun) else read_bag(b) for b in bags]
    paths = [b.path for b in data]
    out = Path(out_dir) if out_dir is not None else (
        paths[0].parent / f"{_stem(paths[0])}_report")
    out.mkdir(parents=True, exist_ok=True)
    files = _Files(out)
    many = len(data) > 1
    runs = [(f"bag{i + 1}", bag, summary_rows(bag)) for i, bag in enumerate(data)]
    sections = [_section(bag, anchor, rows, files, many) for anchor, bag, rows in runs]
    title = "ROS-TMS run report — " + ", ".join(p.name for p in paths)
    nav = ""
    if many:
        nav = "<ol>" + "".join(f'<li><a href="#{a}">{_e(b.path.name)}</a></li>'
                               for a, b, _ in runs) + "</ol>"
    summary = "\n".join(["<h2>runs</h2>", *_summary_table(runs, many)])
    page = (f"<!DOCTYPE html>\n<html lang=en><head><meta charset=utf-8>"
            f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>\n"
            f"<h1>{_e(title)}</h1>\n{summary}\n{nav}\n" + "\n".join(sections)
            + "\n<p style='color:#777;font-size:.8em'>made by rosrun tms_bringup report "
            "from the bag(s) alone (rosbags, no ROS master).</p></body></html>\n")
    index = out / "index.html"
    index.write_text(page, encoding="utf-8")
    return index


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rosrun tms_bringup report",
        description="Write a run report (HTML page with a map, a timeline, snapshot frames and "
                    "a table per task run) from ROS 1 bags of ROS-TMS runs. Needs no ROS master.")
    p.add_argument("bags", nargs="+", type=Path, metavar="BAG",
                   help="bag file(s); several give one page with a section per bag")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="report folder (default: <first bag stem>_report/ beside the first bag)")
    p.add_argument("--repair", action="store_true",
                   help="a truncated, unindexed (.bag.active) or damaged bag: recover what it "
                        "still holds into <stem>.repaired.bag beside it and report that")
    return p


def read_or_repair(path: Path, repair: bool) -> tuple[BagRun, str]:
    """``read_bag(path)``; with ``repair``, a bag ``salvage`` can help is recovered into
    ``repaired_name(path)`` and that is read. Returns the run and a note ('' if not repaired).
    BagError (the original problem) otherwise."""
    try:
        return read_bag(path), ""
    except BagError as exc:
        if not (repair and exc.repairable):
            raise
        out = repaired_name(path)
        try:
            done = salvage(path, out)
        except BagError as err:  # e.g. the folder is not writable
            raise BagError(f"{path}: {exc.problem}; --repair failed: {err.problem}",
                           kind=exc.kind, path=path) from None
        return read_bag(out), f"{path}: {exc.problem}; {done.summary()}"


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry: prints ``report: <index.html>``; 2 with one line per unusable bag."""
    args = build_parser().parse_args(argv)
    runs, bad = [], 0
    for path in args.bags:
        try:
            run, note = read_or_repair(path, args.repair)
        except BagError as exc:
            print(f"report: {exc}", file=sys.stderr)
            bad += 1
            continue
        if note:
            print(f"report: {note}")
        runs.append(run)
    if bad:
        return 2
    try:
        index = build_report(runs, args.out)
    except BagError as exc:
        print(f"report: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        where = exc.filename or args.out or "the report folder"
        print(f"report: cannot write {where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"report: {index}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
