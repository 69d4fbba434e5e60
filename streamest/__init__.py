"""streamest: in-orbit calibration of a spacecraft's motion-sensing subsystem from streaming telemetry."""

from .version import __version__

# The API (streamest/api.py: its __all__, which a test holds to every public function there).
__all__ = ["__version__", "simulate", "batch", "replay", "compare", "diagnose", "trace_pass", "campaign", "import_csv",
           "tumbling_report", "play", "monitor", "info", "list_effects", "scenarios", "summarise_recording", "demo",
           "open_recording", "Recording", "SimulationResult"]


def __getattr__(name: str):
    """`streamest.replay(...)` and the rest of the API, imported on first use (a command starts fast)."""
    if name in __all__:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'streamest' has no attribute {name!r}")


def __dir__() -> list[str]:
    """The package's names: its version and the API."""
    return sorted(__all__)
