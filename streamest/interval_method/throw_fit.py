"""The batch path for a free flight (a thrown body): Euler's equations by least squares over the window.

The streaming EKF's counterpart for the tumbling-body logs, as the interval method is for
Sloshsat's passes. Over the free-flight window, with rate and rotor speed low-passed (zero
phase) and differentiated,

    J Omega' + Omega x (J Omega) = tau - h' - Omega x h,    h = J_r w a           (Eqs. 2-4)

is linear in J's six elements and a constant torque tau (model.rigid_body.inertia_regressor).
Euler's equations are homogeneous in (J, h, tau): with J_r unknown the fit gives G = J / J_r
(and tau / J_r), which the proof-body calibration turns into absolute inertia
(report/tumbling.py). The rotor's axis a is the EKF's (the diagnosis finds it) or given.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config.body import Body
from ..model.rigid_body import inertia_from_elements, inertia_regressor
from ..preprocess.lowpass import lowpass_with_rate
from ..preprocess.rotor_speed import channel_speed_rad_s
from ..telemetry.mcap_io import Recording

LOWPASS_HZ = 40.0  # the detector's band: at 20 Hz the heavy grid throws spread 35-50 % (the spin-up is fast), at 40 Hz 4-7 %
EDGE_S = 0.02  # the zero-phase filter's edges are not used
AUX_AHEAD_S = 0.02  # the speed channel is read this far past the window, for its lag (7 ms at the first reading)


@dataclass(frozen=True)
class ThrowFit:
    """Euler's equations fitted over one free flight, per unit of the rotor's inertia."""

    G: np.ndarray  # J / J_r (3, 3), IMU-frame axes
    G_sigma: np.ndarray  # its elements' 1-sigma from the fit (residuals taken as white: a relative weight)
    torque_per_jr: np.ndarray  # tau / J_r, 1/s^2 ... (N m per kg m^2)
    residual_rms_rad_s2: float  # of Omega' about the fit (J^-1 of the torque residual)
    samples: int


def fit_throw(recording: str | Path, rotor_channel: str, rotor_axis: np.ndarray, lowpass_hz: float = LOWPASS_HZ,
              decimate: int = 4, body: Body | None = None) -> ThrowFit:
    """Least-squares J / J_r (and a constant torque) over the recording's free-flight window.

    body: the recording's unless given (its rotor channel's lag, preprocess/rotor_speed.py)."""
    rec = Recording(recording)
    window = rec.free_flight_s()
    if window is None:
        raise ValueError(f"{recording}: no free-flight window (an imported log's streamest.import metadata)")
    # The speed channel a little past the window, for its lag (preprocess/rotor_speed.py).
    ahead = rec.read(window[0], window[1] + AUX_AHEAD_S)
    tel = ahead.between(None, int(round(window[1] * 1e9)))
    if tel.aux is None or rotor_channel not in tel.aux.accel_names:
        raise ValueError(f"{recording}: no auxiliary channel {rotor_channel!r}")
    body = body or rec.body()
    t = tel.frames.t_s
    w = tel.frames.gyro_rad_s.astype(float) @ np.linalg.pinv(body.gyro.axes).T
    speed = channel_speed_rad_s(tel.frames.t_ns, ahead.aux, rotor_channel, body)
    w, wd = lowpass_with_rate(t, w, lowpass_hz)  # jittered intervals read onto a uniform grid
    speed, sd = lowpass_with_rate(t, speed, lowpass_hz)
    keep = np.flatnonzero((t >= t[0] + EDGE_S) & (t <= t[-1] - EDGE_S))[::decimate]
    a = np.asarray(rotor_axis, float) / np.linalg.norm(rotor_axis)
    A = inertia_regressor(w[keep], wd[keep])  # (N, 3, 6)
    A = np.concatenate([A, -np.broadcast_to(np.eye(3), (len(keep), 3, 3))], axis=2)  # tau on the right
    y = -(sd[keep, None] * a + np.cross(w[keep], speed[keep, None] * a))  # -h' - Omega x h per unit J_r
    X = A.reshape(-1, 9)
    p, *_ = np.linalg.lstsq(X, y.reshape(-1), rcond=None)
    G = inertia_from_elements(p[:6])
    r = X @ p - y.reshape(-1)
    # A throw that turns mostly about one axis leaves the other moments poorly fixed: the sigmas say
    # how poorly, so that averages over throws can weight them (report/tumbling.py).
    cov = np.linalg.pinv(X.T @ X) * float(r @ r) / max(1, len(r) - 9)
    G_sigma = inertia_from_elements(np.sqrt(np.diag(cov)[:6]))
    resid = r.reshape(-1, 3)
    rms = float(np.sqrt(np.mean(np.sum((resid @ np.linalg.inv(G).T) ** 2, axis=1))))
    return ThrowFit(G, G_sigma, p[6:], rms, len(keep))
