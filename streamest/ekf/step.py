"""One span of telemetry through the filter kernel, causally: pieces, blocks, the kernel's bundles, its outputs.

The preprocessing is done below the estimator, once for replay and the live monitor alike:
preprocess/stream.py cuts the spans into pieces (each span's tail held back, a long gap starting
a new pass), preprocess/blocks.py turns a piece into updates, preprocess/context.py gives the
linear terms' regressors and preprocess/model_inputs.py the process model's inputs. This module
binds them into the kernel's bundles (kernel_inputs.py) and records what the kernel writes.
"""

from __future__ import annotations

import numpy as np

from ..preprocess import context
from ..preprocess.stream import Piece
from ..telemetry.frames import Telemetry
from . import acquisition, filter as kf, kernel_inputs
from .state import EkfRun, acquire, restart


def run_span(run: EkfRun, tel: Telemetry, final: bool = False) -> None:
    """Filter one span of telemetry; the state carries over (a long gap inside starts a new pass).

    The span's last second waits for the next span (run.stream; finish() filters it at the end),
    so that the result does not depend on how the telemetry was cut into spans.
    """
    for piece in run.stream.pieces(tel, run.t_last, final):
        _run_piece(run, piece)


def finish(run: EkfRun) -> None:
    """Filter the tail the last span held back (the end of the telemetry)."""
    if run.stream.pending is not None:
        run_span(run, Telemetry.concat([], run.body.accel_names), final=True)


def _run_piece(run: EkfRun, piece: Piece) -> None:
    body, model, L = run.body, run.model, run.model.layout
    tel = piece.tel
    b = run.blocks.build(tel, run.t_last, piece.lookahead, piece.hk_ahead)
    if b is None:
        return
    m = body.n_accel
    t, g, g_ok = b.t_s, b.gyro_rad_s, b.gyro_ok
    reset = None
    if b.restarted:
        reset = restart(run, b.frames.gyro_rad_s[: int(body.sample_rate_hz)].astype(float).mean(axis=0))
    X = context.linear_regressors(L.accel_terms, b.hk_rows, body, lambda: run.blocks.sun_azimuth(b), t_s=t,
                                  gyro_rad_s=g)
    tu = kernel_inputs.tuning(model, body, run.noise_var)
    parts = run.inputs.inputs(tel, b, piece.aux_ahead)
    inputs = np.hstack([kernel_inputs.pack_inputs(len(t), **{k: v for k, v in parts.items() if k != "torque_term_g"}),
                        parts["torque_term_g"]])
    decim = max(1, int(round(body.sample_rate_hz / model.average_frames)))  # about one output per second
    emit = (b.block % decim == 0).astype(np.uint8)  # by absolute block number: the same outputs however cut
    if run.stats.shape[1] == 0:
        run.stats = kf.new_counters(m + 3)
    ix, tm, geo = kernel_inputs.index(L), kernel_inputs.terms(L, body), kernel_inputs.geometry(body)
    a, X = np.ascontiguousarray(b.accel_m_s2), np.ascontiguousarray(X)
    if b.restarted:
        run.acquisition.t_s.clear()
        run.acquisition.rate_rad_s.clear()
    # The inertia acquisition splits the piece where its stretch of quiet gyro data is complete.
    split = None
    if model.acquire_s > 0 and not run.acquisition.done and L.has("inertia_ratios"):
        quiet = (b.boost == 0) & g_ok.all(axis=1)
        split = acquisition.gather(run.acquisition, t, g @ np.linalg.pinv(body.gyro.axes).T, quiet, model.acquire_s)
    bounds = [(0, len(t))] if split is None else [(0, split + 1), (split + 1, len(t))]
    for i0, i1 in bounds:
        if i0 > 0:
            reset = acquire(run, geo.Q0)
        if i1 <= i0:
            continue
        sl = slice(i0, i1)
        frames = kf.Frames(t[sl], a[sl], b.accel_ok[sl], g[sl], g_ok[sl], X[sl], b.boost[sl], b.freeze[sl], emit[sl],
                           inputs[sl])
        out = kf.Output.for_frames(frames, L.n)
        if run.calls is not None:
            run.calls.add(frames, ix, geo, tm, tu, run.x, run.P, run.t_last, run.stats, reset)
        done, written, run.t_last = kf.run_span(run.x, run.P, frames, ix, geo, tm, tu, run.t_last, run.stats,
                                                out, kf.Store.none(L.n, m))
        if done < 0:
            raise FloatingPointError(f"the EKF state diverged at t = {t[i0 - 1 - done]:.2f} s (frame block {-1 - done} "
                                     f"of the span starting at {t[0]:.1f} s); the model file's tuning does not fit this pass")
        out = out.written(written)
        run.trace_t.append(out.t)
        run.trace_x.append(out.x)
        run.trace_sig.append(out.sig)
        run.trace_stats.append(out.stats)
        reset = None
    run.frames += len(b.frames)
