"""The streaming EKF (issue 4): state layout, process and measurement models, the compiled step.

Built from model/: Euler's equations (rigid_body) for the process, Eq. 16 (kinematics) for the
accelerometers. In progress: `ekf.replay.replay(path)` runs the filter causally over a recording
(1/3 s block means, chi-squared gate, Joseph form) and returns the final state; the command, the
/estimate/ recordings, the truth check, the smoother, the Monte Carlo consistency benchmark and
the replay regression case are still to come (see issue 4).
"""
