"""The preprocessing chain over a span of telemetry, with a report of what each step changed.

counts -> m/s^2 (Eq. 1) -> saturated samples and spikes flagged and bridged -> bus-voltage dips
corrected -> 64-sample Hamming smoothing; the switch-on heating transient is marked for exclusion.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..config.body import Body
from ..model.sensor_output import SWITCH_ON_S
from ..telemetry.frames import Telemetry
from . import convert, dips, smooth, spikes, switch_on

RESTART_GAP_S = 60.0  # a telemetry gap this long without an mss_on event may be a switch-on (switch_on.py)


@dataclass
class PreprocessReport:
    """What preprocessing changed, step by step."""

    frames: int
    housekeeping_samples: int
    temperatures_from_housekeeping: bool
    saturated: dict[str, int]
    spikes: dict[str, int]
    dips: int
    dip_samples_shifted: int
    dip_shift_m_s2_per_V: dict[str, float]
    switch_on_excluded_samples: int
    smoothing_window_samples: int
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-ready."""
        return dict(self.__dict__)


@dataclass
class Preprocessed:
    """Preprocessed MSS data of a span: everything in SI units, tank axes, at the frame times."""

    t_s: np.ndarray  # (N,)
    accel_m_s2: np.ndarray  # (N, M) after Eq. 1, spikes bridged, dips corrected
    smoothed_m_s2: np.ndarray  # (N, M) the same, Hamming-smoothed
    bad: np.ndarray  # (N, M) saturated or spike (bridged in accel_m_s2)
    gyro_rad_s: np.ndarray  # (N, 3) along the gyro axes
    temperature_degC: np.ndarray  # (N, M) accelerometer temperatures at the frames
    usable: np.ndarray  # (N,) False during the switch-on transient
    report: PreprocessReport
    accel_names: tuple[str, ...]


def switch_on_times(tel: Telemetry) -> list[float]:
    """Times of MSS switch-on: mss_on events, and the first frame and the ends of long gaps where the
    housekeeping shows the heating (or is missing: switch_on.is_switch_on)."""
    t = tel.frames.t_s
    if not len(t):
        return []
    times = [e.t_s for e in tel.events if e.kind == "mss_on"]
    gaps = np.flatnonzero(np.diff(t) > RESTART_GAP_S)
    hk = tel.housekeeping
    hk_t = hk.t_s if len(hk) else np.zeros(0)
    hk_T = hk.accel_temperature_degC if len(hk) else np.zeros((0, 1))  # no samples: undecided, a switch-on
    times += [c for c in [float(t[0])] + [float(t[i + 1]) for i in gaps]
              if not switch_on.has_event(c, times) and switch_on.is_switch_on(hk_t, hk_T, c)]
    return sorted(set(times))


def preprocess(tel: Telemetry, body: Body) -> Preprocessed:
    """Run the chain over a span of telemetry (frames, housekeeping, events)."""
    f, hk = tel.frames, tel.housekeeping
    names = tel.accel_names or body.accel_names
    if names != body.accel_names:
        raise ValueError(f"the telemetry's accelerometers {names} differ from the body's {body.accel_names}")
    t = f.t_s
    warn = []
    T, have_T = convert.temperatures_at(f.t_ns, hk, body)
    if not have_T:
        warn.append("no housekeeping: Eq. 1 uses the reference temperature, dips are not corrected, "
                    "and the temperature terms of Eq. 20 cannot be estimated")
    a = convert.to_m_s2(f.accel_counts, T, body)
    limit = np.array([x.counts_limit for x in body.accelerometers])
    saturated = np.abs(f.accel_counts) >= limit[None, :]
    spike = spikes.find_spikes(np.where(saturated, np.nan, a), body.stack("noise_m_s2")) & ~saturated
    bad = saturated | spike
    a = spikes.bridge(a, bad, t)
    a, dip = dips.correct(a, t, hk)
    usable = np.ones(len(t), bool)
    for t_on in switch_on_times(tel):
        usable &= ~((t >= t_on) & (t < t_on + SWITCH_ON_S))
    rep = PreprocessReport(
        frames=len(t), housekeeping_samples=len(hk), temperatures_from_housekeeping=have_T,
        saturated=dict(zip(names, saturated.sum(0).astype(int).tolist())),
        spikes=dict(zip(names, spike.sum(0).astype(int).tolist())),
        dips=dip.dips, dip_samples_shifted=dip.samples_shifted,
        dip_shift_m_s2_per_V=dict(zip(names, dip.shift_m_s2_per_V.tolist())),
        switch_on_excluded_samples=int((~usable).sum()), smoothing_window_samples=smooth.WINDOW_SAMPLES,
        warnings=warn)
    return Preprocessed(t, a, smooth.hamming(a) if len(t) >= smooth.WINDOW_SAMPLES else a.copy(), bad,
                        f.gyro_rad_s.astype(float), T, usable, rep, names)
