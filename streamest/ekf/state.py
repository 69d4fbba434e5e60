"""The filter's state between spans (EkfRun), its prior, and the places where part of it starts afresh.

A new pass after a long gap starts the motion afresh and carries the calibration; the inertia
acquisition (acquisition.py) restarts the inertia and torque from the first quiet stretch's
Eqs. 9-15. Each returns the rows it set afresh, for the smoother.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import effects as fx
from ..config.body import Body
from ..model.inertia import principal_axes
from ..preprocess import hk_dynamics
from ..preprocess.blocks import BlockBuilder
from ..preprocess.model_inputs import ModelInputs
from ..preprocess.stream import SpanStream
from ..spec.model_file import FilterModel
from . import acquisition
from .smoother import Calls


@dataclass
class EkfRun:
    """The filter's state between spans, and what it has recorded."""

    model: FilterModel
    body: Body
    x: np.ndarray
    P: np.ndarray
    t_last: float = np.nan
    stats: np.ndarray = field(default_factory=lambda: np.zeros((3, 0)))  # the counters (filter.STATS, sensors)
    trace_t: list = field(default_factory=list)
    trace_x: list = field(default_factory=list)
    trace_sig: list = field(default_factory=list)
    frames: int = 0
    trace_stats: list = field(default_factory=list)  # cumulative (filter.OUT, sensors) counters at each output sample
    restarts: int = 0  # new passes after long gaps
    calls: Calls | None = None  # with replay(smooth=True): the filter's calls, for the smoother to re-run
    smoothed: object = None  # smoother.Smoothed after replay(smooth=True)
    acquisition: acquisition.Acquisition = field(default_factory=acquisition.Acquisition)
    before_afresh: tuple | None = None  # (x, P) just before replay(afresh_at=...) restarted a block
    noise_var: tuple | None = None  # measured (accel (M,), gyro (3,)) variances of one update (ekf/noise.py)
    window_s: tuple | None = None  # the window filtered (given, or the recording's free flight)
    blocks: BlockBuilder | None = None  # the causal block builder (preprocess/blocks.py), made from model and body
    stream: SpanStream | None = None  # the spans cut into pieces, each span's tail held back (preprocess/stream.py)
    inputs: ModelInputs | None = None  # the process model's inputs from telemetry (preprocess/model_inputs.py)

    def __post_init__(self) -> None:
        if self.blocks is None:
            L = self.model.layout
            dyn = any(fx.traced.is_traced(t) and "housekeeping_dynamics" in fx.get(t).signals
                      for t in (*L.accel_terms, *L.torque_terms))
            self.blocks = BlockBuilder(self.body, self.model.average_frames, self.model.switch_on_s,
                                       self.model.settle_s, self.model.use_accelerometers,
                                       dynamics=hk_dynamics.HkDynamics() if dyn else None)
        if self.stream is None:
            self.stream = SpanStream(self.body, self.model.average_frames)
        if self.inputs is None:
            self.inputs = ModelInputs(self.model, self.body)

    @property
    def duplicates(self) -> int:
        """Frames dropped as duplicated or out of order."""
        return self.blocks.duplicates


def initial_state(model: FilterModel, body: Body, first_rate_rad_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The prior: the first second's gyro rate, the predicted c.m., the preflight inertia, zeros."""
    L = model.layout
    x = np.zeros(L.n)
    x[L.slices["rate_rad_s"]] = first_rate_rad_s
    if L.has("cm_m"):
        x[L.slices["cm_m"]] = body.cm_predicted_m
    p = principal_axes(body.preflight_inertia_kg_m2)
    if L.has("inertia_ratios"):
        x[L.slices["inertia_ratios"]] = p.moments_kg_m2[:2] / body.preflight_major_moment_kg_m2
    return x, np.diag(L.initial_sigma ** 2)


def set_afresh(run: EkfRun, name: str, value: np.ndarray, sigma: np.ndarray, mask: np.ndarray) -> None:
    """A state block starts again: its value, its sigma, no correlation with the rest (marked in mask)."""
    sl = run.model.layout.slices[name]
    run.x[sl] = value
    run.P[sl, :] = 0.0
    run.P[:, sl] = 0.0
    run.P[sl, sl] = np.diag(np.asarray(sigma, float) ** 2)
    mask[sl] = True


RESTART_BLOCKS = ("rate_rad_s", "torque_N_m")  # what a new pass starts afresh


def restart(run: EkfRun, gyro_mean_rad_s: np.ndarray) -> np.ndarray:
    """A new pass after a long gap: the motion starts afresh, the calibration carries over.

    The rate is taken from the gyros (less the estimated bias) with its prior uncertainty and no
    correlation with the rest; the torque likewise; the c.m. is loosened as after a manoeuvre.
    The filter does not predict through the gap. Returns the rows set afresh (for the smoother).
    """
    L, model = run.model.layout, run.model
    G = np.linalg.pinv(run.body.gyro.axes)
    bias = run.x[L.slices["gyro_bias_rad_s"]] if L.has("gyro_bias_rad_s") else np.zeros(3)
    mask = np.zeros(L.n, bool)
    for name in RESTART_BLOCKS:
        if L.has(name):
            value = (gyro_mean_rad_s - bias) @ G.T if name == "rate_rad_s" else 0.0
            set_afresh(run, name, value, L.initial_sigma[L.slices[name]], mask)
    if L.has("cm_m"):
        sl = L.slices["cm_m"]
        run.P[sl, sl] += np.eye(3) * model.manoeuvre_cm_density ** 2 * model.settle_s
    run.t_last = np.nan
    run.restarts += 1
    return mask


def acquire(run: EkfRun, Q0: np.ndarray) -> np.ndarray | None:
    """Restart the inertia (and torque) from Eqs. 9-15 on the acquisition stretch; the rows reset."""
    L, model, acq = run.model.layout, run.model, run.acquisition
    bias = run.x[L.slices["gyro_bias_rad_s"]] if L.has("gyro_bias_rad_s") else np.zeros(3)
    est, reason = acquisition.identify(acq, run.body, Q0, bias)
    t_end = acq.t_s[-1]
    acq.done = True
    acq.t_s, acq.rate_rad_s = [], []
    if est is None:
        acq.result = {"t_s": t_end, "used": False, "reason": reason}
        return None
    C = run.body.preflight_major_moment_kg_m2
    values = {"inertia_ratios": est.moments_kg_m2[:2] / C}
    sigmas = {"inertia_ratios": np.full(2, model.acquire_ratio_sigma)}
    if L.has("inertia_axes_rad"):
        values["inertia_axes_rad"] = acquisition.axes_rotation(Q0, est.axes)
        sigmas["inertia_axes_rad"] = np.asarray(model.acquire_axes_sigma_rad, float)
    if L.has("torque_N_m"):  # the torque learnt so far compensated the old axes
        values["torque_N_m"] = est.torque_tank_N_m
        sigmas["torque_N_m"] = L.initial_sigma[L.slices["torque_N_m"]]
    mask = np.zeros(L.n, bool)
    for name, v in values.items():
        set_afresh(run, name, v, sigmas[name], mask)
    acq.result = {"t_s": t_end, "used": True, "inertia_ratios": values["inertia_ratios"].tolist(),
                  "inertia_axes_rad": values.get("inertia_axes_rad", np.zeros(3)).tolist(),
                  "torque_N_m": values.get("torque_N_m", np.zeros(3)).tolist()}
    return mask
