"""The demo's front page: index.html and summary.txt, each step's numbers as the demo printed them,
a sentence on what each kind of number means, and the step's figures. Renders only."""

from __future__ import annotations

import html
import math
from pathlib import Path

from scipy import stats

# Per demo step: what its printed numbers mean, one sentence each, made from the step's own results
# (the dictionaries api.demo returns), so that a sentence and the number it explains cannot disagree.
# A step without results (an error, a short --hours) gets the sentences that claim no number.


def _simulate(r: dict) -> list[str]:
    s, e = r.get("simulate", {}), r.get("replay", {})
    out = [f"frames: {s['frames']} samples at 30 Hz (six accelerometers and three gyros each) the simulator wrote, "
           f"{s['realtime_factor']:.0f} simulated seconds per wall second." if "frames" in s else
           "frames: 30 Hz MSS samples (six accelerometers and three gyros each) the simulator wrote."]
    n = s.get("firings", 0)
    held, acc, rej = e.get("withheld", {}), e.get("accepted", {}), e.get("rejected", {})
    accel = [k for k in held if not k.startswith("G")]  # the gyros are GX, GY, GZ
    if n and accel and "frames" in e:
        updates = {k: held[k] + acc.get(k, 0) + rej.get(k, 0) for k in accel}  # every update offered
        w = sum(held[k] * (e["frames"] / 30.0) / max(updates[k], 1) for k in accel) / len(accel) / n
        out.append(f"thruster firings: {n} manoeuvres between spin plateaus; the batch method leaves out the data "
                   f"around each (slosh), and the EKF withholds each accelerometer's updates for about {w:.0f} s per "
                   "firing (the firing itself and the liquid's settling after it).")
    else:
        out.append(f"thruster firings: {n} manoeuvres between spin plateaus; the data around them is not used by the "
                   "batch method (slosh), and the EKF withholds the accelerometers while the liquid settles.")
    return out


def _replay(r: dict) -> list[str]:
    e = r.get("replay", {})
    out = ["A/C and B/C: the inertia ratios the streaming EKF estimates, with their 1-sigma.",
           "rate sigma: the EKF's 1-sigma on the angular rate at the end of the pass, rad/s.",
           "mean NIS: the normalised innovation squared per sensor; about 1 means the filter's predicted spread "
           "matches the data (below 1: conservative, above: overconfident)."]
    tc = e.get("truth_check")
    if tc:
        z = max(max(abs(v) for v in c["z"]) for c in tc.values())
        out.append(f"largest |z| against the truth: {z:.1f}, the worst error of a final estimate in units of its "
                   "own sigma (scoring only; the estimators never read the truth); "
                   + ("below 3, as a consistent filter's is." if z < 3 else "3 or more: an estimate is off by more "
                      "than its sigma says (see the replay's truth check)."))
    sm = e.get("smoothed", {}).get("truth_check", {})
    if sm:
        a, b = max(sm["filtered"]["rate_rms_error_rad_s"]), max(sm["smoothed"]["rate_rms_error_rad_s"])
        ratio = a / b if b > 0 else math.inf
        verdict = (f"the RTS smoother, which uses the whole pass, is {ratio:.1f} times closer" if ratio >= 1.3 else
                   "the two are about as close: the gyros measure the rate directly at 30 Hz, so the smoother's "
                   "use of the whole pass adds little to it (it narrows the slow states: c.m., biases, inertia)")
        out.append(f"rate rms error over the pass: filtered {a:.1e} rad/s, smoothed {b:.1e} rad/s; {verdict}.")
    return out


def _campaign(r: dict) -> list[str]:
    k = r.get("campaign", {})
    out = []
    for name, g in k.get("aggregate", {}).get("groups", {}).items():
        n = int(g["tasks"])
        inside = int(round(g["nees"]["pass_rate"] * n))
        # At 95 % bounds each seed falls outside by chance with probability 0.05.
        p = float(stats.binom.cdf(inside, n, 0.95))
        verdict = (f"a consistent filter has {inside} or fewer inside with probability {p:.2f}, "
                   + ("so this is within chance." if p >= 0.05 else "so this is unlikely by chance: a sign of "
                      "inconsistency on this scenario."))
        out.append(f"{name}: NEES inside its 95 % bounds on {inside} of {n} seeds; {verdict}")
    out.append("mean NEES/dof: about 1 for a consistent filter.")
    out.append("tasks/min: the campaign's throughput on this machine's workers.")
    return out


def _static(lines: list[str]):
    return lambda _r: lines


