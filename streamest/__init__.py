"""streamest: in-orbit calibration of a spacecraft's motion-sensing subsystem from streaming telemetry."""

__version__ = "0.1.0"

from .api import (Recording, SimulationResult, batch, campaign, compare, demo, diagnose, import_csv, replay, tumbling_report, info, list_effects, monitor, open_recording, play,  # noqa: E402
                  scenarios, simulate, summarise_recording)

__all__ = ["__version__", "simulate", "batch", "replay", "compare", "diagnose", "campaign", "import_csv", "tumbling_report", "play", "monitor", "info", "list_effects", "scenarios", "summarise_recording", "demo",
           "open_recording", "Recording", "SimulationResult"]
