"""The text of a pass's first look (preprocess/pass_summary.summarise): plateaus, events, sensor levels."""

from __future__ import annotations


def format_summary(s: dict) -> str:
    """Text of a `summarise()` result."""
    lines = ["  spin plateaus (from the gyros)"]
    for p in s["plateaus"]:
        lines.append(f"    {p['start_s']:9.1f} s -> {p['end_s']:9.1f} s   |omega| = {p['spin_rad_s']:.4f} rad/s")
    lines.append("  events      " + (", ".join(f"{k} x{v}" for k, v in sorted(s["events"].items())) or "none"))
    if s["hpt_bar"]:
        lines.append(f"  HPT         {s['hpt_bar'][0]:.1f} .. {s['hpt_bar'][1]:.1f} bar")
        lines.append(f"  bus         {s['bus_voltage_V'][0]:.2f} .. {s['bus_voltage_V'][1]:.2f} V")
        lines.append(f"  T_b         {s['box_temperature_degC'][0]:.2f} .. {s['box_temperature_degC'][1]:.2f} degC")
    lines.append("  accelerometer output (nominal scale), mean / std, m/s^2")
    for n, m in s["accel_mean_m_s2"].items():
        lines.append(f"    {n:<4} {m: .3e} / {s['accel_std_m_s2'][n]:.3e}   saturated {s['accel_saturated_samples'][n]}")
    return "\n".join(lines)
