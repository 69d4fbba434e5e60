"""The MSS sensors: accelerometers from the true readings to raw counts, gyros, housekeeping.

Accelerometer chain, per sample (Eq. numbers of the paper):
    a_n (Eq. 16, from the dynamics) + a_err (Eq. 20 + extra effects) + dip shift + switch-on
    transient + white noise  -> 3 Hz low-pass -> a_out  -> Eq. 1 inverted -> a_in
    -> quantised to counts, saturated at +-counts_limit; telemetry spikes replace a few samples.
"""

from __future__ import annotations

import numpy as np

from ..config.body import Body
from ..model import error_model
from ..model.sensor_output import LowPass, lowpass_noise_gain, output_to_input
from .hardware import Hardware
from .world import World

# (a stream added later goes last: spawning more children leaves the earlier ones' draws as they were)
STREAMS = ("accel_noise", "gyro_noise", "hk_noise", "spike_where", "spike_value", "gyro_temperature_noise")


class RandomStreams:
    """Independent generators per purpose, so a run does not depend on how it is chunked."""

    def __init__(self, seed: int) -> None:
        children = np.random.SeedSequence(seed).spawn(len(STREAMS))
        self.rng = {name: np.random.default_rng(c) for name, c in zip(STREAMS, children)}

    def __getitem__(self, name: str) -> np.random.Generator:
        return self.rng[name]


class Accelerometers:
    """The accelerometer chain with its filter state (reset at each MSS switch-on)."""

    def __init__(self, body: Body, world: World, streams: RandomStreams) -> None:
        self.body = body
        self.world = world
        self.rng = streams
        self.filters = [LowPass(a.lowpass_hz, body.sample_rate_hz, 1, a.lowpass_order)
                        for a in body.accelerometers]
        gains = np.array([lowpass_noise_gain(a.lowpass_hz, body.sample_rate_hz, a.lowpass_order)
                          for a in body.accelerometers])
        self.noise_in = body.stack("noise_m_s2") / gains  # white-noise rms ahead of the filter
        self.coeffs = world.eq20_coefficients
        self.bias_poly = body.stack("bias_poly_m_s2")
        self.scale_poly = body.stack("scale_poly")
        self.t_ref = body.stack("t_ref_degC")
        self.lsb = body.stack("counts_to_m_s2")
        self.limit = np.array([a.counts_limit for a in body.accelerometers])
        self.dip_k = np.array([a.dip_shift_m_s2_per_V for a in world.accel])
        self.switch_on = np.array([a.switch_on_bias_m_s2 for a in world.accel])

    def switch_on_reset(self) -> None:
        """The MSS was switched on: the analog filters start afresh."""
        for f in self.filters:
            f.reset()

    def in_flight_error(self, a_n: np.ndarray, T: np.ndarray, T_b: np.ndarray, hpt: np.ndarray,
                        effects: np.ndarray | None) -> np.ndarray:
        """a_err (N, M), m/s^2: Eq. 20 with the true coefficients, plus extra effects."""
        err = error_model.error(self.coeffs, T, T_b[:, None], hpt[:, None], a_n)
        return err if effects is None else err + effects

    def counts(self, a_n: np.ndarray, a_err: np.ndarray, T: np.ndarray, dip_V: np.ndarray,
               t_since_on_s: np.ndarray) -> np.ndarray:
        """Raw counts (N, M) from the true reading and error, through noise, filter, Eq. 1, ADC."""
        n, m = a_n.shape
        transient = self.switch_on[None, :] * np.exp(-t_since_on_s / self.world.switch_on_time_s)[:, None]
        noise = self.rng["accel_noise"].standard_normal((n, m)) * self.noise_in
        x = a_n + a_err - self.dip_k * dip_V[:, None] + transient + noise
        a_out = np.hstack([f(x[:, j:j + 1]) for j, f in enumerate(self.filters)])
        a_in = output_to_input(a_out, T, self.bias_poly, self.scale_poly, self.t_ref)
        counts = np.clip(np.rint(a_in / self.lsb), -self.limit, self.limit).astype(np.int32)
        self._spikes(counts)
        return counts

    def _spikes(self, counts: np.ndarray) -> None:
        rate = self.world.spike_rate_per_sample
        where = self.rng["spike_where"].random(counts.shape) < rate
        k = int(where.sum())
        if k:
            u = self.rng["spike_value"].random(k)
            lim = np.broadcast_to(self.limit, counts.shape)[where]
            # Half of the spikes hit the rails (saturated samples), half land anywhere.
            val = np.where(u < 0.25, lim, np.where(u < 0.5, -lim, np.rint((4 * u - 3) * lim)))
            counts[where] = val.astype(np.int32)


class Gyros:
    """Gyro outputs: the unit's (misaligned) axes, (1 + scale error) along each, bias, white noise, extra effects."""

    def __init__(self, body: Body, world: World, streams: RandomStreams, hardware: Hardware) -> None:
        self.axes = hardware.gyro_axes(body.gyro.axes)
        self.noise = body.gyro.noise_rad_s
        self.bias = world.gyro_bias_rad_s
        self.scale = hardware.gyro_scale_error
        self.rng = streams

    def output(self, rate: np.ndarray, effects: np.ndarray | None) -> np.ndarray:
        """Gyro readings (N, 3), rad/s, float32 as telemetered."""
        true = rate @ self.axes.T
        out = true * (1.0 + self.scale) + self.bias + self.rng["gyro_noise"].standard_normal(true.shape) * self.noise
        if effects is not None:
            out = out + effects
        return out.astype(np.float32)


def housekeeping_values(T: np.ndarray, T_b: np.ndarray, hpt: np.ndarray, V: np.ndarray, dip_V: np.ndarray,
                        T_g: np.ndarray, world: World, streams: RandomStreams) -> dict[str, np.ndarray]:
    """Telemetered housekeeping at the given samples: true values plus noise and quantisation."""
    rng = streams["hk_noise"]
    n, m = T.shape
    w = world
    # One draw of n*(m+3) normals per call keeps the stream independent of chunking.
    z = rng.standard_normal((n, m + 3))
    temp = T + w.temperature_noise_degC * z[:, :m] - w.power["temperature_dip_degC_per_V"] * dip_V[:, None]
    box = T_b + w.box["noise_degC"] * z[:, m]
    h = hpt + w.hpt_noise_bar * z[:, m + 1]
    if w.hpt_quantum_bar > 0:
        h = np.rint(h / w.hpt_quantum_bar) * w.hpt_quantum_bar
    h = np.maximum(h, 0.0)
    volt = V + w.power["noise_V"] * z[:, m + 2]
    gyro = (T_g + w.gyro_block["noise_degC"] * streams["gyro_temperature_noise"].standard_normal(n)
            if w.gyro_block is not None else T_g)  # nan: the unit does not telemeter it
    return {"accel_temperature_degC": temp.astype(np.float32), "box_temperature_degC": box.astype(np.float32),
            "hpt_bar": h.astype(np.float32), "bus_voltage_V": volt.astype(np.float32),
            "gyro_temperature_degC": gyro.astype(np.float32)}
