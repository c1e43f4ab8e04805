"""Error bars for an ensemble of loads on deposited samples: the cluster bootstrap
and the variance components.

The loads of one sample share its packing, so they are not independent draws: a
sample that happens to be dense or tall shifts every one of its responses. Treating
the ``N = S × L`` loads as independent makes the error bars too small by the factor
``√(1 + (L − 1) ρ)`` (``ρ``: the correlation between two loads of one sample, the
*design effect*). The error bars here resample whole samples.

**The resampling.** One replicate draws ``S`` samples with replacement (a sample
drawn twice enters twice); then, for each drawn sample, its loads:

* ``loads="keep"`` (the default): all of them, as they are: the *cluster
  bootstrap* (Davison & Hinkley 1997, §3.8, "strategy 1"; Field & Welsh 2007;
  Ren et al. 2010, who recommend resampling the top level with replacement and
  the lower ones without). For a mean, its variance is ``(S − 1)/S`` of the
  unbiased estimate, whatever the split between samples and loads;
* ``loads="resample"``: ``L`` of them drawn with replacement (the two-stage
  bootstrap). For a mean it adds ``(L − 1)/L · σ_w²/N`` to the variance above,
  which counts the within-sample spread twice (the sample means already carry
  it): it is conservative by up to ``√2`` where loads dominate. Kept for
  comparison; the calibration (``python -m granrs bench calibration``,
  ``docs/accuracy.md``) measures both.

**The stated errors.** ``stderr`` is the spread of the replicates — half the width
of their central 68.3 %, which is the standard deviation for a normal spread but
ignores the rare replicate whose fit runs away — times ``√(S/(S − 1))``, which
makes it unbiased for a mean (the ``ddof = 1`` of the samples). The 95 % interval is Hesterberg's *expanded percentile interval*
(Hesterberg 2015, "What teachers should know about the bootstrap"): the
percentiles of the replicates at ``Φ(∓√(S/(S−1)) t_{S−1, 0.975})`` instead of
2.5 % and 97.5 %, which corrects the percentile interval's narrowness with few
samples (with ``S = 10``: the 0.86 % and 99.14 % points) while keeping its
asymmetry. It needs enough replicates to resolve those tails (default 2,000).

**The variance components** (`variance_components`, one-way random effects,
method of moments) split the spread of a per-load quantity ``y_sl`` into
``σ_b`` (between samples: the spread of the samples' own means beyond what their
loads' spread explains) and ``σ_w`` (between loads within a sample). The error of
an ensemble mean is then ``√(σ_b²/S + σ_w²/N)``. For a quantity that is not a
mean of per-load values (a width fitted to the mean profile, a minimum),
`bootstrap_components` gets the same two numbers from the resampling itself: the
variance when only loads are resampled within fixed samples measures ``σ_w²``,
the variance of the cluster bootstrap ``σ_b²/S + σ_w²/N``.

The same ``seed`` gives the same replicates, hence the same errors, bit for bit.

Examples
--------
>>> rng = np.random.default_rng(0)
>>> groups = np.repeat(np.arange(40), 5)                 # 40 samples x 5 loads
>>> y = rng.normal(0, 2.0, 40)[groups] + rng.normal(0, 1.0, 200)
>>> vc = variance_components(y, groups)
>>> bool(1.5 < vc.between < 2.6 and 0.85 < vc.within < 1.15)
True
>>> est = hierarchical_bootstrap(groups, lambda i: y[i].mean(), n_boot=500)["value"]
>>> bool(abs(est.stderr / vc.stderr - 1) < 0.15)
True
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from scipy import special

__all__ = [
    "Estimate",
    "VarianceComponents",
    "variance_components",
    "resample_indices",
    "hierarchical_bootstrap",
    "bootstrap_components",
    "expanded_levels",
]

LOADS = ("keep", "resample")
#: Φ(−1): the lower end of the central 68.27 % of a normal distribution.
_ONE_SIGMA_LO = 0.15865525393145707


@dataclass(frozen=True)
class VarianceComponents:
    """The spread of per-load values split into between samples and within them.

    ``between`` (``σ_b``) and ``within`` (``σ_w``) are standard deviations in the
    quantity's units; ``n_samples`` (``S``), ``n_loads`` (``N``, all loads). An
    ensemble mean's standard error is `stderr` ``= √(σ_b²/S + σ_w²/N)``;
    `naive_stderr` is what treating the ``N`` loads as independent would state.
    """

    between: float
    within: float
    n_samples: int
    n_loads: int

    @property
    def stderr(self) -> float:
        return math.sqrt(self.between**2 / self.n_samples + self.within**2 / self.n_loads)

    @property
    def naive_stderr(self) -> float:
        return math.sqrt((self.between**2 + self.within**2) / self.n_loads)

    @property
    def intraclass_correlation(self) -> float:
        """``σ_b² / (σ_b² + σ_w²)``: the correlation of two loads of one sample."""
        tot = self.between**2 + self.within**2
        return self.between**2 / tot if tot > 0 else float("nan")

    def to_dict(self) -> dict:
        return {"between_samples_sd": self.between, "within_sample_sd": self.within,
                "intraclass_correlation": self.intraclass_correlation,
                "stderr_from_components": self.stderr, "stderr_if_loads_independent": self.naive_stderr}


@dataclass(frozen=True)
class Estimate:
    """A quantity of the ensemble with its hierarchical error.

    ``value``: the quantity on the whole ensemble; ``stderr``: the bootstrap standard
    error (over samples, see the module doc); ``ci95``: the expanded percentile 95 %
    interval; ``n_boot``: the replicates on which the quantity was defined (a fit that
    fails, a plateau that does not exist, is left out); ``components``: the variance
    components where they were computed.
    """

    value: float
    stderr: float
    ci95: tuple[float, float]
    n_boot: int
    components: VarianceComponents | None = None

    def to_dict(self) -> dict:
        d = {"value": self.value, "stderr": self.stderr, "ci95": list(self.ci95), "n_boot": self.n_boot}
        if self.components is not None:
            d["components"] = self.components.to_dict()
        return d


def _groups(groups) -> tuple[np.ndarray, list[np.ndarray]]:
    g = np.asarray(groups)
    if g.ndim != 1 or g.size == 0:
        raise ValueError(f"groups must be a non-empty 1-D array of sample labels, got shape {g.shape}")
    labels = np.unique(g)
    return labels, [np.flatnonzero(g == lab) for lab in labels]


def variance_components(values, groups) -> VarianceComponents:
    """One-way random-effects ANOVA (method of moments) of per-load ``values``
    grouped by sample label ``groups`` (unequal group sizes allowed).

    ``σ_w² = MSW``, ``σ_b² = max(0, (MSB − MSW)/n₀)`` with
    ``n₀ = (N − Σ n_s²/N)/(S − 1)`` (``= L`` for equal groups). Needs at least two
    samples and one sample with two loads.
    """
    y = np.asarray(values, dtype=float)
    labels, members = _groups(groups)
    if y.shape != np.shape(groups):
        raise ValueError(f"values {y.shape} and groups {np.shape(groups)} must have one shape")
    if not np.all(np.isfinite(y)):
        raise ValueError("values must be finite")
    S, N = len(members), y.size
    n = np.array([m.size for m in members], dtype=float)
    if S < 2 or N - S < 1:
        raise ValueError(f"need >= 2 samples and a sample with >= 2 loads, got {S} samples of {N} loads")
    means = np.array([y[m].mean() for m in members])
    grand = y.mean()
    msb = float(np.sum(n * (means - grand) ** 2) / (S - 1))
    msw = float(sum(np.sum((y[m] - y[m].mean()) ** 2) for m in members) / (N - S))
    n0 = (N - np.sum(n**2) / N) / (S - 1)
    return VarianceComponents(between=math.sqrt(max(0.0, (msb - msw) / n0)), within=math.sqrt(msw),
                              n_samples=S, n_loads=N)


def resample_indices(groups, n_boot: int, seed: int = 0, loads: str = "keep") -> list[np.ndarray]:
    """``n_boot`` replicates, each the indices of the loads it holds (see the module
    doc). ``loads``: ``"keep"`` (every load of a drawn sample), ``"resample"`` (as many
    drawn with replacement) or ``"only"`` (samples fixed, each sample's loads drawn
    with replacement: the within-sample part alone). Replicates of ``"keep"`` and
    ``"resample"`` list the samples in the order drawn."""
    if loads not in (*LOADS, "only"):
        raise ValueError(f"loads = {loads!r}: expected 'keep', 'resample' or 'only'")
    if int(n_boot) != n_boot or n_boot < 2:
        raise ValueError(f"n_boot = {n_boot!r}: must be an integer >= 2")
    _, members = _groups(groups)
    rng = np.random.default_rng(seed)
    S = len(members)
    out = []
    for _ in range(int(n_boot)):
        drawn = np.arange(S) if loads == "only" else rng.integers(0, S, S)
        if loads == "keep":
            out.append(np.concatenate([members[s] for s in drawn]))
        else:
            out.append(np.concatenate([members[s][rng.integers(0, members[s].size, members[s].size)]
                                       for s in drawn]))
    return out


def expanded_levels(n_samples: int, level: float = 0.95) -> tuple[float, float]:
    """The percentiles (in [0, 1]) of Hesterberg's expanded percentile interval for
    ``n_samples`` independent units: ``Φ(∓√(S/(S−1)) t_{S−1, (1+level)/2})``."""
    if n_samples < 2:
        raise ValueError(f"n_samples = {n_samples}: need >= 2 for an interval")
    z = math.sqrt(n_samples / (n_samples - 1)) * special.stdtrit(n_samples - 1, 0.5 + level / 2)
    return float(special.ndtr(-z)), float(special.ndtr(z))


def _as_dict(value) -> dict[str, float]:
    if isinstance(value, Mapping):
        return {str(k): float(v) for k, v in value.items()}
    return {"value": float(value)}


#: Replicates per call of a statistic's ``batch``.
_BATCH = 100


def _replicates(statistic, idx_list, keys, progress=None) -> dict[str, np.ndarray]:
    """The named quantities of ``statistic`` on each replicate; NaN where it is not
    defined (NaN, or a ``ValueError``: a fit that fails, too few points)."""
    out = {k: np.full(len(idx_list), np.nan) for k in keys}
    batch = getattr(statistic, "batch", None)
    if batch is not None:
        # a statistic that computes many replicates at once (`FindingsStatistic`), in
        # fixed chunks: the progress bar still moves, and the memory stays bounded
        for b in range(0, len(idx_list), _BATCH):
            part = batch(idx_list[b : b + _BATCH])
            for k in keys:
                if k in part:
                    out[k][b : b + _BATCH] = part[k]
            if progress is not None:
                for _ in range(len(idx_list[b : b + _BATCH])):
                    progress()
        return out
    for b, idx in enumerate(idx_list):
        try:
            r = _as_dict(statistic(idx))
        except ValueError:
            r = {}
        for k in keys:
            out[k][b] = r.get(k, np.nan)
        if progress is not None:
            progress()
    return out


def hierarchical_bootstrap(
    groups,
    statistic: Callable[[np.ndarray], float | Mapping[str, float]],
    n_boot: int = 2000,
    seed: int = 0,
    loads: str = "keep",
    level: float = 0.95,
    progress=None,
) -> dict[str, Estimate]:
    """The hierarchical bootstrap of ``statistic`` over loads grouped by sample.

    ``groups``: the sample label of each load (``N`` entries); ``statistic(idx)``:
    the quantity (a float, or a dict of named floats) of the loads ``idx`` (an index
    array into the ``N`` loads, repeats allowed); ``statistic(arange(N))`` is the
    value. A replicate on which a quantity is NaN or raises ``ValueError`` does not
    count for it. Returns one `Estimate` per name (``"value"`` for a float).
    ``progress``: an optional callable called once per replicate (a progress bar's
    ``update``).
    """
    labels, _ = _groups(groups)
    if len(labels) < 2:
        raise ValueError(f"need >= 2 samples for a hierarchical error, got {len(labels)}")
    if loads not in LOADS:
        raise ValueError(f"loads = {loads!r}: expected one of {', '.join(map(repr, LOADS))}")
    n = np.asarray(groups).size
    value = _as_dict(statistic(np.arange(n)))
    reps = _replicates(statistic, resample_indices(groups, n_boot, seed, loads), list(value), progress)
    S = len(labels)
    lo, hi = expanded_levels(S, level)
    out = {}
    for k, v in value.items():
        r = reps[k][np.isfinite(reps[k])]
        if r.size < 2 or not math.isfinite(v):
            out[k] = Estimate(v, float("nan"), (float("nan"), float("nan")), int(r.size))
            continue
        # half the central 68.3 % of the replicates: the standard deviation for a normal
        # spread, but blind to the rare replicate whose fit runs away (a Gaussian whose
        # width diverges on a flat resampled profile)
        q16, q84 = np.quantile(r, [_ONE_SIGMA_LO, 1.0 - _ONE_SIGMA_LO])
        se = float((q84 - q16) / 2 * math.sqrt(S / (S - 1)))
        q = np.quantile(r, [lo, hi])
        out[k] = Estimate(v, se, (float(q[0]), float(q[1])), int(r.size))
    return out


def bootstrap_components(groups, statistic, n_boot: int = 1000, seed: int = 0) -> dict[str, VarianceComponents]:
    """Variance components of any ``statistic`` of the ensemble (as in
    `hierarchical_bootstrap`) from two resamplings: loads alone within the fixed
    samples (variance ``≈ (1 − S/N) σ_w²/N`` for a mean of ``N`` loads on ``S``
    samples) and whole samples (``≈ (1 − 1/S)(σ_b²/S + σ_w²/N)``). Components are
    per load, in the quantity's units, so that ``√(σ_b²/S + σ_w²/N)`` is the
    quantity's standard error; a negative estimate of ``σ_b²`` is reported as 0."""
    labels, members = _groups(groups)
    S, N = len(labels), int(np.asarray(groups).size)
    if S < 2 or N <= S:
        raise ValueError(f"need >= 2 samples and a sample with >= 2 loads, got {S} samples of {N} loads")
    # the mean of a replicate of "only": within each sample, L draws; its variance is
    # sum_s (n_s - 1)/n_s * sigma_w^2 * n_s / N^2 = (N - S)/N^2 sigma_w^2 for a mean
    keys = list(_as_dict(statistic(np.arange(N))))
    within = _replicates(statistic, resample_indices(groups, n_boot, seed, "only"), keys)
    whole = _replicates(statistic, resample_indices(groups, n_boot, seed + 1, "keep"), keys)
    out = {}
    for k in within:
        vw = np.nanvar(within[k], ddof=1)
        vc = np.nanvar(whole[k], ddof=1) * S / (S - 1)
        sw2 = vw * N**2 / (N - S)
        sb2 = max(0.0, S * (vc - sw2 / N))
        out[k] = VarianceComponents(between=math.sqrt(sb2), within=math.sqrt(sw2), n_samples=S, n_loads=N)
    return out

