"""A pass played into the monitor over loopback UDP (or TCP) in one process: for the demo, the tests and
trying the live path without a ground station (the player starts once the monitor listens)."""

from __future__ import annotations

import socket
import threading
from pathlib import Path

from .run import monitor, play


def free_udp_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A UDP (or, with kind=SOCK_STREAM, TCP) port on 127.0.0.1 that nothing holds now."""
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def loopback(recording: str | Path, plays: list[dict], monitor_kw: dict | None = None,
             speed: float = 100.0, transport: str = "udp") -> tuple[dict, list[dict]]:
    """Play `recording` (once per entry of plays: play()'s options, plus silence_before_s of wall
    time) into monitor(**monitor_kw) on a free port; returns (the monitor's summary, what each play sent).
    transport "tcp": the monitor listens (tcpin:) and each play is a new connection (tcp:)."""
    if transport not in ("udp", "tcp"):
        raise ValueError(f"loopback: transport must be udp or tcp, got {transport!r}")
    tcp = transport == "tcp"
    port = free_udp_port(socket.SOCK_STREAM if tcp else socket.SOCK_DGRAM)
    listen, send = (f"tcpin:127.0.0.1:{port}", f"tcp:127.0.0.1:{port}") if tcp else \
        (f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}")
    sent: list[dict] = []
    box: dict = {}

    def player() -> None:
        try:
            for kw in plays:
                kw = dict(kw)
                silence_s = kw.pop("silence_before_s", 0.0)
                if silence_s:  # the link falls silent for this long (the condition being shown)
                    threading.Event().wait(silence_s)
                sent.append(play(recording, send, **{"speed": speed, **kw}))
        except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
            box["error"] = exc

    def ready(_served: dict) -> None:
        box["thread"] = threading.Thread(target=player, name="streamest-play", daemon=True)
        box["thread"].start()

    kw = {"exit_after_idle_s": 1.0, **(monitor_kw or {})}
    user_ready = kw.pop("ready", None)

    def both(served: dict) -> None:
        if user_ready is not None:
            user_ready(served)
        ready(served)

    res = monitor(listen, ready=both, **kw)
    box["thread"].join()
    if "error" in box:
        raise box["error"]
    return res, sent
