"""Attitude quaternions: q = [w, x, y, z] maps body vectors to inertial, v_i = q v_b q*."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def qmul(p, q, out):
    """out = p (x) q (Hamilton product)."""
    w = p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3]
    x = p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2]
    y = p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1]
    z = p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0]
    out[0] = w
    out[1] = x
    out[2] = y
    out[3] = z


@njit(cache=True, nogil=True)
def propagate(q, rate, dt, out):
    """out = q (x) exp(rate dt / 2): exact for a body rate constant over dt, norm kept at 1."""
    wx, wy, wz = rate[0] * dt, rate[1] * dt, rate[2] * dt
    angle = np.sqrt(wx * wx + wy * wy + wz * wz)
    if angle < 1e-12:
        d0, sa = 1.0, 0.5
    else:
        d0, sa = np.cos(0.5 * angle), np.sin(0.5 * angle) / angle
    d1, d2, d3 = wx * sa, wy * sa, wz * sa
    w = q[0] * d0 - q[1] * d1 - q[2] * d2 - q[3] * d3
    x = q[0] * d1 + q[1] * d0 + q[2] * d3 - q[3] * d2
    y = q[0] * d2 - q[1] * d3 + q[2] * d0 + q[3] * d1
    z = q[0] * d3 + q[1] * d2 - q[2] * d1 + q[3] * d0
    norm = np.sqrt(w * w + x * x + y * y + z * z)
    out[0] = w / norm
    out[1] = x / norm
    out[2] = y / norm
    out[3] = z / norm


def rotate_to_body(q: np.ndarray, v_inertial: np.ndarray) -> np.ndarray:
    """Body-frame components of an inertial vector for quaternions q (N, 4): R(q)^T v."""
    q = np.atleast_2d(q)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    v = np.asarray(v_inertial, float)
    # R^T v with R the body-to-inertial rotation matrix of q.
    r00 = 1 - 2 * (y * y + z * z); r01 = 2 * (x * y - w * z); r02 = 2 * (x * z + w * y)
    r10 = 2 * (x * y + w * z); r11 = 1 - 2 * (x * x + z * z); r12 = 2 * (y * z - w * x)
    r20 = 2 * (x * z - w * y); r21 = 2 * (y * z + w * x); r22 = 1 - 2 * (x * x + y * y)
    return np.stack([r00 * v[0] + r10 * v[1] + r20 * v[2],
                     r01 * v[0] + r11 * v[1] + r21 * v[2],
                     r02 * v[0] + r12 * v[1] + r22 * v[2]], axis=-1)


def sun_azimuth_rad(q: np.ndarray, sun_inertial: np.ndarray) -> np.ndarray:
    """The sun's azimuth about tank Y (N,), rad: atan2(s_x, s_z) of its body-frame direction s (pi: facing -Z)."""
    s = rotate_to_body(q, sun_inertial)
    return np.arctan2(s[:, 0], s[:, 2])