EXPLAIN = {
    "simulate": _simulate,
    "summarise": lambda r: [
        "spin plateaus: the near-constant spin rates between manoeuvres, found from the gyros alone.",
        (lambda g: f"gaps: {len(g)} stretch(es) without telemetry, {sum(x['duration_s'] for x in g):.0f} s in all "
                   "(the scenario drops telemetry on purpose; the estimators predict through it).")(
            r["summarise"]["gaps"]) if "gaps" in r.get("summarise", {}) else
        "gaps: stretches without telemetry (the estimators predict through them).",
    ],
    "batch": _static([
        "intervals: near-steady stretches of three or more nutation periods, each fitted with the analytic "
        "Euler solution (the paper's method); 'iterated' ones went through the Eq. 18 / Eq. 20 loop.",
        "residual std before and after: the accelerometer residual spread, in 1e-6 m/s^2, before and after the "
        "Eq. 20 error model (bias, temperatures, HPT, scale factor); a drop means the model explains the readings.",
        "inertia A, B (C fixed): principal moments identified from the nutation (Eqs. 5-15), with the spread "
        "over the intervals of the largest group.",
    ]),
    "replay": _replay,
    "compare": _static([
        "interval/parameter pairs: each batch interval's estimate against the EKF's (and smoother's) mean over "
        "the same interval; 'within 3 combined sigma' is the share that agree within their joint uncertainty.",
        "larger differences: each one in the report carries a note on why (what the interval lacks, or "
        "'not explained').",
    ]),
    "diagnose": _static([
        "found ... on SENSOR: an effect no estimator declared, traced from the residuals and added to the model, "
        "with its coefficient and 1-sigma; the demo injected a thermal lag and a once-per-revolution sun heating "
        "(1e-5 m/s^2 on every sensor).",
        "batch residual rms before -> after: the interval residuals without and with what was found, 1e-6 m/s^2.",
        "the EKF's largest |z| before -> after: how far the filter's estimates were from the truth, in sigma, "
        "without and with the added effects.",
        "The demo's diagnosis is the full one on one 6 h pass; the benchmark grid (benchmarks/"
        "campaign_diagnose.toml) repeats it over seeds and effects.",
    ]),
    "campaign": _campaign,
    "live": _static([
        "loss-free: the same stretch of the pass sent over loopback UDP (MAVLink 2) into the live monitor; its "
        "estimates equal a replay's of the same stretch to the printed difference.",
        "processing latency: packet received to estimate published while the pass is played at 100x real time, "
        "so it includes the queue of a burst; at 30 Hz real time it is a few ms (benchmarks/bench_monitor.py).",
        "impaired: the same stretch with packets lost, duplicated, reordered, corrupted and cut; the final "
        "estimates stay within the printed number of sigma of the loss-free ones.",
    ]),
}

EXPLAIN["total"] = _static(["the demo's wall time on this machine, every step included."])
TITLES = {"total": "In all", "simulate": "Simulate a pass", "summarise": "Summarise the recording", "batch": "Batch calibration",
          "replay": "Streaming EKF and smoother", "compare": "Recursive against batch", "diagnose": "Diagnose",
          "campaign": "Campaign", "live": "Live monitor"}


def explain(key: str, results: dict) -> list[str]:
    """The sentences on one step's numbers, made from its results (the claim-free ones if they lack a key)."""
    f = EXPLAIN.get(key)
    if f is None:
        return []
    try:
        return f(results)
    except (KeyError, TypeError, ValueError, ZeroDivisionError):  # a step without its numbers: say no number
        return f({})


def write(out: Path, log: dict[str, list[str]], folders: dict[str, str], results: dict | None = None) -> dict[str, str]:
    """index.html and summary.txt in `out` from the demo's printed lines and results per step; their paths."""
    results = results or {}
    text, page = [], []
    for key, lines in log.items():
        title = TITLES.get(key, key)
        said = explain(key, results)
        text += [f"== {title}", *lines, "", *(f"  * {e}" for e in said), ""]
        figs = sorted((out / folders[key]).glob("*.png")) if key in folders and (out / folders[key]).is_dir() else []
        page.append(f"<section><h2>{html.escape(title)}</h2><pre>{html.escape(chr(10).join(lines))}</pre>"
                    + ("<ul>" + "".join(f"<li>{html.escape(e)}</li>" for e in said) + "</ul>")
                    + "".join(f'<figure><a href="{html.escape(str(p.relative_to(out)))}" title="open full size">'
                              f'<img src="{html.escape(str(p.relative_to(out)))}" alt="{html.escape(p.stem)}"></a>'
                              f"<figcaption>{html.escape(p.stem)} (click: full size)</figcaption></figure>" for p in figs)
                    + (f'<p><a href="{html.escape(folders[key])}/">{html.escape(folders[key])}/</a></p>'
                       if key in folders else "")
                    + "</section>")
    (out / "summary.txt").write_text("\n".join(text))
    (out / "index.html").write_text(
        "<!doctype html><html><head><meta charset='utf-8'><title>streamest demo</title><style>"
        "body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em}pre{background:#f4f4f4;"
        "padding:.6em;overflow-x:auto}img{max-width:100%}figure{display:inline-block;width:48%;margin:.3em;"
        "vertical-align:top}"
        "</style></head><body><h1>streamest demo</h1><p>Each step's numbers as the demo printed them, what they "
        "mean, and its figures (click one for its full size). Look first at <b>Diagnose</b> (effects nobody "
        "declared, found and added) and <b>Recursive against batch</b>.</p>" + "".join(page) + "</body></html>\n")
    return {"index": str(out / "index.html"), "summary": str(out / "summary.txt")}
