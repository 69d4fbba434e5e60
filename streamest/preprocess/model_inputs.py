"""What the process model reads at each update besides the state, from telemetry, causally and by name.

Three inputs, for the EKF's kernel (ekf/models.INPUT names the parts it packs them into):

- an internal rotor's momentum over the interval ending at each update: h, h' for a rotor the
  model file gives (J_r, axis), or its speed w, w' for one whose k the state estimates (the speed
  channel read through its lag: rotor_speed.py);
- the drift of the model file's known torques ([known_torque]) since the previous update, N m/s;
- g of each telemetry torque term of the state, N m per unit coefficient (from the telemetry
  context, context.py).

The builder carries from span to span what these need: the rotor's last speed, the leak's onset,
the known torque's last time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import effects as fx
from ..config.body import Body
from ..spec.model_file import FilterModel
from ..telemetry.frames import Series, Telemetry
from . import context
from .blocks import Blocks
from .leak_onset import leak_onset_s
from .rotor_speed import channel_speed_rad_s


@dataclass
class ModelInputs:
    """The process model's inputs at each update of a span (inputs()), carried from span to span."""

    model: FilterModel
    body: Body
    rotor_last: tuple | None = None  # (t_s, rotor speed) of the last update, for w' across spans
    leak_onset_s: float = np.nan  # when the leak began (leak_onset.py); nan: not yet known
    known_torque_last_s: float = np.nan  # the last update's time, for the known torque drift across spans

    def inputs(self, tel: Telemetry, b: Blocks, aux_ahead: Series | None = None) -> dict[str, np.ndarray]:
        """name -> (B, width) at each block of b: the rotor's parts, known_torque_drift, and
        torque_term_g (B, 3 T), the telemetry torque terms' g in the state's order."""
        return {**self.rotor(tel, b, aux_ahead), "known_torque_drift": self.known_torque_drift(tel, b.t_s),
                "torque_term_g": self.torque_terms(tel, b.t_s, b.hk_rows, b.gyro_rad_s)}

    def known_torque_drift(self, tel: Telemetry, t_blk: np.ndarray) -> np.ndarray:
        """(blocks, 3) N m/s, tank axes: the drift of the model file's known torques over the
        interval ending at each block, value times the term's change (streamest/effects/).

        The torque state stays the whole external torque (the truth check compares it as such); the
        known part of its change is no longer left to the random walk.
        """
        out = np.zeros((len(t_blk), 3))
        if not self.model.known_torque or not len(t_blk):
            return out
        self.leak_onset(tel, t_blk)
        t_prev = np.r_[t_blk[0] if np.isnan(self.known_torque_last_s) else self.known_torque_last_s, t_blk[:-1]]
        dt = t_blk - t_prev

        def value(tt: np.ndarray) -> np.ndarray:
            ctx = fx.EffectContext(time_since_leak_s=(tt - self.leak_onset_s)[:, None])
            return sum(v * np.broadcast_to(fx.get(name).regressor(ctx), (len(tt), 3)) for name, v in self.model.known_torque)

        out[:] = np.where((dt > 0)[:, None], (value(t_blk) - value(t_prev)) / np.where(dt > 0, dt, 1.0)[:, None], 0.0)
        self.known_torque_last_s = float(t_blk[-1])
        return out

    def leak_onset(self, tel: Telemetry, t_blk: np.ndarray) -> float:
        """When the leak began (leak_onset.py), as far as the telemetry so far tells."""
        if np.isnan(self.leak_onset_s):
            hk = tel.housekeeping
            self.leak_onset_s = leak_onset_s(tel.events, float(hk.hpt_bar[0]) if len(hk) else np.nan, float(t_blk[0]))
        self.leak_onset_s = min([self.leak_onset_s] + [e.t_s for e in tel.events if e.kind == "tank_open"])
        return self.leak_onset_s

    def torque_terms(self, tel: Telemetry, t_blk: np.ndarray, rows: np.ndarray,
                     gyro_rad_s: np.ndarray | None = None) -> np.ndarray:
        """(blocks, 3 T): g of each torque term of the state whose term is telemetry (a
        state-dependent one is computed by the kernel, zeros here), from the blocks' housekeeping
        rows (the telemetry context) and the time since the leak."""
        names = self.model.layout.torque_terms
        out = np.zeros((len(t_blk), 3 * len(names)))
        telemetry = [(k, fx.get(n)) for k, n in enumerate(names) if not fx.get(n).state_dependent]
        if not telemetry or not len(t_blk):
            return out
        ctx = context.from_rows(rows, self.body, time_since_leak_s=t_blk - self.leak_onset(tel, t_blk),
                                t_s=t_blk, gyro_rad_s=gyro_rad_s)
        for k, e in telemetry:
            out[:, 3 * k:3 * k + 3] = np.broadcast_to(e.regressor(ctx), (len(t_blk), 3))
        return out

    def rotor(self, tel: Telemetry, b: Blocks, aux_ahead: Series | None = None) -> dict[str, np.ndarray]:
        """An internal rotor over the interval ending at each block, by name: rotor_h, rotor_h_dot for
        a rotor the model file gives, rotor_speed, rotor_speed_dot for one in the state; {} without one.

        w is the block mean of the rotor's speed (its channel interpolated to the frame times, its lag
        taken out: rotor_speed.py, body.rotors; aux_ahead, the held-back tail's channel, for the
        reading past the piece's end), held at the interval's mean, and w' its change from the
        previous block over the interval, so that the prediction between two blocks exchanges
        exactly the momentum the rotor took.
        """
        rotor = self.model.rotor
        if rotor is None:
            return {}
        aux = tel.aux
        if aux is None or rotor.channel not in aux.accel_names:
            have = ", ".join(aux.accel_names) if aux is not None else "none"
            raise ValueError(f"the model's rotor needs the auxiliary channel {rotor.channel!r}; "
                             f"the recording has {have}")
        if aux_ahead is not None and len(aux_ahead.t_ns):  # the channel's lag reads a little past the piece
            aux = Series.concat([aux, aux_ahead], "Auxiliary", aux.accel_names)
        w_r = channel_speed_rad_s(b.frames.t_ns, aux, rotor.channel, self.body)
        starts, t_blk = b.starts, b.t_s
        ends = np.r_[starts[1:], len(w_r)]
        w = np.add.reduceat(w_r, starts) / (ends - starts)
        prev_t, prev_w = (t_blk[0], w[0]) if self.rotor_last is None or b.restarted else self.rotor_last
        t_prev = np.r_[prev_t, t_blk[:-1]]
        w_prev = np.r_[prev_w, w[:-1]]
        dt = t_blk - t_prev
        w_mid = 0.5 * (w + w_prev)
        w_dot = np.where(dt > 0, (w - w_prev) / np.where(dt > 0, dt, 1.0), 0.0)
        self.rotor_last = (t_blk[-1], w[-1])
        if rotor.axis is None:
            return {"rotor_speed": w_mid, "rotor_speed_dot": w_dot}
        k = rotor.inertia_kg_m2 * rotor.axis
        return {"rotor_h": np.outer(w_mid, k), "rotor_h_dot": np.outer(w_dot, k)}
