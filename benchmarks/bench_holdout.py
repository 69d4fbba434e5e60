"""Hold-out figures on the measured tumbling-body logs (issue 22), the table of docs/method.md.
    python benchmarks/bench_holdout.py [--data DIR] [-o OUT] [--seed 0]
Per split (the final and prelim calibration sets, the prelim tests, each grid configuration, and
variants made from every log: resampled to 4000-4500 Hz with +-20 % jittered intervals, and cut
0.45 s after release): logs imported, the flywheel found by `diagnose` (where it runs in flight),
throws whose NIS rose after the diagnosis, and throws with a misfit left unexplained. Then the
calibration held out: the flywheel's J_r fitted on one set's proof body, the other set's proof
body reproduced with it; and the grid objects calibrated on their own set and on the other.
Last, leave one grid object out: the release margin (free_flight.RELEASE_S) chosen on the other
objects' errors, and the left-out object's error with it.
The logs stay in the dataset's folder; imports and variants go to a temporary folder or -o.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import tomllib
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the variant makers (tests/log_variants.py)

import log_variants as V  # noqa: E402

import streamest  # noqa: E402
from streamest.workflows.diagnosis.fit_check import mean_nis  # noqa: E402
from streamest.workflows import tumbling as T  # noqa: E402
from streamest.workflows.diagnosis.model_file import write_model  # noqa: E402
from streamest.config.builtin import builtin_path  # noqa: E402
from streamest.preprocess import free_flight as FF  # noqa: E402

DATA = Path(os.environ.get("STREAMEST_MEASURED", ROOT.parent / "shared" / "measured" / "tumbling-body"))
ROTOR = "internal_rotor:flywheel_rad_s"
CUT_S = 0.45  # a log cut this long after release (the flywheel is being driven)
RELEASE_GRID_S = (0.0, 0.01, 0.02, 0.03, 0.05)  # the release margins the leave-one-out chooses among


def _diagnose_all(csvs: dict, out: Path, truth: dict) -> list[dict]:
    rows = []
    for log, csv in csvs.items():
        row = {"log": log, "set": log.split("__")[0], "config": log.split("__")[1],
               "runs": truth["logs"][log.split("__v")[0]]["flywheel_running_during_free_flight"]}
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                rec = streamest.import_csv(csv, "tumbling_body", out / f"{log}.mcap", force=True)["output"]
        except ValueError as exc:
            rows.append({**row, "imported": False, "reason": str(exc)})
            continue
        d = streamest.diagnose(rec, workers=1)
        nb, na = mean_nis(d["ekf"]["before"]), mean_nis(d["ekf"]["after"])
        rows.append({**row, "imported": True, "rec": rec, "found": any(f["effect"] == ROTOR for f in d["found"]),
                     "rose": na > nb, "unexplained": bool(d["unexplained"]), "nis": (nb, na)})
    return rows


def _line(name: str, rows: list[dict]) -> str:
    imp = [r for r in rows if r["imported"]]
    run = [r for r in imp if r["runs"]]
    found = sum(r["found"] for r in run)
    return (f"| {name} | {len(imp)}/{len(rows)} | {found}/{len(run)} ({100 * found / max(len(run), 1):.0f} %) | "
            f"{sum(r['rose'] for r in imp)} | {sum(r['unexplained'] for r in imp)} |")


def _calibration_tables(throws: list, truth: dict) -> None:
    """J_r per set and estimator; proof bodies and grid objects with their own set's J_r and the other's."""
    sets = T.CALIBRATION_SETS
    for est in T.ESTIMATORS:
        use = T.usable(throws, est)
        calib, _objects = T.inertia_tables(est, dict(use), use, truth, {k: {} for k in use})
        print(f"\n{est}: J_r (kg m^2) " + ", ".join(f"{s} {calib[s]['flywheel_inertia_kg_m2']:.3e}" for s in calib))
        print("| body | J_r from | diag error (xx, yy, zz) | principal axes (deg) |")
        print("|---|---|---|---:|")
        keys = [f"{b}__proof_body" for b in sets] + sorted(
            k for k in use if k.startswith("prelim_tests__") and "object_inertia_kg_m2" in truth["configs"].get(k, {}))
        for key in keys:
            own = truth["configs"][key]["calibration_set"]
            for a in sets:
                if a not in calib:
                    continue
                o = T.object_estimate(est, use, truth, key, calib[a]["flywheel_inertia_kg_m2"], own)
                kind = ("own set" + (" (fitted on it)" if key.endswith("proof_body") else "")) if a == own else "the other set (held out)"
                print(f"| {key} | {a}: {kind} | " + ("no usable throw | |" if o is None else
                      ", ".join(f"{100 * v:+.1f} %" for v in o["diag_error"]) + f" | {o['principal_axes_error_deg']:.1f} |"))


def _object_errors(recs: list[Path], model: Path, truth: dict) -> dict:
    """est -> configuration -> the largest |diagonal error| of its object, the report's EKF and batch."""
    throws = T.run_throws(recs, model, lambda _s: None)
    out: dict = {}
    for est in T.ESTIMATORS:
        use = T.usable(throws, est)
        _calib, objects = T.inertia_tables(est, dict(use), use, truth, {k: {} for k in use})
        out[est] = {k: max(abs(e) for e in o["diag_error"]) for k, o in objects.items()}
    return out


