"""Benchmark: the EKF replay of `mission` (~2.8 M frames) from MCAP to final estimates on one
core, and a plain filterpy ExtendedKalmanFilter loop with the same models over the first blocks
of the same data, for the ratio; then, in a child process (for its own peak memory), the same
replay with the RTS smoother. Targets (issue 4): >= 10,000x real time (floor 1,000x), peak
memory <= 500 MB, <= 2 GB with --smooth.
Run:  python benchmarks/bench_replay.py [--recording FILE.mcap]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import streamest
from streamest.ekf import kernel_inputs, models
from streamest.ekf.state import initial_state
from streamest.model.inertia import principal_axes
from streamest.telemetry.mcap_io import Recording


NO_ROTOR = np.zeros(models.INPUTS)  # the models' inputs ([h, h', w, w'] of a rotor, a known torque drift): Sloshsat has none


def filterpy_loop(path: Path, blocks: int) -> float:
    """Seconds per 1/3 s block for filterpy's EKF with the same process and measurement models."""
    from filterpy.kalman import ExtendedKalmanFilter

    rec = Recording(path)
    body = rec.body()
    from streamest.spec.model_file import load_model

    model = load_model(body)
    L = model.layout
    tel = rec.read(600, 600 + blocks / 3 + 1)
    f = tel.frames
    nb = model.average_frames
    a = f.accel_counts[: blocks * nb] * body.stack("counts_to_m_s2")
    a = a.reshape(blocks, nb, -1).mean(axis=1)
    g = f.gyro_rad_s[: blocks * nb].astype(float).reshape(blocks, nb, 3).mean(axis=1)
    x0, P0 = initial_state(model, body, g[0])
    p = principal_axes(body.preflight_inertia_kg_m2)
    geo = models.Geometry(body.stack("direction"), body.stack("position_m"), np.ascontiguousarray(body.gyro.axes),
                          body.cm_predicted_m, p.axes, body.preflight_major_moment_kg_m2,
                          p.moments_kg_m2[:2] / body.preflight_major_moment_kg_m2)
    ix, tm = kernel_inputs.index(L), kernel_inputs.terms(L, body)
    X_lin = np.zeros((body.n_accel, len(L.accel_terms)))
    n, dt = L.n, nb / body.sample_rate_hz

    class Ekf(ExtendedKalmanFilter):
        def predict_x(self, u=0):
            out = np.empty(n)
            models.propagate(self.x, dt, ix, geo, tm, NO_ROTOR, out)
            self.x = out

    ekf = Ekf(dim_x=n, dim_z=1)
    ekf.x, ekf.P, ekf.Q = x0.copy(), P0.copy(), np.diag(L.process_noise_density ** 2 * dt)
    A = np.empty((3, n))
    t0 = time.perf_counter()
    for b in range(blocks):
        models.rate_dot_jacobian(ekf.x, ix, geo, tm, NO_ROTOR, A)
        F = np.eye(n)
        F[0:3] += A * dt + 0.5 * (A[:, 0:3] * dt) @ (A * dt)
        ekf.F = F
        ekf.predict()
        for k in range(body.n_accel):
            def hx(xx, k=k):
                wd, AA, h = np.empty(3), np.empty((3, n)), np.empty(n)
                models.rate_dot(xx, ix, geo, tm, NO_ROTOR, wd)
                models.rate_dot_jacobian(xx, ix, geo, tm, NO_ROTOR, AA)
                return models.accel_measurement(xx, k, ix, geo, tm, X_lin, wd, AA, h), h
            ekf.update(np.array([a[b, k]]), lambda xx: hx(xx)[1][None, :], lambda xx: np.array([hx(xx)[0]]),
                       R=1e-9)
    return (time.perf_counter() - t0) / blocks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recording")
    args = ap.parse_args()
    if args.recording:
        path = Path(args.recording)
    else:
        path = Path(tempfile.mkdtemp(prefix="streamest-bench-replay-")) / "mission.mcap"
        streamest.simulate("mission", path)
    streamest.replay(streamest.simulate("steady", path.with_name("warm.mcap"), hours=0.05, force=True).path)  # compile
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    r = streamest.replay(path)
    wall = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    telemetry_s = r["frames"] / 30.0
    print(f"EKF replay of {path.name}: {r['frames']} frames ({telemetry_s / 3600:.2f} h) in {wall:.1f} s -> "
          f"{telemetry_s / wall:.0f}x real time; peak memory {rss:.0f} MB (before {rss0:.0f} MB)")
    per_block = wall / (r["frames"] / 10)
    fp = filterpy_loop(path, 300)
    print(f"per 1/3 s block: streamest {per_block * 1e6:.1f} us, filterpy loop (accelerometer updates only, "
          f"same models) {fp * 1e6:.0f} us -> {fp / per_block:.0f}x")
    if "truth_check" in r:
        worst = {k: round(max(abs(z) for z in v["z"]), 1) for k, v in r["truth_check"].items()}
        print(f"final |z| against the truth: {worst}")
    child = ("import json, resource, sys, time, streamest\n"
             "t0 = time.perf_counter(); r = streamest.replay(sys.argv[1], smooth=True)\n"
             "print(json.dumps({'wall': time.perf_counter() - t0, 'samples': r['smoothed']['samples'],"
             " 'rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))")
    out = subprocess.run([sys.executable, "-c", child, str(path)], check=True, capture_output=True, text=True)
    sm = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"with --smooth: {sm['wall']:.1f} s ({telemetry_s / sm['wall']:.0f}x real time), {sm['samples']} smoothed "
          f"samples, peak memory {sm['rss_mb']:.0f} MB")


if __name__ == "__main__":
    main()
