"""The live web page: a small HTTP server on 127.0.0.1 serving one page that polls the monitor's
state twice a second and plots rate, c.m., biases, scale factors, inertia ratios and the
innovations' NIS. Standard library only; the page draws its own plots (no network needed)."""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlparse

import numpy as np

from ..serialise import json_safe
from .session import Sink

PAGE = Path(__file__).with_name("page.html")
PLOTS = ("rate_rad_s", "cm_m", "accel_bias_m_s2", "accel_scale", "inertia_ratios", "gyro_bias_rad_s")


class WebSink(Sink):
    """Keeps the plotted history and the latest snapshot; serves them as JSON beside the page."""

    def __init__(self, port: int = 0, host: str = "127.0.0.1", history: int = 3600, refresh_s: float = 0.5) -> None:
        self._lock = threading.Lock()
        self._t: list = []
        self._blocks: dict = {}
        self._nis: list = []
        self._sensors: list = []
        self._snapshot = b"{}"
        self._history = history
        self._refresh_s = refresh_s
        self._last = 0.0
        self._base = 0  # samples dropped from the front of the history
        sink = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a) -> None:  # quiet: the terminal view owns the console
                pass

            def do_GET(self) -> None:
                u = urlparse(self.path)
                if u.path in ("/", "/index.html"):
                    body, kind = PAGE.read_bytes(), "text/html; charset=utf-8"
                elif u.path == "/api/snapshot":
                    with sink._lock:
                        body = sink._snapshot
                    kind = "application/json"
                elif u.path == "/api/history":
                    try:
                        since = int(parse_qs(u.query).get("since", ["0"])[0])
                    except ValueError:
                        self.send_error(400, "since must be an integer")
                        return
                    body, kind = json.dumps(sink.history(since), allow_nan=False).encode(), "application/json"
                else:
                    self.send_error(404)
                    return
                self.send_response(200)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

        try:
            self.server = ThreadingHTTPServer((host, port), Handler)
        except OSError as exc:
            raise ValueError(f"--web {port}: cannot serve on {host}:{port} ({exc.strerror or exc})") from None
        self.server.daemon_threads = True
        self.url = f"http://{host}:{self.server.server_address[1]}/"
        self._thread = threading.Thread(target=self.server.serve_forever, name="streamest-web", daemon=True)
        self._thread.start()

    def estimates(self, mon, series: dict) -> None:
        with self._lock:
            for name in PLOTS:
                s = series.get(f"/estimate/{name}")
                if s is None:
                    continue
                b = self._blocks.setdefault(name, {"names": list(s.accel_names), "value": [], "sigma": []})
                b["value"] += s.value.tolist()
                b["sigma"] += s.sigma.tolist()
            first = next(iter(series.values()))
            self._t += (first.t_ns * 1e-9).tolist()
            inn = series.get("/estimate/innovations")
            if inn is not None:
                self._sensors = list(inn.accel_names)
                self._nis += np.where(inn.accepted > 0, inn.nis, np.nan).tolist()
            drop = len(self._t) - self._history
            if drop > 0:
                self._base += drop
                del self._t[:drop]
                del self._nis[:max(0, len(self._nis) - self._history)]
                for b in self._blocks.values():
                    del b["value"][:drop]
                    del b["sigma"][:drop]

    def tick(self, mon) -> None:
        now = time.monotonic()
        if now - self._last >= self._refresh_s:
            self._last = now
            snap = json.dumps(json_safe(mon.snapshot()), allow_nan=False).encode()
            with self._lock:
                self._snapshot = snap

    def history(self, since: int) -> dict:
        """Samples with index >= since (indices count from the start of the pass)."""
        with self._lock:
            i = max(since - self._base, 0)
            nis = self._nis[i:]
            return json_safe({"next": self._base + len(self._t), "t_s": self._t[i:],
                              "blocks": {k: {"names": b["names"], "value": b["value"][i:], "sigma": b["sigma"][i:]}
                                         for k, b in self._blocks.items()},
                              "nis": {"names": self._sensors, "value": nis}})

    def close(self, mon) -> None:
        self.tick(mon)
        self.server.shutdown()
        self.server.server_close()
