"""The monitor's settings (config/monitor.toml): link handling, alarm thresholds, publishing."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..config.builtin import builtin_path
from ..config.tables import Table


@dataclass(frozen=True)
class MonitorSettings:
    """Link handling and alarm thresholds; units in the names (s: seconds)."""

    reorder_window_s: float = 0.5
    gap_s: float = 2.0
    link_loss_s: float = 2.0
    idle_flush_s: float = 0.3
    receive_buffer_MB: float = 32.0
    loss_fraction: float = 0.02
    window_s: float = 30.0
    rejected_per_window: int = 5
    saturated_per_window: int = 3
    nis_probability: float = 0.999
    drift_sigma: float = 5.0
    settled_fraction: float = 0.5
    history_samples: int = 3600
    view_interval_s: float = 0.5
    source: str = "built-in"


def load_settings(path: str | Path | None = None) -> MonitorSettings:
    """Read monitor settings; None reads the built-in config/monitor.toml. Unknown keys are refused."""
    t = Table.load(path if path is not None else builtin_path("monitor.toml"))
    link, al, pub = t.table("link"), t.table("alarms"), t.table("publish")
    s = MonitorSettings(
        reorder_window_s=link.float("reorder_window_s", min=0.0), gap_s=link.float("gap_s", min=0.0),
        link_loss_s=link.float("link_loss_s", min=0.0), idle_flush_s=link.float("idle_flush_s", min=0.0),
        receive_buffer_MB=link.float("receive_buffer_MB", 32.0, min=0.01),
        loss_fraction=al.float("loss_fraction", min=0.0), window_s=al.float("window_s", min=1.0),
        rejected_per_window=al.int("rejected_per_window", min=0), saturated_per_window=al.int("saturated_per_window", min=0),
        nis_probability=al.float("nis_probability", min=0.5), drift_sigma=al.float("drift_sigma", min=0.0),
        settled_fraction=al.float("settled_fraction", min=0.0),
        history_samples=pub.int("history_samples", min=10), view_interval_s=pub.float("view_interval_s", min=0.05),
        source=t.source)
    for x in (link, al, pub, t):
        x.finish()
    return s
