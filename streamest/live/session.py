"""The live monitor: link -> parser -> reorder buffer -> causal EKF -> sinks (recording, views).

One loop on one thread: wait for bytes, parse them, put records in order, pass what is due to the
EKF (ekf.step.run_span: its result does not depend on how the stream is cut, so a loss-free
link gives `streamest replay`'s numbers), then publish the new estimates to the sinks: the live
recording, the terminal view, the web page and the Foxglove server.
"""

from __future__ import annotations

import signal
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..config.body import Body
from ..ekf.estimator import PRIOR_RATE_FRAMES, Ekf
from ..ekf.state import EkfRun
from ..ekf.output import OBSERVED_FRACTION, summary, trace_series
from ..spec.model_file import FilterModel
from ..telemetry.frames import Telemetry
from ..telemetry.mavlink import codec
from ..telemetry.mavlink.link import Link, parse, parser, reset
from .alarms import Alarms
from .receiver import Receiver
from .recorder import LiveRecorder
from .reorder import ReorderBuffer
from .settings import MonitorSettings

INIT_FRAMES = PRIOR_RATE_FRAMES  # the EKF's prior rate is the mean of the first second's gyro frames, as in replay


@dataclass
class Latency:
    """Packet received -> estimate published, s (wall), one sample per estimate published."""

    samples: list = field(default_factory=list)

    def percentiles(self) -> dict:
        """p50, p99, max and count, ms."""
        if not self.samples:
            return {"count": 0}
        a = np.asarray(self.samples) * 1e3
        return {"count": int(len(a)), "p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
                "max_ms": float(a.max())}


