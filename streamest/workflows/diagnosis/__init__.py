"""Residual diagnosis: trace residuals to effects the model lacks, add them, report before and after.

    evidence.py      the interface: the pass, an evidence path, its evidence; the stages
    dictionary.py    the one dictionary of candidates (registry effects, traced signals, leads)
    paths/           the evidence paths, one module each
    tracer.py        the tracer's statistics (shift-calibrated z, white-noise tests, signatures)
    conclusions.py   what counts as found, what stays unexplained, as JSON
    fit_check.py     the EKF runs compared, and the one rule for "fits worse"
    verify.py        model changes one at a time, never one that fits worse
    run.py           diagnose(): one loop over the paths, stage by stage; trace_pass(): the signals stage
    model_file.py    the model files it writes
    scoring.py       a diagnosis scored against the simulation truth (campaigns)
"""

from .run import diagnose, trace_pass

__all__ = ["diagnose", "trace_pass"]
