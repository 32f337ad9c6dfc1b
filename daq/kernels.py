"""Compiled kernels of the daemon's per-tick and per-MVN-sample work (numba, optional), with their numpy twins.

At 100 Hz the daemon's cost is numpy's and scipy's per-call overhead, not arithmetic: one
``scipy.signal.sosfilt`` of one sample takes ~100-200 µs of validation for ~40 multiplications, one MVN
sample's q ~150 µs of small-array calls. The kernels here do each in one call:

* `sos_step`: one sample through a cascade of biquads (direct form II transposed), state updated in place,
  the same operations in the same order as scipy's ``sosfilt`` (so the same numbers: tests/daq/test_kernels.py).
* `q_from_joint_angles`, `q_from_segment_quats`: one MVN sample to q (``daq.body.mvn`` calls them for a single
  sample; its numpy path stays the reference and the batch path).
* `quat_to_matrix_small`: a few quaternions to rotation matrices (``daq.rotations.quat_to_matrix``).
* `compensate`: one tick's cuff gravity, offsets and bias (``daq.processing.Compensation.compensate``).
* `slerp_pair`: one pair of quaternions interpolated (``daq.rotations.quaternion_slerp``, the resampler's).

`AVAILABLE` says whether numba is installed (the optional "fast" extra) and RHHI_NO_NUMBA is not 1; without it
every caller keeps a numpy path. The kernels are compiled for fixed signatures (float64, C-contiguous), so a
call with other types raises instead of compiling on the 100 Hz path; `load()` compiles them (or loads them
from numba's on-disk cache next to this file) and `daq.processing.OnlineProcessor` calls it when it is built,
i.e. at daemon start, not on the first tick, if WANTED. They keep the GIL (a kernel of a few µs that released it would
wait for it again behind the bus reader).
"""

from __future__ import annotations

import importlib.util
import os
import sys
import threading
from typing import Any

import numpy as np

AVAILABLE = os.environ.get("RHHI_NO_NUMBA") != "1" and importlib.util.find_spec("numba") is not None
# The daemon compiles them only when asked (RHHI_DAQ_KERNELS=1): with numba in the daemon's process the
# loaded `bench/daemon.py --split` runs lost RFT80 samples in 4 of 9 (0 of 9 without; bench/README.md,
# "daemon CPU, session 5"), and that is not traced. Without them the numpy twins run.
WANTED = os.environ.get("RHHI_DAQ_KERNELS") == "1"

sos_step: Any = None  # sos_step(sos (S, 6), z (S, 2, D), x (D,), y (D,)) -> None, once load() ran
q_from_joint_angles: Any = None  # (deg (7, 3), signs (7, 3), offsets (10,), q (10,)) -> bool (False: not finite)
q_from_segment_quats: Any = None  # (quats (5, 4), offsets (10,), q (10,)) -> bool (False: not a unit quaternion)
quat_to_matrix_small: Any = None  # (quats (N, 4), out (N, 3, 3)) -> None; NaN matrices for zero or NaN norms
compensate: Any = None  # (w, offsets, bias (S, 6), R (S, 3, 3), masses (S,), coms (S, 3), gravity (3,), out (S, 6))
slerp_pair: Any = None  # (q0 (4,), q1 (4,), u, out (4,)) -> None
_lock = threading.Lock()
_loaded = False
error: str | None = None  # why the compiled kernels could not be loaded, if they could not


def sos_step_numpy(coefficients: tuple[tuple[float, ...], ...], z: np.ndarray, x: np.ndarray) -> np.ndarray:
    """`kernels_jit.sos_step` vectorised over the channels (the same operations per channel): coefficients per section
    (b0, b1, b2, a1, a2) as floats, z (S, 2, D) updated in place, x (D,) -> y (D,)."""
    x_cur = x
    for s, (b0, b1, b2, a1, a2) in enumerate(coefficients):
        zs = z[s]
        x_new = b0 * x_cur + zs[0]
        zs[0] = b1 * x_cur - a1 * x_new + zs[1]
        zs[1] = b2 * x_cur - a2 * x_new
        x_cur = x_new
    return x_cur


def load() -> bool:
    """Compile the kernels (or load them from numba's cache) once; True when the compiled ones are in use.

    A numba that is installed but cannot compile them (a broken install) leaves the numpy paths in use, with
    one line on stderr: acquisition does not depend on the extra."""
    global sos_step, q_from_joint_angles, q_from_segment_quats, quat_to_matrix_small, compensate, slerp_pair
    global _loaded, error
    if not AVAILABLE:
        return False
    with _lock:
        if not _loaded and error is None:
            try:
                from daq import kernels_jit as jit
            except Exception as exc:  # noqa: BLE001 - numba's import or compilation failing, whatever its error
                error = f"{type(exc).__name__}: {exc}"
                print(f"rhhi: warning: numba kernels unavailable, numpy path in use ({error})", file=sys.stderr)
                return False
            sos_step = jit.sos_step
            q_from_joint_angles = jit.q_from_joint_angles
            q_from_segment_quats = jit.q_from_segment_quats
            quat_to_matrix_small = jit.quat_to_matrix_small
            compensate = jit.compensate
            slerp_pair = jit.slerp_pair
            _loaded = True
    return _loaded
