"""Benchmark: the live monitor on loopback UDP (issue 5).

1. Sustained throughput: `streamest play` in its own process sends a simulated pass at 100x real
   time (3,000 frames/s) and faster into a monitor; prints frames sent, passed to the EKF and
   lost, and how busy the monitor's core was (it polls as fast as packets come).
2. Latency at 30 Hz (1x): packet received -> estimate published (the loop's processing), p50/p99,
   target p99 <= 20 ms; and the data delay by design (the sample time of the newest frame
   received minus that of the estimate published: the EKF's 1 s hold-back plus the reorder window).
3. Whether the link kept up: frames the player sent against frames the monitor passed on, lost
   (each frame the sender sent and the monitor never got), gaps, and the monitor's idle end.
Run:  python benchmarks/bench_monitor.py [--hours 0.5] [--speeds 100,400,1000,2000] [--latency-s 60]
      python benchmarks/bench_monitor.py --recording mission.mcap --speeds 1000 --latency-s 0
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
from streamest.spec.model_file import load_model
from streamest.live.loopback import free_udp_port
from streamest.live.session import Monitor, Sink, run_loop
from streamest.live.settings import load_settings


class DelaySink(Sink):
    """The data delay: newest sample received minus the sample time of each estimate published, s."""

    def __init__(self) -> None:
        self.delays: list[float] = []

    def estimates(self, mon, series: dict) -> None:
        t = next(iter(series.values())).t_ns[-1]
        self.delays.append((mon.reorder._newest_ns - t) * 1e-9)


def run(recording: Path, speed: float, end_s: float | None = None) -> dict:
    port = free_udp_port()
    body = streamest.open_recording(recording).body()
    delay = DelaySink()
    mon = Monitor(f"udpin:127.0.0.1:{port}", body, load_model(body), load_settings(), sinks=[delay])
    cmd = [sys.executable, "-m", "streamest.cli", "play", str(recording), "--link", f"udpout:127.0.0.1:{port}",
           "--speed", str(speed), "--json", "--quiet"] + (["--end", str(end_s)] if end_s else [])
    play = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    c0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.perf_counter()

    def played() -> bool:
        """The player has exited, the monitor has taken every datagram received, and a second has passed
        without packets (the player may take seconds to start)."""
        return (play.poll() is not None and not mon.receiver.backlog
                and (mon.last_packet is None or time.monotonic() - mon.last_packet > 1.0))

    res = run_loop(mon, stop=played)
    wall = time.perf_counter() - t0 - 1.0
    c1 = resource.getrusage(resource.RUSAGE_SELF)
    out = play.communicate()[0]
    if play.returncode != 0:
        raise SystemExit(f"play exited with {play.returncode}")
    sent = json.loads(out)
    cpu = (c1.ru_utime + c1.ru_stime) - (c0.ru_utime + c0.ru_stime)
    lk = res["link"]
    return {"speed": speed, "frames_sent": sent["frames"], "frames_passed": lk["frames"], "lost": lk["lost"],
            "gaps": lk["gaps"], "gap_frames": lk["gap_frames"], "overflow": lk["overflow"],
            "play_wall_s": sent["wall_s"],
            "frames_per_s": sent["frames"] / sent["wall_s"], "monitor_cpu_share": cpu / max(wall, 1e-9),
            "wall_s": wall, "latency": lk["latency"],
            "data_delay_s": {"p50": float(np.percentile(delay.delays, 50)) if delay.delays else float("nan"),
                             "p99": float(np.percentile(delay.delays, 99)) if delay.delays else float("nan")}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=0.5)
    ap.add_argument("--speeds", default="100,400,1000,2000")
    ap.add_argument("--latency-s", type=float, default=60.0, help="0: no latency run")
    ap.add_argument("--recording", help="play this recording (e.g. a 26 h mission) instead of a simulated steady pass")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.recording:
            rec = Path(args.recording)
            print(f"pass: {rec} ({streamest.info(rec)['frames']} frames)")
        else:
            rec = Path(tmp) / "steady.mcap"
            streamest.simulate("steady", rec, hours=args.hours, seed=1)
            print(f"pass: steady, {args.hours} h ({int(args.hours * 3600 * 30)} frames)")
        for sp in [float(s) for s in args.speeds.split(",")]:
            r = run(rec, sp)
            print(f"{sp:5.0f}x: sent {r['frames_sent']} frames at {r['frames_per_s']:.0f} frames/s, passed to the EKF "
                  f"{r['frames_passed']}, lost {r['lost']} (gaps {r['gaps']} holding {r['gap_frames']} frames, "
                  f"queue overflow {r['overflow']}); play {r['play_wall_s']:.0f} s; monitor busy {100 * r['monitor_cpu_share']:.0f} % of a core; "
                  f"processing latency p50 {r['latency'].get('p50_ms', float('nan')):.1f} ms, "
                  f"p99 {r['latency'].get('p99_ms', float('nan')):.1f} ms")
        if args.latency_s <= 0:
            return
        r = run(rec, 1.0, end_s=args.latency_s)
        lat = r["latency"]
        print(f"   1x ({args.latency_s:.0f} s at 30 Hz, monitor busy {100 * r['monitor_cpu_share']:.0f} % of a core): "
              f"packet received -> estimate published: p50 {lat.get('p50_ms', float('nan')):.2f} ms, "
              f"p99 {lat.get('p99_ms', float('nan')):.2f} ms, max {lat.get('max_ms', float('nan')):.2f} ms over "
              f"{lat['count']} estimates (target p99 <= 20 ms)")
        d = r["data_delay_s"]
        print(f"      data delay by design (newest sample received - estimate's sample time): p50 {d['p50']:.2f} s, "
              f"p99 {d['p99']:.2f} s (the EKF's 1 s hold-back + the 0.5 s reorder window)")


if __name__ == "__main__":
    main()
