"""When the gas leak began, from telemetry: the first tank opening, or the start of the data if
the high-pressure circuit is already pressurised there (the leak is then older than the data)."""

from __future__ import annotations

import math

PRESSURISED_BAR = 1.0  # HPT above this at the first sample: the circuit is open, so is the leak


def leak_onset_s(events, first_hpt_bar: float, start_s: float) -> float:
    """The leak's onset, s (the recording's clock): the first `tank_open` event, else `start_s`
    when the first HPT is above PRESSURISED_BAR, else inf (no leak in the data)."""
    opens = [e.t_s for e in events if e.kind == "tank_open"]
    if opens:
        return float(min(opens))
    return float(start_s) if math.isfinite(first_hpt_bar) and first_hpt_bar > PRESSURISED_BAR else math.inf
