"""Preprocessing (the paper's Sloshpost steps): counts to m/s^2, spikes, voltage dips, smoothing."""

from .pipeline import Preprocessed, PreprocessReport, preprocess

__all__ = ["preprocess", "Preprocessed", "PreprocessReport"]