def _leave_one_configuration_out(recs: list[Path], model: Path, truth: dict) -> None:
    """For the one setting chosen this round, the release margin (free_flight.RELEASE_S): per grid
    object left out, the margin with the smallest mean error over the other objects, and the
    left-out object's error with it, beside its error at the shipped margin. config_b and its
    throw at another site (mavlab_config_b) are one object, left out together."""
    shipped = FF.RELEASE_S
    errs = {}
    try:
        for rel in RELEASE_GRID_S:
            FF.RELEASE_S = rel
            errs[rel] = _object_errors(recs, model, truth)
    finally:
        FF.RELEASE_S = shipped
    group = lambda key: key.split("__")[1].removeprefix("mavlab_")  # noqa: E731
    print(f"\n## Leave one grid object out: the release margin chosen on the others ({', '.join(f'{1e3 * r:.0f}' for r in RELEASE_GRID_S)} ms)")
    print("| left out | estimator | margin chosen (ms) | its max diag error there | at the shipped "
          f"{1e3 * shipped:.0f} ms | at 0 ms (before) |")
    print("|---|---|---:|---:|---:|---:|")
    for est in T.ESTIMATORS:
        keys = sorted(errs[shipped][est])
        for g in sorted({group(k) for k in keys}):
            out_keys = [k for k in keys if group(k) == g]
            rest = [k for k in keys if group(k) != g]
            score = {r: np.mean([errs[r][est].get(k, np.inf) for k in rest]) for r in RELEASE_GRID_S}
            best = min(score, key=score.get)
            for k in out_keys:
                print(f"| {k.split('__')[1]} | {est} | {1e3 * best:.0f} | {100 * errs[best][est].get(k, np.nan):.1f} % | "
                      f"{100 * errs[shipped][est].get(k, np.nan):.1f} % | {100 * errs[0.0][est].get(k, np.nan):.1f} % |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA), help="the dataset's folder (CSV logs and truth.toml)")
    ap.add_argument("-o", "--output", help="where the recordings and variants go (default: a temporary folder)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the variants' rates and jitter (default %(default)s)")
    args = ap.parse_args()
    data = Path(args.data)
    if not (data / "truth.toml").is_file():
        raise SystemExit(f"bench_holdout: error: {data}: no truth.toml (give --data or STREAMEST_MEASURED)")
    out = Path(args.output or tempfile.mkdtemp(prefix="streamest-holdout-"))
    out.mkdir(parents=True, exist_ok=True)
    truth = tomllib.loads((data / "truth.toml").read_text())
    logs = sorted(p.name[: -len(".csv.gz")] for p in data.glob("*.csv.gz"))
    t0 = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    shared = {log: data / f"{log}.csv.gz" for log in logs}
    resampled, cut = {}, {}
    for log in logs:
        start = truth["logs"][log]["free_flight_start_s"]
        rate = float(rng.uniform(4000.0, 4500.0))
        resampled[f"{log}__v{rate:.0f}Hz"] = V.resample(data / f"{log}.csv.gz", out / f"{log}__resampled.csv.gz",
                                                        rate, 0.2, seed=int(rng.integers(1 << 30)))
        cut[f"{log}__vcut"] = V.cut(data / f"{log}.csv.gz", out / f"{log}__cut.csv.gz", start + CUT_S)
    rows = {"shared": _diagnose_all(shared, out, truth), "resampled": _diagnose_all(resampled, out, truth),
            "cut": _diagnose_all(cut, out, truth)}
    t1 = time.perf_counter()
    print(f"{len(logs)} logs and {2 * len(logs)} variants imported and diagnosed in {t1 - t0:.0f} s\n")
    print("| split | imported | flywheel found (where it runs) | NIS rose after | unexplained misfit |")
    print("|---|---:|---:|---:|---:|")
    for s in ("final_calibration", "prelim_calibration", "prelim_tests"):
        print(_line(s, [r for r in rows["shared"] if r["set"] == s]))
    for c in sorted({r["config"] for r in rows["shared"] if r["set"] == "prelim_tests"}):
        print(_line(f"  prelim_tests {c}", [r for r in rows["shared"] if r["set"] == "prelim_tests" and r["config"] == c]))
    print(_line("all shared logs", rows["shared"]))
    families = (("shared", "shared logs"), ("resampled", "resampled 4000-4500 Hz, +-20 % jitter"),
                ("cut", f"cut {CUT_S} s after release"))
    for fam, label in families[1:]:
        print(_line(label, rows[fam]))
        for s in ("final_calibration", "prelim_calibration", "prelim_tests"):
            print(_line(f"  {fam}: {s}", [r for r in rows[fam] if r["set"] == s]))
    for fam, label in families:  # the misses by name: a split's count alone hides which throw
        missed = [r["log"] for r in rows[fam] if r["imported"] and r["runs"] and not r["found"]]
        print(f"\n{label}: flywheel not found on " + (", ".join(missed) or "none"))

    # The calibration held out: the throws once through the report's EKF (with the flywheel's k).
    model = write_model(builtin_path(T.RIGID_MODEL), [ROTOR], out / "model_flywheel.toml")
    for split in ("shared", "resampled"):
        t2 = time.perf_counter()
        left: list[dict] = []
        recs = []
        for r in rows[split]:
            if r["imported"]:  # the report reads set__config__LOG from the name
                p = Path(r["rec"])
                recs.append(p if split == "shared" else p.rename(p.with_name(p.name.split("__v")[0] + ".mcap")))
        throws = T.run_throws(recs, model, lambda _s: None, left_out=left)
        print(f"\n## {split} logs: the report's EKF over {len(throws)} throws in {time.perf_counter() - t2:.0f} s; "
              "left out: " + (", ".join(f"{d['log']} ({d['reason']})" for d in left) or "none"))
        _calibration_tables(throws, truth)
        if split == "shared":
            _leave_one_configuration_out(recs, model, truth)
    print(f"\noutputs in {out}")


if __name__ == "__main__":
    main()
