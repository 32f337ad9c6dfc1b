"""The built-in look-up-table learner (Luciani et al. 2024): nearest stored (q, q̇), its τ, a 3 Hz low-pass.

Parameters: cutoff_hz (default 3.0), filter_order (Butterworth order, default 4,
as the project's other low-pass filters), sample_rate_hz (None: from the
demonstrations' t — the median sample period — unless every demonstration's t
lies within [0, 1], the paper's normalised time, in which case 100 Hz, the
acquisition grid), filter ("zero_phase", default, or "causal": how the
off-line reconstruction `predict_offline` filters), scaling ("none", default:
the paper's Euclidean distance on raw (q, q̇) in rad and rad/s, or "standard":
each feature divided by its standard deviation over the training samples).

The filter: `step` (on-line, in the daemon) is necessarily causal and runs it
one sample at a time; `predict` runs the same second-order sections over the
trial (scipy.signal.sosfilt), so a step after reset through a trial equals
predict over it. `predict_offline` is what an off-line evaluation uses: with
filter = "zero_phase" the same sections forward and backward
(scipy.signal.sosfiltfilt: no lag, the squared magnitude response, as the
rest of the off-line chain), with "causal" it is `predict`. The paper does
not say which; its evaluation is off-line.

State (model file arrays): samples (M, 20) [q, q̇] (unscaled), torques (M, 10),
sample_rate_hz (1,), and with scaling "standard" feature_scale (20,).
The search structures are rebuilt on load.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from typing import ClassVar

import numpy as np
from scipy.signal import butter, sosfilt, sosfilt_zi, sosfiltfilt

from learners.base import (
    N_DOF,
    Demonstration,
    Learner,
    Reproducer,
    TaskFrames,
    check_demonstrations,
    check_kinematics,
    check_sample,
    expect_shape,
)
from learners.errors import DemonstrationError, ModelFileError
from learners.hookspecs import hookimpl
from learners.params import Bound
from plugins import lut_kernels

DEFAULT_SAMPLE_RATE_HZ = 100.0
FILTERS = ("zero_phase", "causal")
SCALINGS = ("none", "standard")


def estimate_sample_rate(demos: Sequence[Demonstration]) -> float:
    """Sample rate (Hz) from the demonstrations' t; 100 Hz when t is normalised to [0, 1]."""
    if all(d.t.min() >= 0.0 and d.t.max() <= 1.0 for d in demos):
        return DEFAULT_SAMPLE_RATE_HZ
    dt = np.concatenate([np.diff(d.t) for d in demos])
    dt = dt[dt > 0]
    if dt.size == 0:
        return DEFAULT_SAMPLE_RATE_HZ
    return float(1.0 / np.median(dt))


_SHAPE = (N_DOF,)
_F64 = np.dtype(np.float64)
_BLOCK = 16  # stored samples per block of the on-line search (consecutive samples of one trajectory)
_SLACK = 1e-10  # relative margin of the pruning bounds: rounding never prunes a possible nearest sample
_FAR = 1e300  # squared norms beyond this may overflow: a scaled scan instead
_QUERY_CHUNK = 128  # queries per block of the batch search
_GROUP = 8  # blocks per group of the compiled on-line search (plugins.lut_kernels)


def _filter_state_space(sos: np.ndarray) -> np.ndarray:
    """The cascade of second-order sections as one state update M (2S+1, 2S+1).

    [y, z'] = M @ [u, z] with u the input and z the sections' direct-form-II-
    transposed states stacked (z_s0, z_s1 per section, as scipy's sosfilt keeps them).
    """
    n_sec = sos.shape[0]
    n = 2 * n_sec + 1
    rows = np.zeros((n, n))
    inp = np.zeros(n)
    inp[0] = 1.0  # the input u, as a row over [u, z]
    for s, (b0, b1, b2, _, a1, a2) in enumerate(sos):
        e0, e1 = np.zeros(n), np.zeros(n)
        e0[1 + 2 * s], e1[2 + 2 * s] = 1.0, 1.0
        out = b0 * inp + e0
        rows[1 + 2 * s] = b1 * inp - a1 * out + e1
        rows[2 + 2 * s] = b2 * inp - a2 * out
        inp = out
    rows[0] = inp
    return rows


