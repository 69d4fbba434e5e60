"""The demo's front page: index.html and summary.txt, each step's numbers as the demo printed them,
a sentence on what each kind of number means, and the step's figures. Renders only."""

from __future__ import annotations

import html
from pathlib import Path

# Per demo step: what its printed numbers mean, one sentence each (the step's key in api.demo).
EXPLAIN: dict[str, list[str]] = {
    "simulate": [
        "frames: 30 Hz MSS samples (six accelerometers and three gyros each) the simulator wrote; the "
        "real-time factor is simulated seconds per wall second.",
        "thruster firings: the manoeuvres between spin plateaus; the data around them is not used by the "
        "batch method (slosh), while the EKF withholds only the firing itself.",
    ],
    "summarise": [
        "spin plateaus: the near-constant spin rates between manoeuvres, found from the gyros alone.",
        "gaps: stretches without telemetry (the scenario drops two on purpose).",
    ],
    "batch": [
        "intervals: near-steady stretches of three or more nutation periods, each fitted with the analytic "
        "Euler solution (the paper's method); 'iterated' ones went through the Eq. 18 / Eq. 20 loop.",
        "residual std before and after: the accelerometer residual spread, in 1e-6 m/s^2, before and after the "
        "Eq. 20 error model (bias, temperatures, HPT, scale factor); a drop means the model explains the readings.",
        "inertia A, B (C fixed): principal moments identified from the nutation (Eqs. 5-15), with the spread "
        "over the intervals of the largest group.",
    ],
    "replay": [
        "A/C and B/C: the inertia ratios the streaming EKF estimates, with their 1-sigma.",
        "rate sigma: the EKF's 1-sigma on the angular rate at the end of the pass, rad/s.",
        "mean NIS: the normalised innovation squared per sensor; about 1 means the filter's predicted spread "
        "matches the data (below 1: conservative, above: overconfident).",
        "largest |z| against the truth: the worst error of a final estimate in units of its own sigma "
        "(scoring only; the estimators never read the truth). Below about 3 is consistent.",
        "rate rms error filtered vs smoothed: the RTS smoother uses the whole pass and is several times closer.",
    ],
    "compare": [
        "interval/parameter pairs: each batch interval's estimate against the EKF's (and smoother's) mean over "
        "the same interval; 'within 3 combined sigma' is the share that agree within their joint uncertainty.",
        "larger differences: each one in the report carries a note on why (what the interval lacks, or "
        "'not explained').",
    ],
    "diagnose": [
        "found ... on SENSOR: an effect no estimator declared, traced from the residuals and added to the model, "
        "with its coefficient and 1-sigma; the demo injected a thermal lag and a once-per-revolution sun heating (1e-5 m/s^2 on every sensor).",
        "batch residual rms before -> after: the interval residuals without and with what was found, 1e-6 m/s^2.",
        "the EKF's largest |z| before -> after: how far the filter's estimates were from the truth, in sigma, "
        "without and with the added effects.",
        "The demo's diagnosis is the full one on one 6 h pass; the benchmark grid (benchmarks/"
        "campaign_diagnose.toml) repeats it over seeds and effects.",
    ],
    "campaign": [
        "NEES inside its 95 % bounds on k of n seeds: the normalised estimation error squared of the final state, "
        "per seed, tested against its chi-squared 95 % interval; one seed in twenty falls outside by chance, so "
        "with four seeds 3/4 is not a failure.",
        "mean NEES/dof: about 1 for a consistent filter.",
        "tasks/min: the campaign's throughput on this machine's workers.",
    ],
    "live": [
        "loss-free: the same stretch of the pass sent over loopback UDP (MAVLink 2) into the live monitor; its "
        "estimates equal a replay's of the same stretch to the printed difference.",
        "processing latency: packet received to estimate published while the pass is played at 100x real time, "
        "so it includes the queue of a burst; at 30 Hz real time it is a few ms (benchmarks/bench_monitor.py).",
        "impaired: the same stretch with packets lost, duplicated, reordered, corrupted and cut; the final "
        "estimates stay within the printed number of sigma of the loss-free ones.",
    ],
}

EXPLAIN["total"] = ["the demo's wall time on this machine, every step included."]
TITLES = {"total": "In all", "simulate": "Simulate a pass", "summarise": "Summarise the recording", "batch": "Batch calibration",
          "replay": "Streaming EKF and smoother", "compare": "Recursive against batch", "diagnose": "Diagnose",
          "campaign": "Campaign", "live": "Live monitor"}


def write(out: Path, log: dict[str, list[str]], folders: dict[str, str]) -> dict[str, str]:
    """index.html and summary.txt in `out` from the demo's printed lines per step; their paths."""
    text, page = [], []
    for key, lines in log.items():
        title = TITLES.get(key, key)
        text += [f"== {title}", *lines, "", *(f"  * {e}" for e in EXPLAIN.get(key, [])), ""]
        figs = sorted((out / folders[key]).glob("*.png")) if key in folders and (out / folders[key]).is_dir() else []
        page.append(f"<section><h2>{html.escape(title)}</h2><pre>{html.escape(chr(10).join(lines))}</pre>"
                    + ("<ul>" + "".join(f"<li>{html.escape(e)}</li>" for e in EXPLAIN.get(key, [])) + "</ul>")
                    + "".join(f'<figure><img src="{html.escape(str(p.relative_to(out)))}" alt="{html.escape(p.stem)}">'
                              f"<figcaption>{html.escape(p.stem)}</figcaption></figure>" for p in figs)
                    + (f'<p><a href="{html.escape(folders[key])}/">{html.escape(folders[key])}/</a></p>'
                       if key in folders else "")
                    + "</section>")
    (out / "summary.txt").write_text("\n".join(text))
    (out / "index.html").write_text(
        "<!doctype html><html><head><meta charset='utf-8'><title>streamest demo</title><style>"
        "body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em}pre{background:#f4f4f4;"
        "padding:.6em;overflow-x:auto}img{max-width:100%}figure{display:inline-block;width:32%;margin:.3em}"
        "</style></head><body><h1>streamest demo</h1><p>Each step's numbers as the demo printed them, what they "
        "mean, and its figures. Look first at <b>Diagnose</b> (effects nobody declared, found and added) and "
        "<b>Recursive against batch</b>.</p>" + "".join(page) + "</body></html>\n")
    return {"index": str(out / "index.html"), "summary": str(out / "summary.txt")}
