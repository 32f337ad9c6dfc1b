"""The built-in TP-GMM learner: frames at the task points, one joint EM, BIC over K, GMR to τ.

Parameters (constructor keywords, all JSON values):
    n_components: int or None — None chooses K by BIC (default);
    k_range: [k_min, k_max] inclusive, the start range of the BIC search (default [1, 12]);
    k_patience: the search continues past k_max until the BIC has not improved on
        its minimum for this many consecutive K (default 3; null: the start range only);
    k_cap: the largest K the search may reach (default 30); a model whose K is the
        cap (``k_at_cap``) or whose minimum was not bracketed is flagged in
        ``search_info``, in `rhhi train`'s output and in the evaluation's fits.csv;
    warm_start: start each K from the K−1 fit with its widest component split
        in two (default true: about 2.7× fewer EM iterations on the cohort's data);
    reg_covar: added to every covariance diagonal (default 1e-6);
    tol: EM convergence on the mean log-likelihood per sample (default 1e-4);
    max_iter: EM iterations per K (default 300);
    init: "time" (default: K equal phase bins of each demonstration, as Calinon's
        reference implementation) or "kmeans++";
    search_step: the BIC search runs on every `search_step`-th sample of each
        demonstration (default 1: all samples, the paper's BIC), then the chosen
        K is refit on all samples from the search's solution. A step > 1 is a
        different criterion, not only a faster one: the likelihood shrinks by the
        step, the penalty by log(step), so it selects a smaller K (on the cohort,
        K = 10 with step 8 where all samples give K ≥ 15; bench/learners.py);
    refit_max_iter: EM iterations of that refit at most (default 10);
    random_state: int seed (default 0, so fits are reproducible).

The BIC is −2 log L + n_free · log N with N the number of samples and
n_free = (K−1) + K·P·(F + F(F+1)/2), F = 30, P task frames
(learners.gmm.tpgmm_free_parameters).

Progress: set the attribute ``progress`` (not a parameter) to a callable
``progress(k, bic)``; `fit` calls it after each K of the BIC search (the CLI's
progress bar uses it).

State (model file arrays): priors (K,), means (K, P, 30), covariances
(K, P, 30, 30), all in the frame coordinates γ − b^(p), γ = [q, q̇, τ].
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import ClassVar

import numpy as np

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
from learners.gmm import GMR, TPGMM, GMMError, ShiftedData, select_tpgmm
from learners.hookspecs import hookimpl
from learners.params import Bound

N_FEATURES = 3 * N_DOF
IN_IDX = tuple(range(2 * N_DOF))
OUT_IDX = tuple(range(2 * N_DOF, 3 * N_DOF))


def frame_offsets(q_tp: np.ndarray, qdot_tp: np.ndarray) -> np.ndarray:
    """b^(p) = [q_tp, q̇_tp, 0] (P, 30) for task-point kinematics q_tp, qdot_tp (P, 10)."""
    return np.concatenate([q_tp, qdot_tp, np.zeros_like(q_tp)], axis=1)


def demonstrations_as_frames(demos: Sequence[Demonstration]) -> ShiftedData:
    """The demonstrations as frame data: γ (N, 30) stacked, offsets (n_demos, P, 30)."""
    data = np.concatenate([np.hstack([d.q, d.qdot, d.tau]) for d in demos])
    offsets = np.stack([frame_offsets(d.q[d.task_points], d.qdot[d.task_points]) for d in demos])
    lengths = np.array([d.n_samples for d in demos])
    return ShiftedData(data, offsets, lengths)


_SHAPE = (N_DOF,)


class TpGmmReproducer(Reproducer):
    """The GMM conditioned on one variation's frames, with its precomputed GMR (q, q̇) → τ."""

    def __init__(self, gmr: GMR) -> None:
        self._gmr = gmr

    def predict(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        q, qdot = check_kinematics(q, qdot)
        return self._gmr.predict(np.hstack([q, qdot]))

    def step(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        gmr = self._gmr
        x = gmr._x  # the regressor's own input buffer: no copy in between
        # fast path for the usual float64 (10,) arrays; anything else goes through check_sample
        if type(q) is np.ndarray and type(qdot) is np.ndarray and q.shape == _SHAPE and qdot.shape == _SHAPE:
            x[:N_DOF] = q
            x[N_DOF:] = qdot
        else:
            q, qdot = check_sample(q, qdot)
            x[:N_DOF] = q
            x[N_DOF:] = qdot
        tau = gmr._predict_loaded()
        if not math.isfinite(tau[0]):
            check_sample(q, qdot)  # NaN or inf in: raises the contract's one-line error
        return tau

    def reset(self) -> None:
        """GMR keeps no on-line state."""


class TpGmm(Learner):
    """Task-parameterised GMM in joint space (A = I, b = [q_tp, q̇_tp, 0]) with GMR to τ."""

    name = "tpgmm"
    version = "1"
    # checked by the registry before construction (a model file's parameters too): no unbounded cost
    param_bounds: ClassVar[dict[str, Bound]] = {
        "n_components": Bound(1, 64, integer=True, optional=True),
        "k_range": Bound(1, 64, integer=True, length=2),
        "reg_covar": Bound(0.0, 1e3, low_open=True),
        "tol": Bound(0.0, 1e3, low_open=True),
        "max_iter": Bound(1, 100_000, integer=True),
        "init": Bound(choices=("time", "kmeans++")),
        "search_step": Bound(1, 10_000, integer=True),
        "refit_max_iter": Bound(1, 100_000, integer=True),
        "random_state": Bound(0, 2**32 - 1, integer=True),
    }

    def __init__(
        self,
        n_components: int | None = None,
        k_range: Sequence[int] = (1, 12),
        k_patience: int | None = 3,
        k_cap: int = 30,
        warm_start: bool = True,
        reg_covar: float = 1e-6,
        tol: float = 1e-4,
        max_iter: int = 300,
        init: str = "time",
        search_step: int = 1,
        refit_max_iter: int = 10,
        random_state: int = 0,
    ) -> None:
        super().__init__(
            n_components=n_components,
            k_range=list(k_range),
            k_patience=k_patience,
            k_cap=k_cap,
            warm_start=warm_start,
            reg_covar=reg_covar,
            tol=tol,
            max_iter=max_iter,
            init=init,
            search_step=search_step,
            refit_max_iter=refit_max_iter,
            random_state=random_state,
        )
        self._model: TPGMM | None = None
        self._bics: dict[int, float] | None = None
        self._search: dict[str, object] | None = None

    progress: Callable[[int, float], None] | None = None

    @property
    def is_fitted(self) -> bool:
        return self._model is not None

    @property
    def model(self) -> TPGMM:
        """The fitted TP-GMM."""
        self._require_fitted()
        assert self._model is not None
        return self._model

    @property
    def bic_scores(self) -> dict[int, float]:
        """BIC per K of the last fit's search (empty when n_components was given)."""
        return dict(self._bics or {})

    @property
    def search_info(self) -> dict[str, object]:
        """The last fit's model selection: k, bic_curve, bracketed, k_at_cap, k_cap, k_patience, search_step.

        Empty for a model loaded from a file or fitted with a fixed n_components (then k only)."""
        return dict(self._search or {})

    def _search_limits(self) -> tuple[int | None, int]:
        p = self.params
        pat, cap = p.get("k_patience", 3), p.get("k_cap", 30)
        if pat is not None and (not isinstance(pat, int) or isinstance(pat, bool) or pat < 1):
            raise DemonstrationError(f"tpgmm: k_patience: expected a positive int or null, got {pat!r}")
        if not isinstance(cap, int) or isinstance(cap, bool) or cap < max(self.params["k_range"][-1:] or [1]):
            raise DemonstrationError(f"tpgmm: k_cap: expected an int >= k_range's k_max, got {cap!r}")
        return pat, cap

    def _k_values(self) -> list[int]:
        n = self.params["n_components"]
        if n is not None:
            if not isinstance(n, int) or isinstance(n, bool) or n < 1:
                raise DemonstrationError(f"tpgmm: n_components: expected a positive int or None, got {n!r}")
            return [n]
        kr = self.params["k_range"]
        if len(kr) != 2 or not all(isinstance(k, int) for k in kr) or not 1 <= kr[0] <= kr[1]:
            raise DemonstrationError(f"tpgmm: k_range: expected [k_min, k_max] with 1 <= k_min <= k_max, got {kr!r}")
        return list(range(kr[0], kr[1] + 1))

    def _search_step(self) -> int:
        step = self.params["search_step"]
        if not isinstance(step, int) or isinstance(step, bool) or step < 1:
            raise DemonstrationError(f"tpgmm: search_step: expected a positive int, got {step!r}")
        # a fixed K needs no search; a subset too small for the largest K is no search either
        if self.params["n_components"] is not None:
            return 1
        return step

    def _refit_max_iter(self) -> int:
        n = self.params.get("refit_max_iter", 10)
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise DemonstrationError(f"tpgmm: refit_max_iter: expected a positive int, got {n!r}")
        return n

    def fit(self, demos: Sequence[Demonstration]) -> TpGmm:
        demos = check_demonstrations(demos)
        data = demonstrations_as_frames(demos)
        p = self.params
        k_values = self._k_values()
        patience, cap = self._search_limits() if p["n_components"] is None else (None, k_values[-1])
        try:
            model, bics = select_tpgmm(
                data,
                k_values,
                tol=p["tol"],
                max_iter=p["max_iter"],
                reg_covar=p["reg_covar"],
                init=p["init"],
                random_state=p["random_state"],
                progress=self.progress,
                search_step=self._search_step(),
                refit_max_iter=self._refit_max_iter(),
                warm_start=bool(p.get("warm_start", True)),
                patience=patience,
                k_cap=cap,
            )
        except GMMError as exc:
            raise DemonstrationError(f"tpgmm: fit: {exc}") from exc
        self._model = model
        self._bics = bics if p["n_components"] is None else {}
        info = model.fit_info
        self._search = {"k": model.n_components}
        if p["n_components"] is None:
            keys = ("bic_curve", "bracketed", "k_at_cap", "k_cap", "k_patience", "search_step")
            self._search.update({key: info[key] for key in keys if key in info})
        return self

    def reproduce(self, frames: TaskFrames) -> TpGmmReproducer:
        model = self.model
        if frames.n_frames != model.n_frames:
            raise DemonstrationError(
                f"tpgmm: reproduce: expected {model.n_frames} task frames (as trained), got {frames.n_frames}"
            )
        gmm = model.condition(frame_offsets(frames.q, frames.qdot))
        return TpGmmReproducer(gmm.gmr(IN_IDX, OUT_IDX))

    def get_state(self) -> dict[str, np.ndarray]:
        model = self.model
        return {"priors": model.priors, "means": model.means, "covariances": model.covariances}

    def set_state(self, arrays: Mapping[str, np.ndarray]) -> None:
        priors = expect_shape(self.name, "priors", arrays, (None,))
        k = priors.shape[0]
        means = expect_shape(self.name, "means", arrays, (k, None, N_FEATURES))
        p = means.shape[1]
        covs = expect_shape(self.name, "covariances", arrays, (k, p, N_FEATURES, N_FEATURES))
        if k < 1 or p < 1:
            raise ModelFileError(f"{self.name}: priors/means: expected at least one component and frame")
        if np.any(priors < 0) or not np.isclose(priors.sum(), 1.0, atol=1e-6):
            raise ModelFileError(f"{self.name}: priors: expected non-negative weights summing to 1")
        if not np.allclose(covs, np.swapaxes(covs, -1, -2), atol=1e-9):
            raise ModelFileError(f"{self.name}: covariances: expected symmetric matrices")
        try:
            np.linalg.cholesky(covs)
        except np.linalg.LinAlgError as exc:
            raise ModelFileError(f"{self.name}: covariances: expected positive definite matrices") from exc
        self._model = TPGMM(priors.astype(np.float64), means.astype(np.float64), covs.astype(np.float64))
        self._bics = {}
        self._search = {}


@hookimpl
def rhhi_learners() -> list[type[Learner]]:
    return [TpGmm]
