"""The batch calibration report: the paper's tables as text, its figures as PNG, the JSON."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..outputs import write_report
from ..serialise import json_safe
from .plotting import plt


def _fmt(x: float, scale: float = 1e6, nd: int = 2) -> str:
    return "   -  " if x is None or not np.isfinite(x) else f"{x * scale:.{nd}f}"


def tables(r: dict) -> str:
    """The text report."""
    names = list(r["accelerometers"])
    L = [f"streamest batch calibration of {', '.join(r['sources'])}",
         f"body {r['body']}" + (" (assumed MSS geometry)" if r["geometry_assumed"] else ""), ""]
    L.append("Preprocessing")
    for p in r["preprocessing"]:
        L.append(f"  {p['source']} {p['start_s']:.0f}-{p['end_s']:.0f} s: {p['frames']} frames, spikes "
                 f"{sum(p['spikes'].values())}, saturated {sum(p['saturated'].values())}, voltage dips {p['dips']} "
                 f"({p['dip_samples_shifted']} samples shifted), switch-on excluded {p['switch_on_excluded_samples']} "
                 f"samples -> {p['intervals']} intervals")
        for w in p["warnings"]:
            L.append(f"    warning: {w}")
    for note in r.get("notes", []):
        L += ["", f"NOTE: {note}"]
    me = r.get("model_effects")
    if me is not None:
        L += ["", f"Model file effects in the joint Eq. 20 fit: {', '.join(me['declared']) or 'none declared'}"]
        if "residual_std_m_s2" in me:
            rs = me["residual_std_m_s2"]
            L.append(f"  residual std without {rs['without'] * 1e6:.3f}, with {rs['with'] * 1e6:.3f} (1e-6 m/s^2)")
        for e in me["declared"]:
            if e in me:
                L.append(f"  {e}: " + ", ".join(f"{n} {c['value']:+.3e} +- {c['stderr']:.1e}" for n, c in me[e].items()))
        if me["without_interval_regressor"]:
            L.append(f"  no interval regressor (EKF only): {', '.join(me['without_interval_regressor'])}")
    c = r["counts"]
    L += ["", f"Intervals: {c['intervals']} selected, {c['iterated']} iterated (Eq. 18 converged), "
              f"{c['corrections']} Eq. 20 correction round(s)", "",
          "  #    start_s   dur_s  cyc  |Omega| rad/s  n rad/s   nut rad/s   T_b degC  HPT bar  iter"]
    for iv in r["intervals"][:40]:
        L.append(f"  {iv['index']:<4d}{iv['start_s']:9.0f} {iv['duration_s']:7.1f} {iv['cycles']:4d}   {iv['rate_magnitude_rad_s']:.5f}"
                 f"   {iv['nutation_rate_rad_s']:+.5f}  {iv['nutation_magnitude_rad_s']:.2e}  {iv['box_temperature_degC']:7.2f}"
                 f"  {iv['hpt_bar']:7.1f}  {'yes' if iv['iterated'] else 'no'}")
    if len(r["intervals"]) > 40:
        L.append(f"  ... {len(r['intervals']) - 40} more (all in batch.json)")
    for title, key in (("Table 1 analogue: residual standard deviation without correction, 1e-6 m/s^2", "std_before_m_s2"),
                       ("Table 2 analogue: residual standard deviation after correction, 1e-6 m/s^2", "std_after_m_s2")):
        L += ["", title, "              " + "".join(f"{n:>9}" for n in names)]
        for sub, label in (("iterated", "iterated data"), ("all", "all data     ")):
            L.append(f"  {label}" + "".join(f"{_fmt(r['accelerometers'][n][key][sub]):>9}" for n in names))
    L += ["", "Table 3 analogue: Eq. 20 coefficients x 1e6 (+- standard error)", "        " +
          "".join(f"{n:>18}" for n in names)]
    for term, sym in (("bias", "D_b"), ("temperature", "D_alpha"), ("box_temperature", "D_beta"), ("hpt", "D_pi"),
                      ("scale", "D_sigma")):
        cells = []
        for n in names:
            cc = r["accelerometers"][n]["coefficients"][term]
            nd = 3 if term == "hpt" else 2
            cells.append(f"{_fmt(cc['value'], nd=nd)}+-{_fmt(cc['stderr'], nd=nd)}")
        L.append(f"  {sym:<7}" + "".join(f"{x:>18}" for x in cells))
    f = r.get("eq20_fit")
    if f:
        L += [f"  (joint fit over {f['intervals']} intervals: gyro bias {np.array(f['gyro_bias_rad_s']) * 1e6} urad/s, "
              f"c.m. {np.array(f['cm_zero_spin_m']) * 1e3} mm + {np.array(f['cm_spin_shift_m_per_rad2_s2']) * 1e3} mm/(rad/s)^2 "
              f"x |Omega|^2, residual {f['residual_std_m_s2'] * 1e6:.2f}e-6 m/s^2, rank {f['rank']}/{f['parameters']})"]
    for name, cand in r.get("candidates", {}).items():
        L.append(f"  candidate {name}: |t| max {np.nanmax(np.abs(cand['t'])):.1f} -> "
                 f"{'relevant' if cand['relevant'] else 'irrelevant'}")
    L += ["", "Inertia tensor and torque (Eqs. 9-15), per group of contiguous intervals; C fixed at "
              f"{r['inertia']['C_fixed_kg_m2']} kg m^2"]
    for g in r["inertia"]["groups"]:
        if not g.get("intervals"):
            continue
        m, s = np.array(g["principal_moments_kg_m2"]), np.array(g["principal_moments_std_kg_m2"])
        t, ts = np.array(g["torque_N_m"]) * 1e3, np.array(g["torque_std_N_m"]) * 1e3
        L.append(f"  {g['start_s']:8.0f}-{g['end_s']:8.0f} s, {g['intervals']:2d} intervals, |Omega| {g['spin_rad_s']:.4f}, "
                 f"HPT {g['hpt_bar']:5.1f}: A B = {m[0]:.3f}+-{s[0]:.3f} {m[1]:.3f}+-{s[1]:.3f} kg m^2, "
                 f"torque {np.round(t, 3)} +- {np.round(ts, 3)} 1e-3 N m (principal), "
                 f"Euler check rms {g['integration_rms_rad_s']:.1e} rad/s" if g["integration_rms_rad_s"] else "")
    L += ["", "Leak"]
    h = r["leak"].get("from_hpt_coefficients") or {}
    if h:
        L.append(f"  force from the HPT coefficients: {np.array(h['force_N_per_bar']) * 1e6} uN/bar "
                 f"(+- {np.array(h['force_stderr_N_per_bar']) * 1e6})")
    for o in r["leak"]["tank_openings"]:
        j = o.get("jump")
        if j:
            L.append(f"  tank {o['tank']} at {o['t_s']:.0f} s, Table 6 analogue (1e-6 m/s^2): " +
                     ", ".join(f"{k} {v * 1e6:.1f}" for k, v in j["jump_m_s2"].items()) +
                     f"; force {np.round(np.array(j['force_N']) * 1e3, 3)} mN at {j['hpt_after_bar']:.0f} bar")
        tq = o.get("torque")
        if tq:
            L.append(f"  tank {o['tank']}: J Omega' jump = {np.round(np.array(tq['torque_N_m']) * 1e5, 3)} 1e-5 N m (tank axes)")
    L += ["", "Gyro check (revolutions counted from the bus-voltage dips)"]
    for g in r["gyro_check"]:
        a, b = g["gyro"], g.get("iterated_rate") or {}
        L.append(f"  {a['start_s']:.0f}-{a['end_s']:.0f} s, {a['revolutions']} revolutions: dips {a['rate_from_dips_rad_s']:.6f}, "
                 f"gyro {a['gyro_rate_rad_s']:.6f} (deficit {a['time_deficit_s']:+.3f} s), iterated "
                 f"{b.get('gyro_rate_rad_s', float('nan')):.6f} (deficit {b.get('time_deficit_s', float('nan')):+.3f} s) rad/s")
    return "\n".join(L) + "\n"


def headline(r: dict) -> str:
    """A few lines for the demo: intervals, residual spread before and after, inertia, leak."""
    names = list(r["accelerometers"])
    c = r["counts"]
    before = [r["accelerometers"][n]["std_before_m_s2"]["iterated"] for n in names]
    after = [r["accelerometers"][n]["std_after_m_s2"]["iterated"] for n in names]
    L = [f"      {c['intervals']} intervals ({c['iterated']} iterated), {c['corrections']} Eq. 20 correction round(s)",
         "      residual std, iterated, 1e-6 m/s^2: before " + " ".join(f"{n} {_fmt(b)}" for n, b in zip(names, before)),
         "                                         after  " + " ".join(f"{n} {_fmt(a)}" for n, a in zip(names, after))]
    groups = [g for g in r["inertia"]["groups"] if g.get("intervals", 0) >= 3]
    if groups:
        g = max(groups, key=lambda g: g["intervals"])
        m, sd = g["principal_moments_kg_m2"], g["principal_moments_std_kg_m2"]
        L.append(f"      inertia from {g['intervals']} intervals at {g['spin_rad_s']:.3f} rad/s: A = {m[0]:.3f} +- {sd[0]:.3f}, "
                 f"B = {m[1]:.3f} +- {sd[1]:.3f}, C = {m[2]:.3f} kg m^2 (fixed)")
    for o in r["leak"]["tank_openings"]:
        if o.get("jump"):
            L.append(f"      leak force at tank {o['tank']} opening: {np.linalg.norm(o['jump']['force_N']) * 1e3:.2f} mN")
    for note in r.get("notes", []):
        L.append(f"      note: {note}")
    return "\n".join(L)


def figures(r: dict, out: Path) -> list[Path]:
    """Figs. 6, 7, 9 and 11 of the paper, from the results."""
    paths = []
    rows = r["intervals"]
    names = list(r["accelerometers"])
    spin = np.array([x["rate_magnitude_rad_s"] for x in rows])
    it = np.array([x["iterated"] for x in rows])
    # Fig. 6: residual per interval, per accelerometer.
    fig, axs = plt.subplots(len(names), 1, figsize=(8, 1.6 * len(names)), sharex=True)
    res = np.array([[x["residual_m_s2"][n] for n in names] for x in rows]) * 1e6
    res0 = np.array([[x["residual_before_m_s2"][n] for n in names] for x in rows]) * 1e6
    for k, (ax, n) in enumerate(zip(np.atleast_1d(axs), names)):
        ax.plot(np.arange(len(rows)), res0[:, k], ".", ms=2, color="0.75", label="before Eq. 20")
        ax.plot(np.flatnonzero(it), res[it, k], ".", ms=3, label="iterated")
        ax.plot(np.flatnonzero(~it), res[~it, k], "+", ms=4, label="not iterated")
        ax.set_ylabel(f"{n}\n1e-6 m/s2")
    np.atleast_1d(axs)[0].set_title("Measured minus predicted output per interval, before (grey) and after Eq. 20 (cf. Fig. 6)")
    np.atleast_1d(axs)[-1].set_xlabel("interval")
    fig.tight_layout()
    paths.append(out / "fig6_residuals.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    # Fig. 7: c.m. against the rate magnitude.
    cm = np.array([x["cm_m"] for x in rows]) * 1e3
    fig, axs = plt.subplots(1, 3, figsize=(11, 3.2))
    for k, ax in enumerate(axs):
        ax.plot(spin[it], cm[it, k], ".", ms=4)
        f = r.get("eq20_fit")
        if f and k != 1:  # com(2), along the spin axis, is not observable (Eq. 18's zero singular value)
            w = np.linspace(spin[it].min() if it.any() else 0, spin.max(), 50)
            ax.plot(w, (f["cm_zero_spin_m"][k] + f["cm_spin_shift_m_per_rad2_s2"][k] * w ** 2) * 1e3, "-")
        ax.set_xlabel("|Omega|, rad/s")
        ax.set_ylabel(f"com({k + 1}), mm")
        if k == 1:
            ax.set_title("along the spin: held at its prior", fontsize=8)
    fig.suptitle("System c.m. against the rate magnitude (cf. Fig. 7)")
    fig.tight_layout()
    paths.append(out / "fig7_cm_vs_spin.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    # Fig. 9: one interval's fitted rates against the integration of the identified system (the batch's).
    chk = r.get("_plots", {}).get("rate_fit_check")
    if chk is not None:
        t, w, xs = (np.asarray(chk[k]) for k in ("t_s", "fit_rad_s", "integrated_rad_s"))
        fig, ax = plt.subplots(figsize=(8, 4))
        for k, lab in enumerate("XYZ"):
            ax.plot(t - t[0], (w[:, k] - w[0, k]) * 1e3, lw=1, label=f"fit {lab}")
            ax.plot(t[1:] - t[0], (xs[:, k] - w[0, k]) * 1e3, ".", ms=1)
        ax.set_xlabel("t - t0, s")
        ax.set_ylabel("Omega - Omega(0), 1e-3 rad/s")
        ax.set_title(f"Interval {chk['interval']}: fit (lines) and Euler integration of the identified system (dots), cf. Fig. 9")
        ax.legend(fontsize=7)
        fig.tight_layout()
        paths.append(out / "fig9_rate_fit.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
        # Fig. 11: per-interval inertia and torque of the largest group.
        g = max(r["inertia"]["groups"], key=lambda g: g.get("intervals", 0))
        sel = [xx for xx in rows if xx["index"] in set(g.get("interval_indices", [])) and xx["inertia"]["converged"]]
        if sel:
            fig, axs = plt.subplots(1, 2, figsize=(10, 3.4))
            Js = np.array([xx["inertia"]["J_kg_m2"] for xx in sel])
            for (i, j), lab in zip([(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)], ["Jxx", "Jyy", "Jzz", "Jxy", "Jxz", "Jyz"]):
                axs[0].plot(Js[:, i, j], ".-", label=lab)
            axs[0].set_ylabel("kg m^2")
            axs[0].legend(fontsize=7, ncol=2)
            T = np.array([xx["inertia"]["torque_principal_N_m"] for xx in sel]) * 1e3
            for k in range(3):
                axs[1].plot(T[:, k], ".-", label=f"tau{k + 1}")
            axs[1].set_ylabel("1e-3 N m (principal)")
            axs[1].legend(fontsize=7)
            fig.suptitle(f"Identified inertia and torque per interval, {len(sel)} intervals (cf. Fig. 11)")
            fig.tight_layout()
            paths.append(out / "fig11_inertia_torque.png")
            fig.savefig(paths[-1], dpi=110)
            plt.close(fig)
    return paths


def write(r: dict, out_dir: str | Path) -> dict:
    """Write batch.json, report.txt and the figures into out_dir; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    res = write_report(out, json_safe({k: v for k, v in r.items() if not k.startswith("_")}), "batch.json",
                       {"report.txt": tables},
                       lambda: [str(p) for p in figures(r, out)])
    return res["outputs"]
