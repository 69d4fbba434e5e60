"""The calibration database: one record per selected interval, built pass by pass.

What the paper's "database with 230 intervals" holds: per interval the preprocessed
accelerometer means, the fitted rate history (Eq. 5's form), and the housekeeping means.
Passes are processed one at a time so that a 26 h mission never sits in memory at full rate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..config.body import Body
from ..channels import CHANNELS, SCALAR
from ..model.inertia import principal_axes
from ..model.sensor_output import lowpass_group_delay_s
from ..preprocess import PreprocessReport, dips, hk_dynamics, preprocess
from ..telemetry.frames import Telemetry
from . import intervals as sel
from ..model.euler_fit import RateFit, fit_interval

PASS_GAP_S = 60.0  # a gap this long separates passes


@dataclass
class IntervalData:
    """One near-steady interval."""

    index: int
    source: str
    t0_s: float
    t1_s: float
    cycles: int
    fit: RateFit
    t_s: np.ndarray  # frame times (decimated by 10) for evaluating the fit
    accel_mean_m_s2: np.ndarray  # (M,) preprocessed (Eq. 1, spikes, dips, smoothing)
    temperature_degC: np.ndarray  # (M,) mean accelerometer temperatures
    temperature_rate_degC_s: np.ndarray  # (M,)
    box_temperature_degC: float
    hpt_bar: float
    bus_voltage_V: float
    gyro_mean_rad_s: np.ndarray  # (3,) tank axes
    bad_samples: int
    # Rates of the other housekeeping channels over the interval, and the time since the latest
    # thruster firing before it (the diagnosis' candidates; nan where unknown)
    box_temperature_rate_degC_s: float = np.nan
    hpt_rate_bar_s: float = np.nan
    bus_voltage_rate_V_s: float = np.nan
    since_firing_s: float = np.nan
    # Interval means of the housekeeping's causal rates and lags (preprocess/hk_dynamics.py), for traced terms
    dynamics: dict = field(default_factory=dict)
    # Interval means of every scalar housekeeping channel by name (channels.py: the telemetry
    # context's signals on intervals)
    channels: dict = field(default_factory=dict)

    @property
    def nutation_magnitude_rad_s(self) -> float:
        """Radius of the nutation circle: sqrt of the mean square of the cos/sin amplitudes."""
        c = self.fit.coefficients[:, 2:4]
        return float(np.sqrt((c ** 2).sum() / 2))

    def row(self) -> dict:
        """The interval table row (JSON-ready)."""
        w = self.fit.mean_rate()
        return {"index": self.index, "source": self.source, "start_s": round(self.t0_s, 3),
                "end_s": round(self.t1_s, 3), "duration_s": round(self.t1_s - self.t0_s, 3), "cycles": self.cycles,
                "mean_rate_rad_s": w.tolist(), "rate_magnitude_rad_s": float(np.linalg.norm(w)),
                "nutation_rate_rad_s": self.fit.nutation_rate_rad_s,
                "nutation_magnitude_rad_s": self.nutation_magnitude_rad_s,
                "mean_temperature_degC": self.temperature_degC.tolist(),
                "box_temperature_degC": self.box_temperature_degC, "hpt_bar": self.hpt_bar,
                "bus_voltage_V": self.bus_voltage_V}


@dataclass
class PassData:
    """What one pass contributed: its intervals, preprocessing report and selection summary."""

    source: str
    start_s: float
    end_s: float
    preprocess: PreprocessReport
    excluded_s: dict
    intervals: list[IntervalData] = field(default_factory=list)
    events: list = field(default_factory=list)
    housekeeping: object = None  # the pass's housekeeping Series (3 Hz, small), for the gyro check


def split_passes(tel: Telemetry) -> list[Telemetry]:
    """Split a recording's telemetry at gaps longer than PASS_GAP_S."""
    t = tel.frames.t_ns
    if not len(t):
        return []
    cuts = np.flatnonzero(np.diff(t) > PASS_GAP_S * 1e9) + 1
    edges = [int(t[0])] + [int(t[i]) for i in cuts] + [int(t[-1]) + 1]
    return [tel.between(a, b) for a, b in zip(edges[:-1], edges[1:])]


def _hk_means(hk, t0_ns: int, t1_ns: int, m: int) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    h = hk.between(t0_ns, t1_ns)
    if len(h) < 2:
        return np.full(m, np.nan), np.full(m, np.nan), np.nan, np.nan, np.nan
    T = h.accel_temperature_degC.astype(float)
    t = h.t_s
    rate = np.polyfit(t - t[0], T, 1)[0]
    return (T.mean(axis=0), rate, float(h.box_temperature_degC.mean()), float(h.hpt_bar.mean()),
            float(h.bus_voltage_V.mean()))


