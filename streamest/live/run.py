"""The live path's two ends, as the API and the loopback call them: play a recording into a link,
and monitor a link (the EKF run causally, recorded, served to the views)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from ..config.body import load_body
from ..outputs import check_file, inputs_of, releasing


def play(recording: str | Path, link: str = "udpout:127.0.0.1:14550", *, speed: float = 1.0,
         impair: str | dict | None = None, signing_key: str | Path | bytes | None = None, seed: int = 0,
         start_s: float | None = None, end_s: float | None = None,
         progress: Callable[[float], None] | None = None, stop: Callable[[], bool] | None = None) -> dict:
    """Send a recording's telemetry over a MAVLink link at `speed` x real time, optionally impaired.

    impair: "loss=0.05,dup=0.01,reorder=0.02,delay=0.1,corrupt=0.01,truncate=0.01" (fractions of
    packets; delay in s of sample time; unsigned/forged need a signing key). Returns what was sent.
    """
    from ..telemetry.mavlink.play import play as _play

    key = _signing_key(signing_key)
    return _play(recording, link, speed=speed, impair=impair, signing_key=key, seed=seed, start_s=start_s,
                 end_s=end_s, progress=progress, stop=stop).to_dict()


def _signing_key(key: str | Path | bytes | None) -> bytes | None:
    from ..telemetry.mavlink.link import load_signing_key

    if key is None or isinstance(key, bytes):
        return key
    return load_signing_key(key)


@releasing
def monitor(link: str = "udpin:127.0.0.1:14550", output: str | Path | None = None, *,
            body: str | Path | None = None, model: str | Path | None = None, config: str | Path | None = None,
            signing_key: str | Path | bytes | None = None, exit_after_idle_s: float | None = None,
            web_port: int | None = None, foxglove_port: int | None = None, view: Callable[[dict], None] | None = None,
            stop: Callable[[], bool] | None = None, ready: Callable[[dict], None] | None = None,
            force: bool = False, sinks: list | None = None) -> dict:
    """Consume a live MAVLink link, run the EKF causally, record to `output` (MCAP) and serve the views.

    Returns the same summary as `replay()` (without truth) plus link.* statistics (received,
    bad_crc, bad_signature, truncated, unknown, duplicates, reordered, late, lost, gaps, latency) and
    the alarm log. web_port / foxglove_port serve the live page / Foxglove WebSocket on 127.0.0.1
    (0 picks a free port); `ready` is called once with the addresses being served; `view` is called
    with a snapshot about twice a second; `sinks` are further outputs (streamest.live.session.Sink's
    methods: started, telemetry, estimates, tick, close).
    """
    from ..spec.model_file import load_model
    from ..telemetry.mavlink.link import check_link, check_port
    from .session import Monitor, RecordingSink, run_loop
    from .settings import load_settings
    from .views import SnapshotSink
    from ..serialise import json_safe

    if output is not None:  # with force, the old file is replaced only by a recording with telemetry in it
        check_file(output, inputs=inputs_of([], body, model, config), force=force)
    check_link(link)
    for port in (web_port, foxglove_port):
        if port is not None:
            check_port(port)
    b = load_body(body)
    settings = load_settings(config)
    filter_model = load_model(b, model)
    extra, sinks = list(sinks or []), []
    if output is not None:
        sinks.append(RecordingSink(output))
    served: dict = {}
    if web_port is not None:
        from .web import WebSink

        sinks.append(WebSink(web_port))
        served["web"] = sinks[-1].url
    if foxglove_port is not None:
        from .foxglove_sink import FoxgloveSink

        from ..ekf.output import estimate_topics
        from ..telemetry.schema import TOPICS

        topics = {t: TOPICS[t] for t in ("/mss/frames", "/mss/housekeeping", "/mss/events")} | estimate_topics(filter_model)
        sinks.append(FoxgloveSink(foxglove_port, topics=topics))
        served["foxglove"] = sinks[-1].url
    if view is not None:
        sinks.append(SnapshotSink(view, settings.view_interval_s))
    sinks += extra
    mon = Monitor(link, b, filter_model, settings, signing_key=_signing_key(signing_key), sinks=sinks)
    if ready is not None:
        ready(served)
    res = run_loop(mon, exit_after_idle_s=exit_after_idle_s, stop=stop)
    if output is not None and any(getattr(s, "recorded", False) for s in sinks):
        res["output"] = str(output)
    return json_safe(res)
