"""What a recording holds: duration, topics and their rates, gaps, truth (``streamest info``).

Read chunk by chunk, so a 26 h mission is summarised without holding it in memory.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..config.tables import ConfigError
from .mcap_io import Recording, RecordingError
from .schema import TRUTH_PREFIX

FRAMES_TOPIC = "/mss/frames"


def find_gaps(t_ns: np.ndarray, period_s: float, tolerance: float = 1.5) -> list[dict]:
    """The missing spans [start_s, end_s): where consecutive samples are over `tolerance` periods apart."""
    if len(t_ns) < 2:
        return []
    dt_s = np.diff(t_ns) * 1e-9
    idx = np.flatnonzero(dt_s > tolerance * period_s)
    return [{"start_s": round(float(t_ns[i]) * 1e-9 + period_s, 6), "end_s": round(float(t_ns[i + 1]) * 1e-9, 6),
             "duration_s": round(float(dt_s[i]) - period_s, 6),
             "missing_samples": int(round(dt_s[i] / period_s)) - 1} for i in idx]


class _TopicTally:
    """Running count, time range and gaps of one topic, fed chunk by chunk."""

    def __init__(self) -> None:
        self.samples = 0
        self.messages = 0
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.t_parts: list[np.ndarray] = []  # sample times (8 bytes each), for rates and gaps

    def add(self, t_ns: np.ndarray, messages: int, keep_times: bool) -> None:
        self.messages += messages
        if not len(t_ns):
            return
        self.samples += len(t_ns)
        lo, hi = int(t_ns.min()), int(t_ns.max())
        self.first_ns = lo if self.first_ns is None else min(self.first_ns, lo)
        self.last_ns = hi if self.last_ns is None else max(self.last_ns, hi)
        if keep_times:
            self.t_parts.append(np.asarray(t_ns, np.int64))

    def times(self) -> np.ndarray:
        if not self.t_parts:
            return np.zeros(0, np.int64)
        return np.sort(np.concatenate(self.t_parts), kind="stable")


def info(path: str | Path) -> dict:
    """Summary of a recording: frames, duration_s, topics {count, messages, rate_hz}, gaps, has_truth."""
    rec = Recording(path)
    tallies: dict[str, _TopicTally] = {}
    accel_names: tuple[str, ...] = ()
    for _chunk, msgs in rec.iter_raw():
        series, events = rec.decode_chunk(msgs)
        per_topic_msgs: dict[str, int] = {}
        for topic, _lt, _d in msgs:
            per_topic_msgs[topic] = per_topic_msgs.get(topic, 0) + 1
        for topic, s in series.items():
            if topic == FRAMES_TOPIC and s.accel_names:
                accel_names = s.accel_names
            tallies.setdefault(topic, _TopicTally()).add(s.t_ns, per_topic_msgs.get(topic, 0), keep_times=True)
        for topic, n in per_topic_msgs.items():
            if topic not in series:
                times = np.array([e.t_ns for e in events], np.int64) if rec.kind_of(topic) == "Event" else \
                    np.zeros(0, np.int64)
                tallies.setdefault(topic, _TopicTally()).add(times, n, keep_times=False)
    try:
        body = rec.body()
        fs = body.sample_rate_hz
    except (RecordingError, ConfigError):  # another ground segment may not write our body metadata
        body, fs = None, None
    frames = tallies.get(FRAMES_TOPIC, _TopicTally())
    t_frames = frames.times()
    if fs is None and len(t_frames) > 1:
        fs = 1.0 / float(np.median(np.diff(t_frames)) * 1e-9)
    duration_s = (frames.last_ns - frames.first_ns) * 1e-9 + 1.0 / fs if frames.samples and fs else 0.0
    gaps = find_gaps(t_frames, 1.0 / fs) if fs else []
    gap_s = sum(g["duration_s"] for g in gaps)
    topics = {}
    for topic in sorted(tallies):
        tl = tallies[topic]
        t = tl.times()
        if len(t) > 1 and rec.kind_of(topic) != "Event":
            rate = 1e9 / float(np.median(np.diff(t)))  # the nominal rate, unaffected by gaps
        else:
            rate = tl.samples / duration_s if duration_s > 0 else None
        topics[topic] = {"count": tl.samples, "messages": tl.messages,
                         "rate_hz": None if rate is None else round(rate, 4),
                         "kind": rec.kind_of(topic) or "unknown",
                         "truth": topic.startswith(TRUTH_PREFIX)}
    sim = rec.metadata("streamest.simulation") if "streamest.simulation" in rec.metadata_names else None
    out = {
        "path": str(rec.path),
        "complete": rec.complete,
        "recovery": None if rec.complete else rec.recovery_note(),
        "frames": frames.samples,
        "start_s": None if frames.first_ns is None else frames.first_ns * 1e-9,
        "end_s": None if frames.last_ns is None else frames.last_ns * 1e-9 + (1.0 / fs if fs else 0.0),
        "duration_s": round(duration_s, 6),
        "covered_s": round(duration_s - gap_s, 6),
        "sample_rate_hz": fs,
        "accelerometers": list(body.accel_names) if body else list(accel_names),
        "topics": topics,
        "gaps": gaps,
        "has_truth": rec.has_truth,
        "metadata": rec.metadata_names,
        "chunks": len(rec.chunks),
        "file_bytes": rec.path.stat().st_size,
    }
    if sim:
        out["simulation"] = {"scenario": sim.get("scenario"), "seed": sim.get("seed"),
                             "effects": sim.get("effects", {})}
    return out


def format_info(d: dict) -> str:
    """Human-readable text of an `info()` summary."""
    lines = [f"{d['path']}", f"  {'complete' if d['complete'] else 'TRUNCATED: ' + d['recovery']}",
             f"  frames      {d['frames']} at {d['sample_rate_hz']} Hz, duration {d['duration_s']:.1f} s "
             f"({d['duration_s'] / 3600:.2f} h), covered {d['covered_s']:.1f} s",
             f"  accels      {' '.join(d['accelerometers'])}",
             f"  truth       {'yes (simulation)' if d['has_truth'] else 'no'}",
             f"  file        {d['file_bytes'] / 1e6:.1f} MB in {d['chunks']} chunks",
             "  topics"]
    for topic, t in d["topics"].items():
        rate = "-" if t["rate_hz"] is None else f"{t['rate_hz']:.3f} Hz"
        lines.append(f"    {topic:<22} {t['kind']:<16} {t['count']:>9} samples in {t['messages']:>7} messages  {rate}")
    lines.append(f"  gaps        {len(d['gaps'])}")
    for g in d["gaps"][:20]:
        lines.append(f"    {g['start_s']:10.2f} s -> {g['end_s']:10.2f} s  ({g['duration_s']:.2f} s, "
                     f"{g['missing_samples']} frames missing)")
    if len(d["gaps"]) > 20:
        lines.append(f"    ... {len(d['gaps']) - 20} more")
    if "simulation" in d:
        s = d["simulation"]
        eff = ", ".join(s["effects"]) or "none"
        lines.append(f"  simulation  scenario {s['scenario']}, seed {s['seed']}, extra effects: {eff}")
    return "\n".join(lines)

