"""Residual diagnosis: trace residuals to effects the model lacks, add them, report before and after."""

from .run import diagnose

__all__ = ["diagnose"]
