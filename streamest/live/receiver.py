"""A receive thread: drains the link's socket into a bounded queue while the monitor's thread runs
the EKF, so a busy CPU makes the estimator fall behind (and catch up) instead of the kernel's
socket buffer overflowing and dropping datagrams. Only a full queue loses data, and it is counted.

The thread spends its time in select/recv (the GIL is released there), so it needs little CPU to
keep the socket empty; the backlog it holds is what the monitor shows as "behind".
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass

from ..telemetry.mavlink.link import Link

QUEUE_DATAGRAMS = 500_000  # about 50 MB of MSS datagrams: several minutes of a pass at 100x real time


@dataclass
class Batch:
    """What one wake-up of the receive thread read: the datagrams, when, and TCP reconnects meanwhile."""

    t_rx: float  # time.perf_counter() when read
    t_mono: float  # time.monotonic() when read: the arrival the link-silence timers count from
    datas: list
    disconnects: int


class Receiver:
    """Reads `link` on its own thread into a bounded queue; `get()` hands the batches to the monitor."""

    def __init__(self, link: Link, max_datagrams: int = QUEUE_DATAGRAMS) -> None:
        self.link = link
        self._q: queue.Queue[Batch] = queue.Queue()
        self._held = 0  # datagrams in the queue
        self._lock = threading.Lock()
        self.max_datagrams = max_datagrams
        self.overflow = 0  # datagrams dropped because the queue was full (real loss)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="streamest-receiver", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self.link.wait(0.05):
                continue
            drops = self.link.disconnects
            datas = self.link.read()
            if not datas and self.link.disconnects == drops:
                continue
            with self._lock:
                room = self.max_datagrams - self._held
                if len(datas) > room:
                    self.overflow += len(datas) - max(room, 0)
                    datas = datas[:max(room, 0)]
                self._held += len(datas)
            self._q.put(Batch(time.perf_counter(), time.monotonic(), datas, self.link.disconnects - drops))

    def get(self, timeout_s: float) -> list[Batch]:
        """Every batch waiting (waiting up to timeout_s for the first)."""
        out = []
        try:
            out.append(self._q.get(timeout=max(timeout_s, 0.0)) if timeout_s > 0 else self._q.get_nowait())
            while True:
                out.append(self._q.get_nowait())
        except queue.Empty:
            pass
        with self._lock:
            self._held -= sum(len(b.datas) for b in out)
        return out

    @property
    def backlog(self) -> int:
        """Datagrams received and not yet taken by the monitor."""
        return self._held

    def close(self) -> None:
        """Stop the thread (it wakes within 50 ms)."""
        self._stop.set()
        self._thread.join(timeout=2.0)
