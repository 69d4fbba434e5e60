"""The MSS unit as built: misaligned sensitive axes and gyro scale errors, drawn per hardware seed.

A real unit is never the drawing: each accelerometer's sensitive axis (and its pendulous axis,
which turns with it as one rigid sensor frame) is off by a small rotation, and each gyro axis is
tilted and has a scale error. The ranges are the world file's [hardware] table; one draw per
hardware seed, recorded in the truth (streamest.simulation "hardware"). `ideal` keeps the
drawing's axes and the world's [gyro] scale_error (the unit of the tests that need it).

Angles (rad) of accelerometer j along the two directions perpendicular to its sensitive axis s:
p = effects.geometry.tilt_directions(s) and s x p (the directions of the accel_misalignment and
accel_misalignment_2 effects, so a filter that carries those terms estimates exactly these angles
to first order). Gyro axis i tilts toward the other two tank axes by gyro_misalignment_rad[i, k]
(zero diagonal).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config.body import Body
from ..config.tables import Table
from ..effects.geometry import tilt_directions

KEYS = ("accel_misalignment_rad", "gyro_misalignment_rad", "gyro_scale_error")


@dataclass(frozen=True)
class HardwareRanges:
    """[hardware]: the magnitude ranges [low, high] a unit is drawn from (per sensor, per axis)."""

    accel_misalignment_rad: tuple[float, float] = (0.5e-3, 1.5e-3)  # the total tilt of a sensitive axis
    gyro_misalignment_rad: tuple[float, float] = (1.0e-4, 2.0e-4)   # each off-axis element
    gyro_scale_error: tuple[float, float] = (1.0e-4, 2.0e-4)        # each axis, either sign


def ranges_from_table(t: Table | None) -> HardwareRanges:
    """The [hardware] table of a world file (absent: the defaults above), each [low, high] with 0 <= low <= high."""
    if t is None:
        return HardwareRanges()
    vals = {}
    for k in KEYS:
        if t.has(k):
            v = t.vector(k, 2)
            if not (0.0 <= v[0] <= v[1]):
                raise t.error(k, f"must be [low, high] with 0 <= low <= high, got {v.tolist()}")
            vals[k] = (float(v[0]), float(v[1]))
    t.finish()
    return HardwareRanges(**vals)


@dataclass(frozen=True)
class Hardware:
    """One unit: accelerometer tilts (M, 2) along (p, s x p), gyro misalignment (3, 3), gyro scale (3,)."""

    ideal: bool
    seed: int | None
    accel_tilt_rad: np.ndarray
    gyro_misalignment_rad: np.ndarray
    gyro_scale_error: np.ndarray

    def sensitive_axes(self, S: np.ndarray) -> np.ndarray:
        """The true unit sensitive axes (M, 3) of nominal axes S: s turned by the tilts toward p and s x p."""
        S = np.asarray(S, float)
        P = tilt_directions(S)
        out = S + self.accel_tilt_rad[:, :1] * P + self.accel_tilt_rad[:, 1:] * np.cross(S, P)
        return out / np.linalg.norm(out, axis=1, keepdims=True)

    def gyro_axes(self, G: np.ndarray) -> np.ndarray:
        """The true gyro axes (rows, 3 x 3) of nominal axes G: each row plus its tilts toward the tank axes."""
        out = np.asarray(G, float) + self.gyro_misalignment_rad
        return out / np.linalg.norm(out, axis=1, keepdims=True)

    def to_dict(self, names: tuple[str, ...], gyro_names: tuple[str, ...]) -> dict:
        """JSON-ready record for the truth."""
        return {"ideal": self.ideal, "seed": self.seed,
                "accel_misalignment_rad": {n: {"accel_misalignment": float(a), "accel_misalignment_2": float(b)}
                                           for n, (a, b) in zip(names, self.accel_tilt_rad)},
                "gyro_misalignment_rad": self.gyro_misalignment_rad.tolist(),
                "gyro_scale_error": dict(zip(gyro_names, self.gyro_scale_error.tolist()))}


def ideal(body: Body, gyro_scale_error: np.ndarray) -> Hardware:
    """The drawing's axes, and the world file's gyro scale error."""
    m = body.n_accel
    return Hardware(True, None, np.zeros((m, 2)), np.zeros((3, 3)), np.asarray(gyro_scale_error, float))


def draw(body: Body, ranges: HardwareRanges, seed: int) -> Hardware:
    """A unit drawn from the ranges: each tilt's magnitude uniform in its range, its direction uniform
    about the axis; each gyro off-axis element and scale error uniform in magnitude, either sign."""
    # A stream of its own (not the noise's): the same hardware seed gives the same unit whatever else changes.
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x4A5D]))
    m = body.n_accel
    mag = rng.uniform(*ranges.accel_misalignment_rad, m)
    ang = rng.uniform(0.0, 2.0 * np.pi, m)
    tilt = np.column_stack([mag * np.cos(ang), mag * np.sin(ang)])

    def signed(lo_hi, shape):
        return rng.uniform(*lo_hi, shape) * rng.choice([-1.0, 1.0], shape)

    gm = signed(ranges.gyro_misalignment_rad, (3, 3))
    np.fill_diagonal(gm, 0.0)
    return Hardware(False, seed, tilt, gm, signed(ranges.gyro_scale_error, 3))