def _channel_means(hk, t0_ns: int, t1_ns: int) -> dict[str, float]:
    """Every scalar channel's mean over the interval (nan where it has fewer than two samples)."""
    h = hk.between(t0_ns, t1_ns)
    return {c: float(getattr(h, c).mean()) if len(h) >= 2 else np.nan for c in SCALAR}


def _hk_rates(hk, t0_ns: int, t1_ns: int) -> tuple[float, float, float]:
    """Least-squares slopes of T_b, HPT and the bus voltage over the interval (per s)."""
    h = hk.between(t0_ns, t1_ns)
    if len(h) < 2:
        return np.nan, np.nan, np.nan
    t = h.t_s - h.t_s[0]
    Y = np.column_stack([h.box_temperature_degC, h.hpt_bar, h.bus_voltage_V]).astype(float)
    return tuple(float(v) for v in np.polyfit(t, Y, 1)[0])


def _dynamics(hk, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The pass's housekeeping rates and lags at its samples (hk_dynamics, the EKF's causal ones)."""
    if len(hk) == 0:
        return np.zeros(0), np.zeros((0, hk_dynamics.width(m)))
    deficit, _ = dips.causal_deficit(hk.t_s, hk.bus_voltage_V, None)
    return hk.t_s, hk_dynamics.HkDynamics().step(hk.t_s, {c.name: getattr(hk, c.name) for c in CHANNELS}, deficit)


def _interval_means(t_s: np.ndarray, values: np.ndarray, t0_s: float, t1_s: float, m: int) -> dict:
    """name -> interval mean (1,) or (M,) of the dynamics; empty where no sample falls inside."""
    sel = (t_s >= t0_s) & (t_s <= t1_s)
    if not sel.any():
        return {}
    return {k: v[0] for k, v in hk_dynamics.split(values[sel].mean(axis=0)[None], m).items()}


def build(tel: Telemetry, body: Body, source: str, first_index: int = 0) -> list[PassData]:
    """Preprocess each pass of a recording and extract its intervals."""
    prior = principal_axes(body.preflight_inertia_kg_m2)
    G = np.linalg.pinv(body.gyro.axes)  # gyro outputs -> tank axes
    a0 = body.accelerometers[0]
    delay = lowpass_group_delay_s(a0.lowpass_hz, body.sample_rate_hz, a0.lowpass_order)
    out = []
    k = first_index
    for part in split_passes(tel):
        p = preprocess(part, body)
        rate = p.gyro_rad_s @ G.T
        s = sel.select(p.t_s, rate, p.usable, part.events, prior.moments_kg_m2, prior.axes, body.sample_rate_hz)
        pd = PassData(source, float(p.t_s[0]), float(p.t_s[-1]), p.report, s.excluded_s, events=part.events,
                      housekeeping=part.housekeeping)
        m = body.n_accel
        hk_t, hk_dyn = _dynamics(part.housekeeping, m)
        for c in s.candidates:
            t = p.t_s[c.i0:c.i1]
            fit = fit_interval(t, rate[c.i0:c.i1], prior.axes, c.nutation_guess_rad_s)
            t0_ns, t1_ns = int(round(c.t0_s * 1e9)), int(round(c.t1_s * 1e9))
            T, Tr, Tb, hpt, V = _hk_means(part.housekeeping, t0_ns, t1_ns, m)
            # The accelerometer mean over the window the gyros' fit covers, shifted by the filter delay.
            i0 = np.searchsorted(p.t_s, c.t0_s + delay)
            i1 = i0 + (c.i1 - c.i0)
            i1 = min(i1, len(p.t_s))
            firings = [e.t_s + e.duration_s for e in part.events if e.kind == "thruster" and e.t_s < c.t0_s]
            pd.intervals.append(IntervalData(
                k, source, c.t0_s, c.t1_s, c.cycles, fit, t[::10].copy(), p.smoothed_m_s2[i0:i1].mean(axis=0),
                T, Tr, Tb, hpt, V, rate[c.i0:c.i1].mean(axis=0), int(p.bad[c.i0:c.i1].sum()),
                *_hk_rates(part.housekeeping, t0_ns, t1_ns),
                0.5 * (c.t0_s + c.t1_s) - max(firings) if firings else np.nan,
                _interval_means(hk_t, hk_dyn, c.t0_s, c.t1_s, m), _channel_means(part.housekeeping, t0_ns, t1_ns)))
            k += 1
        out.append(pd)
    return out
