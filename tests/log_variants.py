"""Variants of a measured tumbling-body log, made from a shared log (never copied into the project):
resampled to another rate with jittered intervals, cut short, or with a channel spoiled. Used by
tests/test_measured_variants.py and benchmarks/bench_holdout.py, written to a temporary folder.
"""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np

LSB_M_S2 = 9.81 / 2048  # the logs' accelerometer resolution (config/tumbling_body.toml counts_to_m_s2)
ACCEL = ("acc_x_m_s2", "acc_y_m_s2", "acc_z_m_s2")
GYRO = ("gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s")


def read(path: Path) -> tuple[list[str], np.ndarray]:
    """A dataset CSV (gzip): header names and the numeric table."""
    with gzip.open(path, "rt") as fh:
        header = fh.readline().strip().split(",")
        data = np.loadtxt(fh, delimiter=",", ndmin=2)
    return header, data


def write(path: Path, header: list[str], data: np.ndarray) -> Path:
    """Write a table as the dataset's CSV (gzip): integer clocks as integers, accelerations on the LSB grid."""
    cols = []
    for j, name in enumerate(header):
        col = data[:, j]
        if name == "time_us":
            cols.append([str(int(v)) for v in col])
        elif name in ACCEL:
            cols.append([f"{v:.9f}" for v in np.round(col / LSB_M_S2) * LSB_M_S2])
        else:
            cols.append([f"{v:.9g}" for v in col])
    with gzip.open(path, "wt") as fh:
        fh.write(",".join(header) + "\n")
        fh.write("\n".join(",".join(row) for row in zip(*cols)) + "\n")
    return path


def resample(src: Path, out: Path, rate_hz: float, jitter: float = 0.2, seed: int = 0, up: int = 16) -> Path:
    """The log sampled at rate_hz with each interval jittered uniformly by +-jitter of its mean
    (integer microseconds, as the logger's clock). Band-limited: every channel is upsampled `up`
    times by a polyphase FIR (the log's own intervals vary by under 1 %, taken as uniform), then
    read off at the new times, so the noise and vibration keep their spectrum up to the old Nyquist
    (a linear interpolation of the raw samples smooths it and changes the EKF's NIS several-fold)."""
    from scipy.signal import resample_poly

    header, d = read(src)
    t_us = d[:, header.index("time_us")]
    rng = np.random.default_rng(seed)
    n = int((t_us[-1] - t_us[0]) * 1e-6 * rate_hz)
    steps = 1e6 / rate_hz * (1.0 + rng.uniform(-jitter, jitter, n))
    t_new = np.unique(np.round(t_us[0] + np.concatenate([[0.0], np.cumsum(steps)])))
    t_new = t_new[t_new <= t_us[-1]]
    t_fine = t_us[0] + np.arange(len(t_us) * up) * (t_us[-1] - t_us[0]) / ((len(t_us) - 1) * up)
    fine = resample_poly(d, up, 1, axis=0, padtype="line")
    out_d = np.column_stack([np.interp(t_new, t_fine, fine[:, j]) for j in range(d.shape[1])])
    out_d[:, header.index("time_us")] = t_new
    if "time_s" in header:
        out_d[:, header.index("time_s")] = (t_new - t_new[0]) * 1e-6
    return write(out, header, out_d)


def cut(src: Path, out: Path, keep_s: float) -> Path:
    """The log's first keep_s seconds (a log that stops early, e.g. in the middle of the flight)."""
    header, d = read(src)
    t_us = d[:, header.index("time_us")]
    return write(out, header, d[t_us - t_us[0] <= keep_s * 1e6])


def spoil_gyro(src: Path, out: Path, start_s: float, rad_s: float = 30.0, seed: int = 0) -> Path:
    """The gyros replaced from start_s on by noise of rad_s (a failed sensor): a throw no model follows."""
    header, d = read(src)
    t_us = d[:, header.index("time_us")]
    late = t_us - t_us[0] >= start_s * 1e6
    rng = np.random.default_rng(seed)
    for name in GYRO:
        d[late, header.index(name)] = rng.uniform(-rad_s, rad_s, int(late.sum()))
    return write(out, header, d)
