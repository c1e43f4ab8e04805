"""Analysis of coarse-grained floor responses: plateaus, fits, derivatives, the elastic reference.

Pure NumPy/SciPy/polars; independent of the engine. Lengths are in ``<d>``,
stresses in ``F0/l``. The ensemble comes as the tidy table of
:mod:`granrs.analysis.fits` (columns ``sample, load, x, w, sigma_zz``).

* :mod:`.plateau` — plateau width ``Δw`` (:func:`plateau_width`, :func:`all_plateaus`);
* :mod:`.fits` — ensemble arrays, Gaussian fit and convolution check, fluctuation
  exponent, decay lengths, ``Δw`` vs ``N_e``, the curvature relation;
* :mod:`.derivatives` — exact x-derivatives of the Gaussian floor stress from
  floor forces, and from a sampled profile;
* :mod:`.elastic` — the elastic layer on a rigid base;
* :mod:`.resampling` — error bars that resample whole samples (the cluster
  bootstrap) and the variance components between and within samples;
* :mod:`.findings` — the job's findings (W, exponents, plateaus, tail) of an
  ensemble, each with its hierarchical error.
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
    fit_gaussians,
    fit_power_law,
    fluctuation_exponent,
    gaussian,
    nearest_index,
    plateau_curvature_ratio,
    plateau_table,
    plateau_vs_ensemble_size,
    relative_std,
)
from .findings import FindingsSpec, findings
from .moments import FIGURE_N_E, EnsembleMoments
from .plateau import Plateau, all_plateaus, plateau_width
from .resampling import (
    Estimate,
    VarianceComponents,
    bootstrap_components,
    hierarchical_bootstrap,
    variance_components,
)

__all__ = [
    "ConvolutionCheck",
    "Ensemble",
    "EnsembleMoments",
    "FIGURE_N_E",
    "Estimate",
    "FindingsSpec",
    "GaussianFit",
    "Plateau",
    "PowerLawFit",
    "VarianceComponents",
    "all_plateaus",
    "bootstrap_components",
    "convolution_check",
    "curvature_check",
    "decay_lengths",
    "elastic_response",
    "ensemble_from_table",
    "fit_gaussian",
    "fit_gaussians",
    "findings",
    "fit_power_law",
    "fluctuation_exponent",
    "gaussian",
    "gaussian_floor_stress",
    "hierarchical_bootstrap",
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
    "variance_components",
]
