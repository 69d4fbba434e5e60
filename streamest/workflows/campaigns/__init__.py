"""Campaigns: Monte Carlo over seeds, effects and settings (or a mission's recordings), on a local
process pool or a Dask cluster, resumable, with aggregates and a report.

spec (TOML -> tasks with keys) -> engines (local, dask) -> tasks (one pass each) -> store (one
JSON per key) -> aggregate -> report/campaign_report.
"""

from .run import campaign

__all__ = ["campaign"]