class NearestSample:
    """Exact nearest stored sample by Euclidean distance, for one query at a time or a batch.

    The stored samples (M, F) are cut into blocks of consecutive samples (pieces
    of a trajectory, thin tubes in (q, q̇)), each with its centre and radius. A
    query computes its distance to every centre in one matrix-vector product,
    keeps the blocks whose nearest possible member (centre distance − radius) is
    not farther than a known upper bound — the distance to a hint, on-line the
    previous query's nearest sample, since queries move little from one tick to
    the next — and compares the kept blocks' samples exactly. Unlike a KD-tree in
    20 dimensions, the cost stays small for queries far from every stored sample.

    The answer is the argmin of the squared distance computed by `_sqdist` over
    the kept samples, the lowest index among equal distances, whatever the hint:
    the pruning margins keep every sample that could tie. `nearest` (a batch)
    takes the KD-tree's nearest where the second nearest is clearly farther and
    asks `nearest_one` otherwise, so both give the same index for every query.
    """

    def __init__(self, samples: np.ndarray, block: int = _BLOCK) -> None:
        X = np.asarray(samples, dtype=np.float64)
        m, f = X.shape
        self.n_samples, self.n_features, self.block = m, f, int(block)
        self.center = X.mean(axis=0)
        Xc = X - self.center  # centred: smaller norms, smaller rounding in the bounds
        # blocks of `block` consecutive samples, also cut where one sample jumps far from the last
        # (the start of another trajectory), so a block stays a thin piece of one trajectory
        step = np.sqrt(((Xc[1:] - Xc[:-1]) ** 2).sum(axis=1))
        moving = step[step > 0]  # a dwell (repeated samples) must not make every motion a jump
        jump = np.flatnonzero(step > 10.0 * np.median(moving)) + 1 if moving.size > 1 else np.zeros(0, dtype=np.intp)
        bounds = np.unique(np.concatenate([[0, m], jump]))
        starts = np.concatenate([np.arange(a, b, self.block) for a, b in zip(bounds[:-1], bounds[1:], strict=True)])
        ends = np.append(starts[1:], m)
        nb = starts.size
        padded = np.full((nb, self.block, f), np.inf)  # padding is infinitely far from every query
        index = np.full((nb, self.block), -1, dtype=np.intp)  # stored index of each block slot
        centres = np.empty((nb, f))
        radii = np.empty(nb)
        for b, (a, e) in enumerate(zip(starts, ends, strict=True)):
            members = Xc[a:e]
            padded[b, : e - a] = members
            index[b, : e - a] = np.arange(a, e)
            centres[b] = members.mean(axis=0)
            radii[b] = np.sqrt(((members - centres[b]) ** 2).sum(axis=1)).max()
        self._blocks = padded
        self._rows = padded.reshape(nb, self.block * f)  # a block per row: gathers and subtracts faster
        self._slot_index = index.reshape(-1)
        self._data = Xc
        radii = radii * (1.0 + _SLACK) + 1e-300
        cn = np.einsum("bf,bf->b", centres, centres)
        # one product gives, per block, |x − c|² − r² minus a rounding allowance (the allowance
        # for |x|² is taken off the other side): keep the block when that is ≤ U² + 2 U r − |x|²
        self._bound = np.asfortranarray(  # column-major: the faster matrix-vector product here
            np.hstack([-2.0 * centres, (cn * (1.0 - _SLACK) - radii**2)[:, None]])
        )
        self._radii = radii
        self._bound_t = np.ascontiguousarray(self._bound[:, :f].T)  # (F, nb) for the batch
        self._bound_c = np.ascontiguousarray(self._bound[:, f])
        self._r2 = radii**2
        # the on-line test in one product: [−2c, const, r, 1] · [x, 1, −2U, −s] ≤ 0 keeps a block
        self._bound_ext = np.asfortranarray(np.hstack([self._bound, radii[:, None], np.ones((nb, 1))]))
        self._norms = np.einsum("mf,mf->m", Xc, Xc)  # |p|² of every stored (centred) sample
        # the compiled search's operands (plugins.lut_kernels), None without numba
        self._kernel: tuple[np.ndarray, ...] | None = None
        self._packed: tuple[np.ndarray, np.ndarray] | None = None  # the same in two arrays (the step kernel's)
        if lut_kernels.AVAILABLE:
            groups = np.arange(0, nb + _GROUP, _GROUP).clip(max=nb)
            groups = groups[np.r_[True, np.diff(groups) > 0]]
            g_centres = np.stack([centres[a:e].mean(axis=0) for a, e in zip(groups[:-1], groups[1:], strict=True)])
            g_radii = np.array(
                [
                    (np.sqrt(((centres[a:e] - g_centres[g]) ** 2).sum(axis=1)) + radii[a:e]).max()
                    for g, (a, e) in enumerate(zip(groups[:-1], groups[1:], strict=True))
                ]
            )
            ng = groups.size - 1
            centres_g = np.full((ng * _GROUP, f), np.inf)  # the blocks' centres by group, padded far away
            centres_g[:nb] = centres
            radii_g = np.zeros(ng * _GROUP)
            radii_g[:nb] = radii
            self._packed = lut_kernels.pack_index(
                self._data,
                centres_g.reshape(ng, _GROUP, f).transpose(0, 2, 1),
                radii_g.reshape(ng, _GROUP),
                groups.astype(np.intp),
                g_centres.T,
                g_radii * (1.0 + _SLACK) + 1e-300,
                padded.transpose(0, 2, 1),
                self._slot_index,
            )
            self._kernel = lut_kernels.unpack_index(*self._packed)  # views of the packed arrays
        self._d = np.empty(self.block)
        self._xa = np.empty(f + 3)
        self._xa[f] = 1.0
        self._x = self._xa[:f]
        self._y = np.empty(nb)
        self._xt = np.empty(self.block * f)  # the query repeated once per block slot
        self._xt_slots = self._xt.reshape(self.block, f)
        self._t = np.empty(nb)

    def searcher(self) -> NearestSample:
        """A view of the same blocks with its own scratch buffers (one per reproducer or thread)."""
        other = copy.copy(self)
        other._xa = self._xa.copy()
        other._x = other._xa[: self.n_features]
        other._y = np.empty_like(self._y)
        other._t = np.empty_like(self._t)
        other._d = np.empty_like(self._d)
        other._xt = np.empty_like(self._xt)
        other._xt_slots = other._xt.reshape(self.block, self.n_features)
        return other

    def nearest_one(self, x: np.ndarray, hint: int = -1) -> int:
        """Index of the stored sample nearest to x (F,); `hint` a stored index likely near (or −1)."""
        xc = self._x
        np.subtract(x, self.center, out=xc)
        return self._nearest_centred(hint)

    def _nearest_centred(self, hint: int) -> int:
        """The search for the query already centred in self._x; −1 when it is not finite."""
        xc = self._x
        if self._kernel is not None:
            kernel = lut_kernels.nearest_kernel or lut_kernels.load()
            i = int(kernel(xc, hint, _SLACK, _FAR, *self._kernel, self._d))
            if i >= 0:
                return i
            # too large for squared distances, or not finite: the numpy path's own handling below
        xn = float(np.dot(xc, xc))
        if not xn <= _FAR:  # NaN, inf, or so large that squared distances may overflow
            return self._far_nearest(xc) if np.isfinite(xc).all() else -1
        y = self._y
        xa = self._xa
        f = self.n_features
        if hint < 0:
            np.dot(self._bound, xa[: f + 1], out=y)
            hint = int(self._slot_index[int(np.argmin(y + self._r2)) * self.block])  # nearest centre's block
        # U ≥ |x − p_hint|, from |p|² − 2 p·x + |x|² with an allowance for its rounding
        pn = float(self._norms[hint])
        u2 = pn - 2.0 * float(np.dot(self._data[hint], xc)) + xn
        u = math.sqrt(max(u2, 0.0) * (1.0 + _SLACK) + _SLACK * (pn + xn)) + 1e-300
        xa[f + 1] = -2.0 * u
        xa[f + 2] = xn * (1.0 - _SLACK) - u * u
        np.dot(self._bound_ext, xa, out=y)
        keep = (y <= 0.0).nonzero()[0]
        diff = self._rows.take(keep, axis=0)
        np.copyto(self._xt_slots, xc)
        diff -= self._xt
        dist = _sqdist(diff.reshape(keep.size, self.block, self.n_features))
        j = int(dist.argmin())
        if not dist.item(j) <= _FAR:  # stored samples beyond ±1e150
            return self._far_nearest(xc)
        return int(self._slot_index[int(keep[j // self.block]) * self.block + j % self.block])

    def _far_nearest(self, xc: np.ndarray) -> int:
        """Nearest stored sample to a query so far away that squared distances overflow (a scan, rare)."""
        scale = float(np.abs(xc).max())
        data = self._data
        return int(np.argmin(((data / scale - xc / scale) ** 2).sum(axis=1)))

    def nearest(self, X: np.ndarray) -> np.ndarray:
        """Indices (N,) of the stored samples nearest to the rows of X (N, F): the same search, vectorised."""
        Xc = np.asarray(X, dtype=np.float64) - self.center
        out = np.empty(Xc.shape[0], dtype=np.intp)
        for a in range(0, Xc.shape[0], _QUERY_CHUNK):
            out[a : a + _QUERY_CHUNK] = self._nearest_chunk(Xc[a : a + _QUERY_CHUNK])
        return out

    def _nearest_chunk(self, Xc: np.ndarray) -> np.ndarray:
        n, bs = Xc.shape[0], self.block
        out = np.empty(n, dtype=np.intp)
        big = np.abs(Xc).max(axis=1)
        far = ~(big <= _FAR**0.5 / 8.0)
        for i in np.flatnonzero(far):
            out[i] = self._far_nearest(Xc[i])
        rows = np.flatnonzero(~far)
        if rows.size == 0:
            return out
        x = Xc[rows]
        xn = np.einsum("nf,nf->n", x, x)
        y = x @ self._bound_t
        y += self._bound_c
        # the upper bound: the nearest member of the block with the nearest centre
        first = self._blocks[np.argmin(y + self._r2, axis=1)] - x[:, None, :]
        u = np.sqrt(_sqdist(first).min(axis=1)) * (1.0 + _SLACK) + 1e-300
        y -= (2.0 * u)[:, None] * self._radii[None, :]
        qi, bi = np.nonzero(y <= (u * u - xn * (1.0 - _SLACK))[:, None])
        diff = self._blocks[bi]
        diff -= x[qi][:, None, :]
        dist = _sqdist(diff)  # (pairs, B)
        arg = dist.argmin(axis=1)
        best = dist[np.arange(arg.size), arg]
        starts = np.flatnonzero(np.r_[True, qi[1:] != qi[:-1]])  # every query keeps ≥ 1 block
        low = np.minimum.reduceat(best, starts)
        win = np.flatnonzero(best == low[np.repeat(np.arange(starts.size), np.diff(np.r_[starts, qi.size]))])
        # the first winning pair of each query: lowest block, then lowest member
        _, first_win = np.unique(qi[win], return_index=True)
        pick = win[first_win]
        found = self._slot_index[bi[pick] * bs + arg[pick]]
        lost = ~(low <= _FAR)
        for j in np.flatnonzero(lost):  # stored samples beyond ±1e150
            found[j] = self._far_nearest(x[j])
        out[rows] = found
        return out


def _sqdist(diff: np.ndarray) -> np.ndarray:
    """Squared norms (nb, B) of the differences diff (nb, B, F): the one formula both search paths use."""
    return lut_kernels.sqdist(diff)


class LutReproducer(Reproducer):
    """Nearest-neighbour torque through a causal Butterworth low-pass."""

    def __init__(
        self,
        index: NearestSample,
        torques: np.ndarray,
        sos: np.ndarray,
        zero_phase: bool = False,
        inv_scale: np.ndarray | None = None,
    ) -> None:
        self._index = index
        self._zero_phase = bool(zero_phase)
        self._inv = inv_scale  # None: features unscaled (the step's fast path)
        self._torques = torques
        self._sos = sos
        self._zi = sosfilt_zi(sos)  # (n_sections, 2), unit-step steady state
        self._ss = _filter_state_space(sos)
        n = self._ss.shape[0]
        self._v = np.empty((n, N_DOF))  # [u (1, 10); z (2S, 10)]
        self._w = np.empty((n, N_DOF))
        self._started = False
        self._hint = -1
        self._x = np.empty(2 * N_DOF)
        # the compiled step (plugins.lut_kernels.step_kernel): its state holds the filter's v and w
        self._state: np.ndarray | None = None
        if index._packed is not None:
            f, bs = 2 * N_DOF, index.block
            self._state = np.zeros(3 * f + bs + 2 * n * N_DOF)
            self._state[:f] = 1.0 if inv_scale is None else inv_scale
            self._state[f : 2 * f] = index.center
            o = 3 * f + bs
            self._v = self._state[o : o + n * N_DOF].reshape(n, N_DOF)
            self._w = self._state[o + n * N_DOF :].reshape(n, N_DOF)

    def predict(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        raw = self._lookup(q, qdot)
        zi = self._zi[:, :, None] * raw[0][None, None, :]
        out, _ = sosfilt(self._sos, raw, axis=0, zi=zi)
        return out

    def _lookup(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        q, qdot = check_kinematics(q, qdot)
        x = np.hstack([q, qdot])
        if self._inv is not None:
            x = x * self._inv
        return self._torques[self._index.nearest(x)]

    def predict_offline(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """τ̂ of a whole recorded trial as an off-line evaluation filters it (see the module docstring)."""
        if not self._zero_phase:
            return self.predict(q, qdot)
        raw = self._lookup(q, qdot)
        if raw.shape[0] < 2:
            return raw.copy()
        # sosfiltfilt pads by reflection; a trial shorter than the pad takes the longest pad it allows
        pad = min(3 * (2 * self._sos.shape[0] + 1), raw.shape[0] - 1)
        return sosfiltfilt(self._sos, raw, axis=0, padlen=pad)

    def step(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        # one compiled call for the usual float64 (10,) arrays once the filter runs; the rest below
        kernel = lut_kernels.step_kernel
        if (
            self._started
            and kernel is not None
            and self._state is not None
            and type(q) is np.ndarray
            and type(qdot) is np.ndarray
            and q.shape == _SHAPE
            and qdot.shape == _SHAPE
            and q.dtype is _F64
            and qdot.dtype is _F64
            and q.flags.c_contiguous
            and qdot.flags.c_contiguous
        ):
            packed = self._index._packed
            assert packed is not None
            y = np.empty(N_DOF)
            i = kernel(q, qdot, self._hint, _SLACK, _FAR, packed[0], packed[1], self._torques, self._ss, self._state, y)
            if i >= 0:
                self._hint = i
                return y
        return self._step(q, qdot)

    def _step(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """step without the compiled step kernel (the first step after reset, odd inputs, no numba)."""
        index = self._index
        xc = index._x
        # fast path for the usual float64 (10,) arrays; anything else goes through check_sample
        if type(q) is np.ndarray and type(qdot) is np.ndarray and q.shape == _SHAPE and qdot.shape == _SHAPE:
            np.subtract(q, index.center[:N_DOF], out=xc[:N_DOF])
            np.subtract(qdot, index.center[N_DOF:], out=xc[N_DOF:])
        else:
            q, qdot = check_sample(q, qdot)
            np.subtract(q, index.center[:N_DOF], out=xc[:N_DOF])
            np.subtract(qdot, index.center[N_DOF:], out=xc[N_DOF:])
        if self._inv is not None:  # scaled features: x·s⁻¹ − c, from (x − c·s)·s⁻¹
            xc[:N_DOF] = (q * self._inv[:N_DOF]) - index.center[:N_DOF]
            xc[N_DOF:] = (qdot * self._inv[N_DOF:]) - index.center[N_DOF:]
        i = index._nearest_centred(self._hint)
        if i < 0:
            check_sample(q, qdot)  # NaN or inf: raises the contract's one-line error
        self._hint = i
        v = self._v
        v[0] = self._torques[i]
        if not self._started:
            v[1:] = (self._zi.reshape(-1, 1) * v[0][None]).reshape(-1, N_DOF)
            self._started = True
        # the same sections as predict's sosfilt, as one state update (agrees to rounding):
        # w = [y, z'] and the next input goes where y was, so the buffers swap
        w = self._w
        np.dot(self._ss, v, out=w)
        y = w[0].copy()
        if self._state is not None:  # the compiled step reads v where it is in its state
            v[...] = w
        else:
            self._v, self._w = w, v
        return y

    def reset(self) -> None:
        self._started = False
        self._hint = -1


class Lut(Learner):
    """Look-up table over (q, q̇), its τ through a 3 Hz low-pass (causal on-line; zero-phase off-line by default)."""

    name = "lut"
    version = "1"
    # checked by the registry before construction (a model file's parameters too): no unbounded cost
    param_bounds: ClassVar[dict[str, Bound]] = {
        "cutoff_hz": Bound(0.0, 1000.0, low_open=True),
        "filter_order": Bound(1, 16, integer=True),
        "sample_rate_hz": Bound(0.0, 100_000.0, low_open=True, optional=True),
    }

    def __init__(
        self,
        cutoff_hz: float = 3.0,
        filter_order: int = 4,
        sample_rate_hz: float | None = None,
        filter: str = "zero_phase",
        scaling: str = "none",
    ) -> None:
        super().__init__(
            cutoff_hz=cutoff_hz,
            filter_order=filter_order,
            sample_rate_hz=sample_rate_hz,
            filter=filter,
            scaling=scaling,
        )
        for key, allowed in (("filter", FILTERS), ("scaling", SCALINGS)):
            if self.params[key] not in allowed:
                raise DemonstrationError(f"lut: {key}: expected one of {', '.join(allowed)}, got {self.params[key]!r}")
        self._scale: np.ndarray | None = None
        self._samples: np.ndarray | None = None
        self._torques: np.ndarray | None = None
        self._rate_hz: float | None = None
        self._index: NearestSample | None = None

    @property
    def is_fitted(self) -> bool:
        return self._index is not None

    @property
    def sample_rate_hz(self) -> float:
        self._require_fitted()
        assert self._rate_hz is not None
        return self._rate_hz

    def _sos(self) -> np.ndarray:
        cutoff, order = self.params["cutoff_hz"], self.params["filter_order"]
        rate = self.sample_rate_hz
        if not isinstance(order, int) or order < 1:
            raise DemonstrationError(f"lut: filter_order: expected a positive int, got {order!r}")
        if not 0.0 < cutoff < rate / 2.0:
            raise DemonstrationError(f"lut: cutoff_hz: expected 0 < cutoff < {rate / 2:g} (Nyquist), got {cutoff!r}")
        return butter(order, cutoff, btype="low", fs=rate, output="sos")

    def _set(self, samples: np.ndarray, torques: np.ndarray, rate_hz: float, scale: np.ndarray | None = None) -> None:
        self._samples = np.ascontiguousarray(samples, dtype=np.float64)
        self._torques = np.ascontiguousarray(torques, dtype=np.float64)
        self._rate_hz = float(rate_hz)
        if scale is None:
            scale = np.ones(2 * N_DOF)
            if self.params.get("scaling", "none") == "standard":
                sd = self._samples.std(axis=0)
                scale = np.where(sd > 1e-12, sd, 1.0)
        self._scale = np.asarray(scale, dtype=np.float64)
        self._index = NearestSample(self._samples / self._scale)
        self._sos()  # validate the filter parameters against the rate now

    def fit(self, demos: Sequence[Demonstration]) -> Lut:
        demos = check_demonstrations(demos)
        rate = self.params["sample_rate_hz"]
        if rate is None:
            rate = estimate_sample_rate(demos)
        elif not (isinstance(rate, int | float) and rate > 0):
            raise DemonstrationError(f"lut: sample_rate_hz: expected a positive number or None, got {rate!r}")
        samples = np.concatenate([np.hstack([d.q, d.qdot]) for d in demos])
        torques = np.concatenate([d.tau for d in demos])
        self._set(samples, torques, rate)
        return self

    def reproduce(self, frames: TaskFrames) -> LutReproducer:
        del frames  # the LUT does not use task frames
        self._require_fitted()
        assert self._index is not None and self._torques is not None
        lut_kernels.warm_up()  # compiles on first use: here, not in the first 100 Hz step
        assert self._scale is not None
        scaled = bool(np.any(self._scale != 1.0))
        return LutReproducer(
            self._index.searcher(),
            self._torques,
            self._sos(),
            zero_phase=self.params.get("filter", "zero_phase") == "zero_phase",
            inv_scale=1.0 / self._scale if scaled else None,
        )

    def get_state(self) -> dict[str, np.ndarray]:
        self._require_fitted()
        assert self._samples is not None and self._torques is not None and self._scale is not None
        state = {
            "samples": self._samples,
            "torques": self._torques,
            "sample_rate_hz": np.array([self.sample_rate_hz]),
        }
        if self.params.get("scaling", "none") != "none":
            state["feature_scale"] = self._scale
        return state

    def set_state(self, arrays: Mapping[str, np.ndarray]) -> None:
        samples = expect_shape(self.name, "samples", arrays, (None, 2 * N_DOF))
        torques = expect_shape(self.name, "torques", arrays, (samples.shape[0], N_DOF))
        rate = expect_shape(self.name, "sample_rate_hz", arrays, (1,))
        if samples.shape[0] < 1:
            raise ModelFileError(f"{self.name}: samples: expected at least one stored sample")
        if not rate[0] > 0:
            raise ModelFileError(f"{self.name}: sample_rate_hz: expected a positive rate, got {rate[0]}")
        scale = None
        if self.params.get("scaling", "none") != "none":
            scale = expect_shape(self.name, "feature_scale", arrays, (2 * N_DOF,))
            if not np.all(np.isfinite(scale) & (scale > 0)):
                raise ModelFileError(f"{self.name}: feature_scale: expected positive finite scales")
        try:
            self._set(samples, torques, float(rate[0]), scale if scale is not None else np.ones(2 * N_DOF))
        except DemonstrationError as exc:
            raise ModelFileError(f"{self.name}: {exc}") from exc
        # A loaded model is for on-line use: compile the search now, in the daemon's model-loader thread.
        # In reproduce() it ran at the first trial.start, on the event path, and held the control socket
        # (status, the script's marks) for the 5-14 s numba takes on a busy host.
        lut_kernels.warm_up()


@hookimpl
def rhhi_learners() -> list[type[Learner]]:
    return [Lut]
