"""The terminal view: a text page of the monitor's snapshot, redrawn in place on a terminal."""

from __future__ import annotations

import time
from typing import Callable

from .session import Sink

_SHOW = ("rate_rad_s", "cm_m", "torque_N_m", "inertia_ratios", "accel_bias_m_s2", "accel_scale", "gyro_bias_rad_s")


class SnapshotSink(Sink):
    """Calls `view(snapshot)` at most every interval_s of wall time, and once at the end."""

    def __init__(self, view: Callable[[dict], None], interval_s: float = 0.5) -> None:
        self.view, self.interval_s = view, interval_s
        self._last = 0.0

    def tick(self, mon) -> None:
        now = time.monotonic()
        if now - self._last >= self.interval_s:
            self._last = now
            self.view(mon.snapshot())

    def close(self, mon) -> None:
        self.view(mon.snapshot())


def _behind(snap: dict, lk: dict) -> str:
    """How far the estimator runs behind the link: the receive queue's backlog (and what a full queue lost)."""
    b = snap.get("behind") or {}
    return (f"behind {b.get('seconds', 0.0):.1f} s ({b.get('datagrams', 0)} datagrams queued)"
            + (f", {lk['overflow']} dropped by a full queue" if lk.get("overflow") else ""))


def _fmt(v: float, s: float) -> str:
    return f"{v:+.4e} +- {s:.1e}"


def render(snap: dict) -> str:
    """The terminal page of a snapshot: estimates with 1-sigma, innovations, link, alarms."""
    lk = snap["link"]
    lines = [f"streamest monitor   t = {snap['t_s']:.1f} s   frames {snap['frames']}   "
             + ("LINK LOST" if snap["link_down"] else "link up"),
             f"link: received {lk['received']}  lost {lk['lost']}  dup {lk['duplicates']}  reordered {lk['reordered']}  "
             f"late {lk['late']}  bad crc {lk['bad_crc']}  bad sig {lk['bad_signature']}  truncated {lk['truncated']}  "
             f"unknown {lk['unknown']}  gaps {lk['gaps']}  reconnects {lk['reconnects']}"]
    lat = snap.get("latency", {})
    if lat.get("count"):
        lines.append(f"latency (packet -> estimate): p50 {lat['p50_ms']:.1f} ms  p99 {lat['p99_ms']:.1f} ms")
    lines.append(_behind(snap, lk))
    lines.append("")
    est = snap["estimates"]
    if not est:
        lines.append("waiting for the first second of frames ...")
    for name in _SHOW:
        if name not in est:
            continue
        e = est[name]
        lines.append(f"{name}:")
        row = []
        for n, v, s, ok in zip(e["names"], e["value"], e["sigma"], e["observed"]):
            row.append(f"  {n.split('.')[-1]:<8} {_fmt(v, s)}{'' if ok else ' (?)'}")
        for i in range(0, len(row), 3):
            lines.append("".join(f"{c:<40}" for c in row[i:i + 3]).rstrip())
    inn = snap.get("innovations") or {}
    if inn:
        lines.append("")
        lines.append(f"{'innovations over the window':<30}" + "".join(f"{n:>12}" for n in inn))
        lines.append(f"{'  NIS':<30}" + "".join(f"{v['nis']:>12.2f}" for v in inn.values()))
        lines.append(f"{'  accepted/rejected/withheld':<30}"
                     + "".join(f"{str(v['accepted']) + '/' + str(v['rejected']) + '/' + str(v['withheld']):>12}" for v in inn.values()))
    lines.append("")
    if snap["alarms"]:
        lines += [f"ALARM {k}: {v}" for k, v in snap["alarms"].items()]
    else:
        lines.append("no alarms")
    for note in snap.get("notes", [])[-3:]:
        lines.append(f"refused: {note}")
    lines.append("(?) = not yet observed (sigma above half its prior)")
    return "\n".join(lines)


def terminal_view(stream, tty: bool) -> Callable[[dict], None]:
    """A view that redraws the page in place on a terminal, or prints one status line otherwise."""
    def show(snap: dict) -> None:
        if tty:
            stream.write("\x1b[H\x1b[2J" + render(snap) + "\n")
        else:
            lk = snap["link"]
            stream.write(f"t {snap['t_s']:.1f} s frames {snap['frames']} received {lk['received']} passed {lk['frames']} "
                         f"lost {lk['lost']} {_behind(snap, lk)} "
                         f"alarms {','.join(snap['alarms']) or '-'}\n")
        stream.flush()
    return show


