"""The diagnosis' one interface: the pass being diagnosed, an evidence path, what a path gathers.

An evidence path (paths/) looks at the pass and the current model file, from one side, and returns
its Evidence: candidate conclusions (what it found, with the statistic, p, the halves), what it
tried, what it cannot explain, what it could have seen. The diagnosis (run.py) is one loop over
the paths, stage by stage:

    registry   the registry's effects: batch intervals, the torque law, the EKF's state
    signals    the dictionary's signals, on what the registry's findings leave: the batch intervals'
               residuals, the EKF's innovations (the torque law's signals came with its registry pass)

and each stage's conclusions (conclusions.py), checked never to make the fit worse (verify.py),
give the model the next stage starts from. Every path takes its candidates from the one
dictionary (dictionary.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Protocol

from ...config.body import Body
from ...interval_method.run import NoIntervalsError, database
from ...telemetry.mcap_io import Recording

ALPHA = 0.01  # the family-wise false-alarm rate of each path's test (Bonferroni over its candidates)
HALF_T = 2.0  # a finding replicates where each half's coefficient keeps its sign beyond this many standard errors
PLAUSIBLE = 100.0  # a registry effect's coefficient beyond this many times its realistic magnitude is not it
STAGES = ("registry", "signals")


@dataclass
class PassContext:
    """The pass being diagnosed: its recordings, body, starting model file, the test's alpha, and
    what several paths read (the batch database, made once), and the evidence gathered so far."""

    paths: list[str]
    body: Body | None
    model: str | Path | None
    alpha: float = ALPHA
    ekf: bool = True  # False: the batch paths only (no EKF runs)
    workers: int = 1
    say: Callable[[str], None] = lambda _s: None
    housekeeping: bool = True
    batch: tuple | None = None  # (passes, intervals, body) of interval_method.run.database
    no_intervals: str = ""  # why there are no batch intervals ("" where there are)
    # the batch's iterated intervals, their Eq. 18 solutions and the joint Eq. 20 fit with what the
    # registry stage added: the residuals the signals stage traces
    batch_fit: tuple | None = None
    evidence: dict = field(default_factory=dict)  # path name -> Evidence

    @classmethod
    def open(cls, paths: list[str | Path], body: Body | None, model, alpha: float = ALPHA, ekf: bool = True,
             workers: int = 1, say: Callable[[str], None] | None = None) -> "PassContext":
        """The pass, with its batch intervals where its recordings have housekeeping (a log without
        temperatures, HPT or bus voltage has none: the EKF's paths alone)."""
        say = say or (lambda _s: None)
        paths = [str(p) for p in paths]
        p = cls(paths, body, model, alpha, ekf, workers, say, "/mss/housekeeping" in Recording(paths[0]).topics)
        if not p.housekeeping:
            if len(paths) > 1:
                raise ValueError("diagnose: a log without housekeeping is diagnosed alone; give one recording")
            p.no_intervals = NO_HOUSEKEEPING
            return p
        try:
            p.batch = database(paths, body, say)
            p.body = p.batch[2]
        except NoIntervalsError as exc:
            # A pass too short for the paper's intervals still has its EKF paths (if the EKF was asked for).
            if not ekf or len(paths) > 1:
                raise
            say(f"{exc}; the EKF path alone")
            p.no_intervals = f"{exc}: no batch intervals; the EKF path alone"
        return p

    @property
    def path(self) -> str:
        """The (first) recording: the one the EKF's paths filter."""
        return self.paths[0]

    @property
    def has_intervals(self) -> bool:
        """Whether the batch paths have intervals to test on."""
        return self.batch is not None


NO_HOUSEKEEPING = "no housekeeping in this recording: no batch intervals; the EKF path alone"


@dataclass
class Evidence:
    """What one path gathered: its own result (the path's dataclass: every candidate it tried, its
    statistics), read by the stage's conclusions."""

    path: str
    stage: str
    result: object


class EvidencePath(Protocol):
    """One side from which the pass is looked at."""

    name: str  # as findings name it: batch-intervals, batch-torque, ekf, batch-intervals-signals, ekf-innovations
    stage: str  # one of STAGES

    def applies(self, p: PassContext) -> bool:
        """Whether this pass has what the path looks at."""

    def gather(self, p: PassContext, model: str | Path | None) -> Evidence:
        """The path's evidence, with the model file the stage starts from."""
