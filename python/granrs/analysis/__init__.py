"""Analysis of coarse-grained floor responses: plateaus, fits, derivatives, the elastic reference.

Pure NumPy/SciPy/polars; independent of the engine. Lengths are in ``<d>``,
stresses in ``F0/l``. The ensemble comes as the tidy table of
:mod:`granrs.analysis.fits` (columns ``sample, load, x, w, sigma_zz``).

* :mod:`.plateau` — plateau width ``Δw`` (:func:`plateau_width`, :func:`all_plateaus`);
* :mod:`.fits` — ensemble arrays, Gaussian fit and convolution check, fluctuation
  exponent, decay lengths, ``Δw`` vs ``N_e``, the curvature relation;
* :mod:`.derivatives` — exact x-derivatives of the Gaussian floor stress from
  floor forces, and from a sampled profile;
* :mod:`.elastic` — the elastic layer on a rigid base.
"""

from .derivatives import gaussian_floor_stress, mean_floor_derivatives, profile_derivatives
from .elastic import elastic_response, kappa_2d, transfer_function
from .fits import (
    ConvolutionCheck,
    Ensemble,
    GaussianFit,
    PowerLawFit,
    convolution_check,
    curvature_check,
    decay_lengths,
    ensemble_from_table,
    fit_gaussian,
    fit_power_law,
    fluctuation_exponent,
    gaussian,
    nearest_index,
    plateau_curvature_ratio,
    plateau_table,
    plateau_vs_ensemble_size,
    relative_std,
)
from .plateau import Plateau, all_plateaus, plateau_width

__all__ = [
    "ConvolutionCheck",
    "Ensemble",
    "GaussianFit",
    "Plateau",
    "PowerLawFit",
    "all_plateaus",
    "convolution_check",
    "curvature_check",
    "decay_lengths",
    "elastic_response",
    "ensemble_from_table",
    "fit_gaussian",
    "fit_power_law",
    "fluctuation_exponent",
    "gaussian",
    "gaussian_floor_stress",
    "kappa_2d",
    "mean_floor_derivatives",
    "nearest_index",
    "plateau_curvature_ratio",
    "plateau_table",
    "plateau_vs_ensemble_size",
    "plateau_width",
    "profile_derivatives",
    "relative_std",
    "transfer_function",
]
