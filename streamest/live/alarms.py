"""The monitor's alarms: link loss, gaps, loss rate, bad packets, rejected or saturated samples,
NIS out of bounds, calibration drift. Each alarm is raised and cleared by rules on windowed
counters; raising and clearing are logged with the sample time."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from ..ekf.filter import counters
from .settings import MonitorSettings

LOG_LENGTH = 1000
CALIBRATION_BLOCKS = ("accel_bias_m_s2", "accel_scale", "gyro_bias_rad_s", "cm_m", "inertia_ratios")


@dataclass
class Alarms:
    """Active alarms (name -> text) and the log of raised and cleared ones."""

    settings: MonitorSettings
    active: dict = field(default_factory=dict)
    log: list = field(default_factory=list)  # (t_s, "raised" | "cleared", name, text)
    _stats: deque = field(default_factory=deque)  # (t_s, cumulative stats (6, sensors))
    _frames: deque = field(default_factory=deque)  # (t_s, frames passed on, lost)
    _settled: dict = field(default_factory=dict)  # state index -> (value, sigma) when it settled
    _sat: deque = field(default_factory=deque)  # (t_s, saturated samples per accelerometer)
    _bad: int = 0

    def _set(self, name: str, on: bool, text: str, t_s: float) -> None:
        if on and self.active.get(name) != text:
            if name not in self.active:
                self.log.append((t_s, "raised", name, text))
            self.active[name] = text
        elif not on and name in self.active:
            self.log.append((t_s, "cleared", name, self.active.pop(name)))
        if len(self.log) > LOG_LENGTH:  # a flapping alarm over a 26 h pass: keep the latest
            del self.log[: len(self.log) - LOG_LENGTH]

    def body(self, t_s: float, ok: bool, text: str) -> None:
        """The sender announces another body than the monitor's."""
        self._set("body", not ok, text, t_s)

    def link(self, t_s: float, silent_s: float, counts, gaps: list) -> None:
        """Link rules: silence, new long gaps, loss over the window, refused packets."""
        s = self.settings
        self._set("link_lost", silent_s > s.link_loss_s, f"no packets for {silent_s:.1f} s", t_s)
        if gaps:
            a, b, n = gaps[-1]
            recent = t_s - b < s.window_s
            self._set("gap", recent, f"gap of {n} frames ({b - a:.1f} s) before t = {b:.1f} s, predicted through", t_s)
        self._frames.append((t_s, counts.frames, counts.lost))
        while self._frames and self._frames[0][0] < t_s - s.window_s:
            self._frames.popleft()
        if len(self._frames) > 1:
            (_, f0, l0), (_, f1, l1) = self._frames[0], self._frames[-1]
            lost, got = l1 - l0, f1 - f0
            frac = lost / max(lost + got, 1)
            self._set("loss", frac > s.loss_fraction, f"{100 * frac:.1f} % of frames lost over the last {s.window_s:.0f} s", t_s)
        bad = counts.bad_crc + counts.bad_signature + counts.truncated + counts.unknown + counts.malformed
        self._set("bad_packets", bad > self._bad, f"{bad - self._bad} packets refused (CRC, signature, truncated, unknown)", t_s)
        self._bad = bad

    def saturation(self, t_s: float, saturated: np.ndarray, names: tuple[str, ...]) -> None:
        """Saturated accelerometer samples (|counts| at the ADC limit) in the window, from the telemetry itself."""
        self._sat.append((t_s, saturated))
        while self._sat and self._sat[0][0] < t_s - self.settings.window_s:
            self._sat.popleft()
        tot = np.sum([x for _, x in self._sat], axis=0)
        bad = [f"{n} {int(tot[j])}" for j, n in enumerate(names) if tot[j] >= max(self.settings.saturated_per_window, 1)]
        self._set("saturated", bool(bad), f"saturated samples in {self.settings.window_s:.0f} s: " + ", ".join(bad), t_s)

    def estimator(self, t_s: float, run, sensors: tuple[str, ...]) -> dict:
        """EKF rules over the window; returns the windowed per-sensor figures (nis, accepted, rejected, withheld)."""
        s = self.settings
        self._stats.append((t_s, run.stats.copy()))
        while len(self._stats) > 2 and self._stats[1][0] <= t_s - s.window_s:
            self._stats.popleft()
        d = counters(self._stats[-1][1] - self._stats[0][1])
        acc, rej, nis_sum, withheld = d.accepted, d.rejected, d.nis_sum, d.withheld
        nis = nis_sum / np.maximum(acc, 1)
        out = {n: {"nis": float(nis[j]), "accepted": int(acc[j]), "rejected": int(rej[j]), "withheld": int(withheld[j])}
               for j, n in enumerate(sensors)}
        # Only a NIS above its bound alarms: below it the tuning is conservative, which is shown, not alarmed.
        full = t_s - self._stats[0][0] >= 0.9 * s.window_s
        hi = [f"{n} {nis[j]:.2f}" for j, n in enumerate(sensors)
              if full and acc[j] >= 10 and nis[j] > chi2.ppf(s.nis_probability, acc[j]) / acc[j]]
        self._set("nis", bool(hi), "NIS above its bound (the model lacks something): " + ", ".join(hi), t_s)
        rj = [f"{n} {int(rej[j])}" for j, n in enumerate(sensors) if rej[j] >= max(s.rejected_per_window, 1)]
        self._set("rejected", bool(rj), f"gate rejections in {s.window_s:.0f} s: " + ", ".join(rj), t_s)
        self._drift(t_s, run)
        return out

    def _drift(self, t_s: float, run) -> None:
        L = run.model.layout
        sig = np.sqrt(np.maximum(np.diag(run.P), 0.0))
        moved = []
        for b in CALIBRATION_BLOCKS:
            if not L.has(b):
                continue
            sl = L.slices[b]
            for i, name in zip(range(sl.start, sl.stop), L.names[sl]):
                if i not in self._settled:
                    if sig[i] < self.settings.settled_fraction * L.initial_sigma[i]:
                        self._settled[i] = (run.x[i], sig[i])
                    continue
                x0, s0 = self._settled[i]
                if abs(run.x[i] - x0) > self.settings.drift_sigma * s0:
                    moved.append(f"{name} {(run.x[i] - x0) / s0:+.1f} sigma")
        self._set("drift", bool(moved), "calibration moved since it settled: " + ", ".join(moved[:6]), t_s)
