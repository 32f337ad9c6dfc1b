"""The closed loop's per-sample stepping (hw_sim.patient.simulate) as one compiled call (numba, optional).

`simulate` steps ~1,000 samples a trial, each a dozen small numpy calls (a nearest-point search on the
path, the corrective pushes, the Euler step): numpy's per-call overhead is nearly all of its time. The
kernel does the same arithmetic per sample in the same order (squared distances summed as numpy sums ten
values, the first minimum wins), so its q equals the numpy loop's to rounding (tests/hw_sim/
test_patient_kernel.py; the numpy loop stays the reference and the path without numba). The cohort writer
loads it (`load`: numba's import, then compiled or read from numba's disk cache next to this file) before it
simulates 42 sessions; elsewhere simulate keeps the numpy loop unless something loaded the kernel.
RHHI_NO_NUMBA=1 forces the numpy path.
"""

from __future__ import annotations

import importlib.util
import os
from typing import Any

import numpy as np

AVAILABLE = os.environ.get("RHHI_NO_NUMBA") != "1" and importlib.util.find_spec("numba") is not None
_kernel: Any = None


def load() -> Any:
    """The compiled kernel, compiled (or loaded from numba's disk cache) by this first call; None without numba."""
    global _kernel, _sqdist_c, _push_c, _nearest_c
    if _kernel is None and AVAILABLE:
        import numba

        jit = numba.njit(cache=True, nogil=True)
        # each helper is compiled before the functions that call it (numba resolves them as globals)
        _sqdist_c = jit(_sqdist)
        _push_c = jit(_push)
        _nearest_c = jit(_nearest)
        kernel = jit(_step_kernel)
        _warm_up(kernel)  # compiled (or read from the cache) now: a process forked after this has it
        _kernel = kernel
    return _kernel


def loaded() -> Any:
    """The kernel if this process loaded it already (`load`), else None: simulate's default."""
    return _kernel


def _warm_up(kernel: Any) -> None:
    """One call on a two-sample trial, so that numba compiles (or loads) the kernel for float64 arrays."""
    z = np.zeros((2, 10))
    ones = np.ones(10)
    kernel(z, z, ones, ones, ones, ones, z, z[:1], ones, 1.0, 0.01, np.empty((2, 10)))


def _sqdist(a: np.ndarray, i: int, q: np.ndarray) -> float:
    """Σ_j (a[i, j] − q[j])² for 10 values in numpy's order (pairwise: 8 partial sums, then the rest)."""
    r0 = (a[i, 0] - q[0]) ** 2
    r1 = (a[i, 1] - q[1]) ** 2
    r2 = (a[i, 2] - q[2]) ** 2
    r3 = (a[i, 3] - q[3]) ** 2
    r4 = (a[i, 4] - q[4]) ** 2
    r5 = (a[i, 5] - q[5]) ** 2
    r6 = (a[i, 6] - q[6]) ** 2
    r7 = (a[i, 7] - q[7]) ** 2
    s = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for j in range(8, a.shape[1]):
        s += (a[i, j] - q[j]) ** 2
    return s


def _push(q: np.ndarray, postures: np.ndarray, gain: np.ndarray, two_w2: float, out: np.ndarray) -> None:
    """out = gain · Σ_p exp(−|q_p − q|² / 2w²) (q_p − q), as the numpy loop's push term."""
    nj = q.shape[0]
    for j in range(nj):
        out[j] = 0.0
    for p in range(postures.shape[0]):
        w = np.exp(-_sqdist_c(postures, p, q) / two_w2)
        for j in range(nj):
            out[j] += w * (postures[p, j] - q[j])
    for j in range(nj):
        out[j] = gain[j] * out[j]


def _nearest(path: np.ndarray, q: np.ndarray, lo: int, hi: int) -> int:
    best = lo
    low = np.inf
    for k in range(lo, hi):
        v = _sqdist_c(path, k, q)
        if v < low:
            low = v
            best = k
    return best


def _step_kernel(
    q_int: np.ndarray,
    base: np.ndarray,
    stiffness: np.ndarray,
    kk: np.ndarray,
    inv_i: np.ndarray,
    denom: np.ndarray,
    path: np.ndarray,
    push_postures: np.ndarray,
    push_gain: np.ndarray,
    two_w2: float,
    dt: float,
    q_out: np.ndarray,
) -> None:
    """hw_sim.patient.simulate's loop: q_out (N, 10) from q_int and base (N, 10) (see there)."""
    n, nj = q_int.shape
    m = path.shape[0]
    delta = np.zeros(nj)
    vel = np.zeros(nj)
    q = np.empty(nj)
    push = np.empty(nj)
    force = np.empty(nj)
    k_near = _nearest_c(path, q_int[0], 0, m)
    for i in range(n):
        for j in range(nj):
            q[j] = q_int[i, j] + delta[j]
        lo, hi = max(0, k_near - 12), min(m, k_near + 13)
        k_near = _nearest_c(path, q, lo, hi)
        if (k_near == lo and lo > 0) or (k_near == hi - 1 and hi < m):
            k_near = _nearest_c(path, q, 0, m)
        _push_c(q, push_postures, push_gain, two_w2, push)
        for j in range(nj):
            force[j] = stiffness[j] * (path[k_near, j] - q_int[i, j]) + push[j] + base[i, j]
        if i == 0:
            for _ in range(4):
                for j in range(nj):
                    delta[j] = force[j] / kk[j]
                    q[j] = q_int[0, j] + delta[j]
                _push_c(q, push_postures, push_gain, two_w2, push)
                for j in range(nj):
                    force[j] = stiffness[j] * (path[k_near, j] - q_int[0, j]) + push[j] + base[0, j]
        for j in range(nj):
            vel[j] = (vel[j] + inv_i[j] * (force[j] - kk[j] * delta[j])) / denom[j]
            delta[j] = delta[j] + dt * vel[j]
            q_out[i, j] = q_int[i, j] + delta[j]


_sqdist_c: Any = _sqdist
_push_c: Any = _push
_nearest_c: Any = _nearest
