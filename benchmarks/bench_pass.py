"""Benchmark: issue 4's acceptance figures on the simulated `pass` (6 h, spin plateaus 0.05-0.6 rad/s).

Prints, against the simulation truth (scoring only):
  - the final error, sigma and z of every state, beside the targets (rate <= 1e-5 rad/s, c.m.
    <= 1 mm in the observed directions, bias <= 5e-6 m/s^2, A/C and B/C within 0.5 %);
  - the rate error at the end of each spin plateau, with the accelerometer array and with the
    gyros alone (what the array adds);
  - the information limit: the same filter with no process noise outside manoeuvres (the
    dynamics taken as exact: the covariance is then the inverse Fisher information of this
    measurement model for the same data, linearised at the estimate), and how far the production
    filter's sigma is from it;
  - the smoother's rate error over the pass beside the filter's.
Run:  python benchmarks/bench_pass.py [--recording FILE.mcap] [--seed N]
"""

from __future__ import annotations

import argparse
import re
import tempfile
import time
from pathlib import Path

import numpy as np

import streamest
from streamest.config.builtin import builtin_path
from streamest.ekf.replay import replay as ekf_replay
from streamest.telemetry.mcap_io import Recording

PLATEAU_ENDS_S = (2690.0, 7190.0, 9890.0, 16490.0, 19190.0, 21590.0)  # just before each manoeuvre, and the end


def model_variant(tmp: Path, name: str, section: str, subs: dict[str, str]) -> Path:
    """The built-in model file with lines of one [section] replaced (regex -> replacement)."""
    text = builtin_path("filter.toml").read_text()
    head, _, rest = text.partition(f"[{section}]")
    body, nxt, tail = rest.partition("\n[")
    for pat, rep in subs.items():
        body = re.sub(pat, rep, body, flags=re.M)
    text = head + f"[{section}]" + body + nxt + tail
    out = tmp / f"{name}.toml"
    out.write_text(text)
    return out


def rate_at(run, kin, times):
    """Filtered rate error and sigma (rad/s, norm over axes) at the given times."""
    t = np.concatenate(run.trace_t)
    X, S = np.concatenate(run.trace_x), np.concatenate(run.trace_sig)
    r = run.model.layout.slices["rate_rad_s"]
    rows = []
    for ts in times:
        i = min(np.searchsorted(t, ts), len(t) - 1)
        ref = kin.rate_rad_s[min(np.searchsorted(kin.t_s, t[i]), len(kin) - 1)]
        rows.append((t[i], np.linalg.norm(X[i, r] - ref), np.linalg.norm(S[i, r])))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recording")
    ap.add_argument("--seed", type=int)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="streamest-bench-pass-"))
    path = Path(args.recording) if args.recording else streamest.simulate("pass", tmp / "pass.mcap", seed=args.seed).path
    t0 = time.perf_counter()
    r = streamest.replay(path, smooth=True)
    print(f"pass: {r['frames']} frames, replay + smoother {time.perf_counter() - t0:.1f} s")
    tc, fin = r["truth_check"], r["final"]
    print(f"{'state':<24} {'error':>10} {'sigma':>10} {'z':>6}  target")
    targets = {"rate_rad_s": 1e-5, "cm_m": 1e-3, "accel_bias_at_ref_m_s2": 5e-6}
    for name, c in tc.items():
        for j, (e, s, z) in enumerate(zip(c["error"], c["sigma"], c["z"])):
            tgt = ""
            if name in targets:
                observed = not (name == "cm_m" and f"cm_m[{'xyz'[j]}]" in r["not_yet_observed"])
                tgt = (f"<= {targets[name]:.0e}: {'met' if abs(e) <= targets[name] else 'NOT met'}" if observed
                       else "not observed (held by its prior)")
            if name == "inertia_ratios":
                v = list(fin["inertia_ratios"].values())[j]["value"]
                tgt = f"{abs(e) / v * 100:.3f} % (<= 0.5 %: {'met' if abs(e) / v <= 5e-3 else 'NOT met'})"
            print(f"{name + f'[{j}]':<24} {e:>10.2e} {s:>10.2e} {z:>6.1f}  {tgt}")
    worst = max(abs(z) for c in tc.values() for z in c["z"])
    print(f"largest |z| {worst:.1f} (every state within 3 sigma: {'yes' if worst <= 3 else 'NO'})")

    kin = Recording(path).read_truth()["/truth/kinematics"]
    full = ekf_replay(path)
    gyro = ekf_replay(path, model_variant(tmp, "gyro_only", "measurement", {r"^accelerometers = true": "accelerometers = false"}))
    print("rate at the end of each plateau, |error| / |sigma| (rad/s): with the accelerometer array | gyros alone")
    for (t, e, s), (_, eg, sg) in zip(rate_at(full, kin, PLATEAU_ENDS_S), rate_at(gyro, kin, PLATEAU_ENDS_S)):
        print(f"  t = {t:7.0f} s  {e:.1e} / {s:.1e}  |  {eg:.1e} / {sg:.1e}   (sigma {sg / s:.1f}x smaller with the array)")

    info = ekf_replay(path, model_variant(tmp, "no_process_noise", "process_noise_density",
                                          {r"^(\w+) *= *[0-9.eE+-]+": r"\1 = 0.0"}))
    L = full.model.layout
    sf, si = np.sqrt(np.diag(full.P)), np.sqrt(np.diag(info.P))
    print("final sigma: production filter / information limit (no process noise outside manoeuvres)")
    for block in ("rate_rad_s", "inertia_ratios", "cm_m", "accel_bias_m_s2", "accel_scale", "gyro_bias_rad_s"):
        sl = L.slices[block]
        print(f"  {block:<18} " + "  ".join(f"{a:.1e}/{b:.1e} ({a / b:.1f}x)" for a, b in zip(sf[sl], si[sl])))
    ir = L.slices["inertia_ratios"]
    print(f"  A/C relative sigma: filter {sf[ir][0] / full.x[ir][0] * 100:.3f} %, limit {si[ir][0] / info.x[ir][0] * 100:.3f} %")
    sm = r["smoothed"]["truth_check"]
    print(f"rate rms error over the pass (rad/s): filtered {np.round(sm['filtered']['rate_rms_error_rad_s'], 7)}, "
          f"smoothed {np.round(sm['smoothed']['rate_rms_error_rad_s'], 7)}")


if __name__ == "__main__":
    main()
