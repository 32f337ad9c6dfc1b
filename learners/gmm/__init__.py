"""Gaussian mixture numerics: EM (plain and task-parameterised), BIC, product of Gaussians, GMR.

Shapes: N samples, F features, K components, P task frames.

The EM works on quadratic forms as matrix products. With the second moments
``O_i = upper(x_i x_iᵀ)`` computed once per fit, the E-step's Mahalanobis
terms for every component are one (N, F(F+1)/2) × (F(F+1)/2, K) product and the
M-step's scatter matrices another, so an iteration costs a few BLAS calls and
no Python loop over samples or frames.

Task-parameterised data (Calinon 2016) with identity frames ``A = I`` is
stored as one array ``data (N, F)`` plus per-segment offsets ``(S, P, F)``:
frame p of sample i is ``data_i - offsets[seg(i), p]``. A component's product
over frames of Gaussians in the frame coordinates is then one Gaussian in
``data`` (precision ``Σ_p Λ_kp``), so the joint E-step costs what a plain GMM's
does, whatever P; the M-step's frame covariances follow from the plain
scatter plus per-segment corrections.

The package's modules, each one job: `gaussians` (densities, products, errors), `data` (the
task-parameterised data layout), `em` (the EM core), `models` (GMM, TPGMM), `selection` (fitting a
TP-GMM and choosing K by BIC), `gmr` (regression).
"""

from learners.gmm.data import ShiftedData
from learners.gmm.gaussians import GMMError, gaussian_log_pdf, product_of_gaussians
from learners.gmm.gmr import GMR
from learners.gmm.models import GMM, TPGMM
from learners.gmm.selection import fit_tpgmm, select_tpgmm, subsample, tpgmm_bic, tpgmm_free_parameters

__all__ = [
    "GMM",
    "GMMError",
    "GMR",
    "TPGMM",
    "ShiftedData",
    "fit_tpgmm",
    "gaussian_log_pdf",
    "product_of_gaussians",
    "select_tpgmm",
    "subsample",
    "tpgmm_bic",
    "tpgmm_free_parameters",
]
