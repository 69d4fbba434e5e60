"""Foxglove live view through foxglove-sdk: a WebSocket server on 127.0.0.1 (subprotocol
foxglove.sdk.v1, or its first name foxglove.websocket.v1 through subprotocol_proxy.py) publishing the same protobuf messages as the recording, so that Foxglove
shows the pass live with the layout used for recordings: /mss/frames, /mss/housekeeping,
/mss/events, /estimate/<block>, /estimate/innovations, and /link/status (JSON)."""

from __future__ import annotations

from ..telemetry.frames import Series, Telemetry
from ..telemetry.mcap_io import encode_event, encode_packet
from ..telemetry.schema import descriptor_set_bytes
from ..serialise import json_safe
from .session import Sink
from .subprotocol_proxy import SubprotocolProxy


class FoxgloveSink(Sink):
    """Publishes telemetry, estimates and link status to Foxglove clients (one message per sample)."""

    def __init__(self, port: int = 8765, host: str = "127.0.0.1", topics: dict[str, str] | None = None) -> None:
        try:
            import foxglove
        except ImportError:
            raise ValueError("--foxglove needs the foxglove-sdk package: pip install foxglove-sdk") from None
        self._fg = foxglove
        self.context = foxglove.Context()
        self._channels: dict = {}
        # Every channel exists before the server accepts a client: the SDK can advertise a channel
        # created while a client is connecting and then refuse that client's subscription to it
        # ("subscribe to unknown channel"), seen under CPU load in 3 of 40 tries.
        for topic, kind in (topics or {}).items():
            self._channel(topic, kind)
        self._status = foxglove.Channel("/link/status", context=self.context)  # JSON, any dict
        try:  # the proxy takes the user's port first: a port in use fails before the SDK starts
            self.proxy = SubprotocolProxy(host, port, 0)
        except OSError as exc:
            raise ValueError(f"--foxglove {port}: cannot serve on {host}:{port} ({exc.strerror or exc})") from None
        try:  # the SDK's own server behind it, on a free port of the loopback
            self.server = foxglove.start_server(name="streamest monitor", host=host, port=0, context=self.context)
        except RuntimeError as exc:  # the SDK reports a port in use as RuntimeError("FoxgloveError: ...")
            self.proxy.close()
            raise ValueError(f"--foxglove {port}: cannot serve on {host}:{port} ({exc})") from None
        self.proxy.upstream = (host, self.server.port)
        self.url = f"ws://{host}:{self.proxy.port}"
        self._last_status = -1.0

    def _channel(self, topic: str, kind: str):
        ch = self._channels.get(topic)
        if ch is None:
            schema = self._fg.Schema(name=f"streamest.v1.{kind}", encoding="protobuf", data=descriptor_set_bytes())
            ch = self._fg.Channel(topic, schema=schema, message_encoding="protobuf", context=self.context)
            self._channels[topic] = ch
        return ch

    def _log(self, topic: str, s: Series) -> None:
        if not len(s):
            return
        ch = self._channel(topic, s.kind)
        for i in range(len(s)):
            ch.log(encode_packet(s.kind, s, i, i + 1), log_time=int(s.t_ns[i]))

    def telemetry(self, mon, tel: Telemetry) -> None:
        self._log("/mss/frames", tel.frames)
        self._log("/mss/housekeeping", tel.housekeeping)
        if tel.events:
            ch = self._channel("/mss/events", "Event")
            for ev in tel.events:
                ch.log(encode_event(ev), log_time=int(ev.t_ns))

    def estimates(self, mon, series: dict) -> None:
        for topic, s in series.items():
            self._log(topic, s)

    def tick(self, mon) -> None:
        t = mon.t_sample_s
        if t == t and t - self._last_status >= 1.0:  # once a second of sample time
            self._last_status = t
            self._status.log(json_safe({"t_s": t, "link": mon.counts.to_dict(), "link_down": mon.link_down,
                                        "alarms": dict(mon.alarms.active)}), log_time=int(t * 1e9))

    def close(self, mon) -> None:
        self.proxy.close()
        self.server.stop()