class Monitor:
    """Consumes a live link and runs the EKF causally; sinks get telemetry, estimates and status."""

    def __init__(self, link: str, body: Body, model: FilterModel, settings: MonitorSettings, *,
                 signing_key: bytes | None = None, sinks: list | None = None) -> None:
        self.address = link
        self.link = Link(link, receive_buffer_bytes=int(settings.receive_buffer_MB * 2**20))
        self.receiver = Receiver(self.link)
        self.behind_s = 0.0
        self.body, self.model, self.settings = body, model, settings
        self.mav = parser(src_system=255, src_component=190, key=signing_key)
        self.reorder = ReorderBuffer(tuple(body.accel_names), settings.reorder_window_s, settings.gap_s,
                                     rate_hz=body.sample_rate_hz)
        self.counts = self.reorder.counts
        self.alarms = Alarms(settings)
        self.sinks = list(sinks or [])
        self.est = Ekf(body, model)  # the estimator (spec/estimator.py), fed as the link delivers
        self._waiting: list[Telemetry] = []  # telemetry before the EKF has its first second
        self._stats_before: np.ndarray | None = None
        self.history: deque = deque(maxlen=settings.history_samples)  # (t_s, x, sigma) published
        self.window: dict = {}  # per-sensor windowed NIS and counts
        self.latency = Latency()
        self.notes: deque = deque(maxlen=50)  # refused-packet descriptions, newest last
        self.source: tuple | None = None  # (body_sha, accel_names) the sender announced
        self.started = time.monotonic()
        self.last_packet: float | None = None
        self.link_down = False
        self.t_sample_s = float("nan")
        self.finished = False
        self._frames_decoded = 0  # frames decoded from the link, duplicates included
        self._sent_base = self._sent_last = 0
        self._sent_seen: tuple[int, int] | None = None  # (frames the sender had sent, frames decoded by then)

    @property
    def run(self) -> EkfRun | None:
        """The EKF's state (None until the first second of frames has arrived)."""
        return self.est.run

    # -- the loop ------------------------------------------------------------------------------
    def step(self, timeout_s: float = 0.05) -> int:
        """Wait up to timeout_s for packets and process them; returns the number of datagrams read."""
        batches = self.receiver.get(timeout_s)
        t_rx = batches[0].t_rx if batches else time.perf_counter()
        # how far behind the estimator runs: the age of the oldest datagram it takes now
        self.behind_s = time.perf_counter() - t_rx if batches else 0.0
        datas = []
        for b in batches:
            if b.disconnects:  # a TCP peer went away mid-packet, perhaps
                self.counts.truncated += reset(self.mav)
                self.counts.reconnects += b.disconnects
            datas += b.datas
        self.counts.overflow = self.receiver.overflow
        now = time.monotonic()
        if datas:
            dec = codec.Decoded()
            truncated = 0
            for d in datas:
                msgs, left = parse(self.mav, d, self.link.datagrams)
                truncated += left
                n_src = len(dec.sources)
                codec.decode_messages(msgs, self.body.n_accel, dec)
                if len(dec.sources) > n_src:  # what the sender had sent, against what had arrived before it
                    self._sender_count(dec.sources[-1][2], self._frames_decoded + len(dec.frames))
            self._frames_decoded += len(dec.frames)
            c = self.counts
            c.bytes = self.link.bytes_in
            c.truncated += truncated
            for k, v in dec.refused.items():
                setattr(c, k, getattr(c, k) + v)
            self.notes.extend(dec.notes)
            c.received += len(dec.frames) + len(dec.housekeeping) + len(dec.events) + len(dec.sources)
            if dec.sources:
                self._check_source(dec.sources[-1])
            self.reorder.push(dec.frames, dec.housekeeping, dec.events)
            if dec.frames or dec.housekeeping or dec.events or dec.sources or dec.heartbeats:
                # when it arrived, not when the estimator got to it; a heartbeat keeps the link alive too
                self.last_packet = batches[-1].t_mono
                self.link_down = False
        # datagrams still queued mean the link was alive after the last one the estimator took
        silent = 0.0 if self.receiver.backlog else now - (self.last_packet if self.last_packet is not None else self.started)
        if silent > self.settings.link_loss_s and not self.link_down and self.last_packet is not None:
            self.link_down = True
            self.counts.link_losses += 1
        tel = self.reorder.release(flush=silent > self.settings.idle_flush_s)
        if tel is not None:
            self._feed(tel, t_rx)
        self.alarms.link(self.t_sample_s, silent if self.last_packet is not None else 0.0, self.counts, self.reorder.gap_log)
        for s in self.sinks:
            s.tick(self)
        return len(datas)

    def _sender_count(self, frames_sent: int, decoded: int) -> None:
        """The sender's count of frames sent (MSS_SOURCE, once a second of sample time), summed over
        senders that restart from 0, with the frames decoded when it arrived: every frame it sent
        that never arrived is lost, in a long gap as in a short one."""
        if frames_sent < self._sent_last:  # a new sender (another play) counts from 0 again
            self._sent_base += self._sent_last
        self._sent_last = frames_sent
        self._sent_seen = (self._sent_base + frames_sent, decoded)

    def _check_source(self, src: tuple) -> None:
        sha, names, _ = src
        self.source = (sha, names)
        mine = codec.body_sha(self.body.to_dict())
        ok = sha == mine and names == ",".join(self.body.accel_names)
        self.alarms.body(self.t_sample_s, ok, f"the sender's body ({sha}, accelerometers {names}) is not the "
                                              f"monitor's ({mine}, {','.join(self.body.accel_names)}): give --body")

    def _feed(self, tel: Telemetry, t_rx: float) -> None:
        if len(tel.frames):
            self.t_sample_s = float(tel.frames.t_ns[-1]) * 1e-9
            limit = np.array([a.counts_limit for a in self.body.accelerometers])
            self.alarms.saturation(self.t_sample_s, (np.abs(tel.frames.accel_counts) >= limit).sum(axis=0),
                                   tuple(self.body.accel_names))
        for s in self.sinks:
            s.telemetry(self, tel)
        if self.run is None:
            self._waiting.append(tel)
            if sum(len(t.frames) for t in self._waiting) < INIT_FRAMES:
                return
            tel = Telemetry.concat(self._waiting, tuple(self.body.accel_names))
            self._waiting = []
            self.est.feed(tel)  # the first second sets the prior
            for s in self.sinks:
                s.started(self)
        else:
            self.est.feed(tel)
        self._publish(t_rx)

    def _publish(self, t_rx: float | None) -> None:
        run = self.run
        if not run.trace_t:
            return
        t = np.concatenate(run.trace_t)
        X, SG = np.concatenate(run.trace_x), np.concatenate(run.trace_sig)
        st = np.concatenate(run.trace_stats)
        for trace in (run.trace_t, run.trace_x, run.trace_sig, run.trace_stats):
            trace.clear()  # published: the monitor keeps no trace (a 26 h pass would hold it all)
        if not len(t):
            return
        series = trace_series(run, t, X, SG, st, self._stats_before)
        self._stats_before = st[-1]
        for i in range(len(t)):
            self.history.append((float(t[i]), X[i], SG[i]))
        sensors = tuple(self.body.accel_names) + tuple(self.body.gyro.names)
        self.window = self.alarms.estimator(float(t[-1]), run, sensors)
        for s in self.sinks:
            s.estimates(self, series)
        if t_rx is not None:
            self.latency.samples.append(time.perf_counter() - t_rx)

    def finish(self) -> dict:
        """End of the pass: release and filter everything held; the final summary with link statistics."""
        if not self.finished:
            tel = self.reorder.release(flush=True)
            if tel is not None:
                self._feed(tel, None)
            if self.run is None and self._waiting:  # less than a second in all
                tel = Telemetry.concat(self._waiting, tuple(self.body.accel_names))
                self._waiting = []
                self.est.feed(tel)
            if self.run is not None:
                self.est.finish()
                self._publish(None)
            self.finished = True
        out = summary(self.run) if self.run is not None else {"frames": 0}
        c = self.counts
        if self._sent_seen is not None:
            sent, decoded = self._sent_seen
            c.sender_frames = sent
            # frames the sender sent that never arrived (duplicates do not make up for them)
            c.lost = max(c.lost, sent - (decoded - self.reorder.frame_duplicates))
        c.receive_buffer_bytes = self.link.receive_buffer_bytes
        out["link"] = {**self.counts.to_dict(), "address": self.address, "latency": self.latency.percentiles(),
                       "gap_spans": [{"start_s": a, "end_s": b, "frames": n} for a, b, n in self.reorder.gap_log]}
        out["alarms"] = [{"t_s": t, "what": w, "name": n, "text": x} for t, w, n, x in self.alarms.log]
        return out

    def close(self) -> None:
        """Close the sinks and the link."""
        for s in self.sinks:
            try:
                s.close(self)
            except Exception:  # noqa: BLE001 - one failing sink must not keep the others open
                pass
        self.receiver.close()
        self.link.close()

    # -- what the views show -------------------------------------------------------------------
    def snapshot(self) -> dict:
        """The current estimates (value, 1-sigma, observed), windowed innovations, link counts, alarms."""
        est: dict = {}
        if self.run is not None:
            L = self.run.model.layout
            sig = np.sqrt(np.maximum(np.diag(self.run.P), 0.0))
            for b in L.blocks:
                sl = L.slices[b.name]
                est[b.name] = {"names": list(L.names[sl]), "value": self.run.x[sl].tolist(), "sigma": sig[sl].tolist(),
                               "observed": (sig[sl] <= OBSERVED_FRACTION * L.initial_sigma[sl]).tolist()}
        return {"t_s": self.t_sample_s, "frames": self.run.frames if self.run else 0, "estimates": est,
                "innovations": self.window, "link": self.counts.to_dict(), "link_down": self.link_down,
                "alarms": dict(self.alarms.active), "alarm_log": self.alarms.log[-20:],
                "latency": self.latency.percentiles(), "notes": list(self.notes)[-5:],
                "behind": {"seconds": self.behind_s, "datagrams": self.receiver.backlog}}


