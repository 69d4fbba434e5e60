"""The paper's batch calibration, the interval method, one module per stage.

database (preprocess and select intervals, per pass) -> euler_fit (Eq. 5 form, Eq. 8) ->
cm_rate (Eq. 18) -> global_fit / calibrate (Eq. 20 loop) -> inertia (Eqs. 9-15) -> leak ->
gyro_check; run.batch ties them together (streamest.batch is the public entry point).
"""
