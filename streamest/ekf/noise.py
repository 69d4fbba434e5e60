"""Measurement noise measured on the data, for logs whose noise is not the sensors' white noise.

A flywheel shakes the board at 100 Hz and above: the accelerometers carry tens of m/s^2 of
vibration that is neither white nor in the body file. The filter updates with block means of
`average_frames` frames, so what matters is the spread of those means that the rigid-body motion
does not explain. That is measured here as the spread of the block means of each channel's
content above `cutoff_hz` (a zero-phase high-pass: the motion of a thrown body is below it,
the vibration above). Because the vibration is coloured, the spread of the block means is
measured directly, not derived as sigma / sqrt(n) from the frame-to-frame spread, which would
be too small by the vibration's correlation over a block. This is the one step of a replay that
looks at the whole window before filtering it: a tuning, like a model file's, made from data.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, sosfiltfilt

from ..preprocess import convert
from ..telemetry.mcap_io import Recording

CUTOFF_HZ = 40.0  # the free-flight detector's band: the thrown body's motion is below it


def block_mean_noise(t_s: np.ndarray, values: np.ndarray, average_frames: int, cutoff_hz: float = CUTOFF_HZ) -> np.ndarray:
    """Per channel, the rms of block means of the content above cutoff_hz: the noise of one update."""
    v = np.asarray(values, float)
    if v.ndim == 1:
        v = v[:, None]
    n = (len(v) // average_frames) * average_frames
    if n < 4 * average_frames:
        raise ValueError(f"{len(v)} frames: too few to measure the noise of {average_frames}-frame means")
    fs = 1.0 / float(np.median(np.diff(t_s)))
    sos = butter(4, min(cutoff_hz, 0.45 * fs), btype="highpass", fs=fs, output="sos")
    hp = sosfiltfilt(sos, v, axis=0)[:n]
    means = hp.reshape(-1, average_frames, v.shape[1]).mean(axis=1)
    return np.sqrt(np.mean(means ** 2, axis=0))


def measure_noise(rec: Recording, body, nb: int, window_s: tuple | None) -> tuple[np.ndarray, np.ndarray]:
    """The variances of one update (a mean of nb frames) measured on the recording's window (all of it
    if None): accelerometers (M,), gyros (3,)."""
    tel = rec.read(*(window_s if window_s is not None else (None, None)))
    f = tel.frames
    temps = np.broadcast_to(body.stack("t_ref_degC"), f.accel_counts.shape)
    a = convert.to_m_s2(f.accel_counts, temps, body)
    sa = block_mean_noise(f.t_s, a, nb)
    sg = block_mean_noise(f.t_s, f.gyro_rad_s.astype(float), nb)
    return sa ** 2, sg ** 2