class Sink:
    """What a monitor output implements (all optional)."""

    def started(self, mon: Monitor) -> None:
        """The EKF has started (its layout is known)."""

    def telemetry(self, mon: Monitor, tel: Telemetry) -> None:
        """Telemetry passed on to the EKF."""

    def estimates(self, mon: Monitor, series: dict) -> None:
        """New estimate samples (topic -> Series)."""

    def tick(self, mon: Monitor) -> None:
        """Once per loop."""

    def close(self, mon: Monitor) -> None:
        """The end."""


class RecordingSink(Sink):
    """The live MCAP recording (telemetry and estimates)."""

    def __init__(self, path: str | Path) -> None:
        self.rec = LiveRecorder(path)

    def telemetry(self, mon: Monitor, tel: Telemetry) -> None:
        self.rec.metadata(mon.body, mon.model, mon.address)
        self.rec.telemetry(tel)

    def estimates(self, mon: Monitor, series: dict) -> None:
        self.rec.series(series)

    def tick(self, mon: Monitor) -> None:
        self.rec.tick()

    def close(self, mon: Monitor) -> None:
        self.rec.close()

    @property
    def recorded(self) -> bool:
        """Whether any telemetry reached the recording (else an existing file was left as it was)."""
        return self.rec.recorded


DRAIN_S = 1.0  # at Ctrl-C, datagrams already in the socket's buffer are read for up to this long


