"""The evidence paths, one module each, behind one interface (evidence.EvidencePath), in the order the
diagnosis walks them (run.py): each stage's paths in turn."""

from .batch_intervals import BatchIntervalsPath
from .ekf_state import EkfStatePath
from .innovations import InnovationsPath
from .interval_signals import IntervalSignalsPath
from .torque_law import TorqueLawPath

PATHS = (BatchIntervalsPath(), TorqueLawPath(), EkfStatePath(), IntervalSignalsPath(), InnovationsPath())

__all__ = ["PATHS"]
