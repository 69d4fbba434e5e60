"""The live recording: the telemetry as passed to the estimator, and the estimates, written to
MCAP incrementally; a chunk is closed at least every `flush_s` of wall time, so a monitor killed
at any moment loses about that much, and the reader recovers the rest of the file.

A file already at the path (replaced on purpose, with --force) is never truncated: the recording
goes to NAME.partial-PID.mcap beside it and replaces it only when closed with telemetry in it; a
monitor killed before that leaves both. A monitor that heard nothing leaves no file (a new one is
removed; an old one stays as it was)."""

from __future__ import annotations

import time
from pathlib import Path

from ..ekf.output import write_metadata
from ..telemetry.frames import Series, Telemetry
from ..telemetry.mcap_io import RecordingWriter


class LiveRecorder:
    """Writes what the monitor receives and estimates; `tick()` closes the chunk when it is due."""

    def __init__(self, path: str | Path, flush_s: float = 0.5) -> None:
        self.path = Path(path)
        self.w = RecordingWriter(self.path, flush_interval_s=flush_s, atomic=self.path.exists())
        self.flush_s = flush_s
        self._dirty_since: float | None = None
        self._meta = False

    def metadata(self, body, model, link: str) -> None:
        """Body and filter model (so that `streamest replay` can read the file), and where it came from."""
        if not self._meta:
            write_metadata(body, model, self.w)
            self.w.add_metadata("streamest.monitor", {"link": link, "started_unix_s": f"{time.time():.3f}"})
            self._meta = True

    def telemetry(self, tel: Telemetry) -> None:
        """Telemetry as passed on to the estimator."""
        self.w.write_span({"/mss/frames": tel.frames, "/mss/housekeeping": tel.housekeeping}, tel.events)
        self._touch()

    def series(self, by_topic: dict[str, Series]) -> None:
        """Estimate samples (one message each, as replay writes them)."""
        for topic, s in by_topic.items():
            self.w.write_messages(self.w.packets(topic, s, packet_ns=1))
        self._touch()

    def _touch(self) -> None:
        if self._dirty_since is None:
            self._dirty_since = time.monotonic()

    def tick(self) -> None:
        """Close the chunk in progress if it is older than flush_s (also when the link is silent)."""
        if self._dirty_since is not None and time.monotonic() - self._dirty_since >= self.flush_s:
            self.w.flush()
            self._dirty_since = None

    @property
    def recorded(self) -> bool:
        """Whether telemetry has been written (metadata goes with the first telemetry)."""
        return self._meta

    def close(self) -> None:
        """Summary and footer; a recording that received nothing is dropped (an old file at the path is kept)."""
        if self._meta:
            self.w.close()
        elif self.w.writing_path == self.path:  # a new file, this monitor's own: nothing to keep in it
            self.path.unlink(missing_ok=True)
            self.w.abandon()
        else:
            self.w.abandon()