def _drain(mon: Monitor) -> None:
    """Read what has already arrived before finishing: after Ctrl-C just after a burst (a fast
    replay), the datagrams still in the socket's buffer and the receive queue are data the host
    has, and are filtered (until 0.1 s passes without any, DRAIN_S at most)."""
    end = time.monotonic() + DRAIN_S
    quiet_since = time.monotonic()
    try:
        while time.monotonic() < end:
            if mon.step(0.02) > 0 or mon.receiver.backlog:
                quiet_since = time.monotonic()
            elif time.monotonic() - quiet_since > 0.1:
                break
    except KeyboardInterrupt:  # a second Ctrl-C: finish with what was read
        pass


class _CtrlC:
    """Ctrl-C (or SIGTERM) as a request to end the pass, taken between steps (never inside the
    estimator's update, where it would leave telemetry recorded but not filtered); a second one
    interrupts."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested = False
        self._old: dict = {}

    def __enter__(self) -> "_CtrlC":
        if threading.current_thread() is threading.main_thread():
            self._old = {sig: signal.signal(sig, self._handle) for sig in self.SIGNALS}
        return self

    def _handle(self, _sig, _frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *_exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def run_loop(mon: Monitor, *, exit_after_idle_s: float | None = None, stop: Callable[[], bool] | None = None) -> dict:
    """Run until exit_after_idle_s pass without packets (counted from the start until the first one), stop() says so,
    or Ctrl-C / SIGTERM (then the summary says "interrupted": true); the final summary."""
    interrupted = False
    try:
        with _CtrlC() as ctrl_c:
            try:
                while True:
                    mon.step(0.05)
                    if ctrl_c.requested:  # the operator ends the pass: filter what has arrived, summarise, close
                        interrupted = True
                        _drain(mon)
                        break
                    if stop is not None and stop():
                        break
                    if exit_after_idle_s is not None and not mon.receiver.backlog:
                        ref = mon.last_packet if mon.last_packet is not None else mon.started
                        if time.monotonic() - ref > exit_after_idle_s:
                            break
            except KeyboardInterrupt:  # a second Ctrl-C, or one outside the main thread's handler
                interrupted = True
                _drain(mon)
            return {**mon.finish(), "interrupted": interrupted}
    finally:
        mon.close()
