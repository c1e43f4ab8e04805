"""The elastic reference (`granrs.analysis.elastic_response`) against results derived
here independently of its formulas.

1. Each Fourier mode of the layer solved from the field equations: an Airy stress
   function, the boundary conditions of a loaded top and a frictionless or bonded
   rigid base written out, a 4×4 linear system solved numerically. Its base stress
   must be the module's transfer function T(t).
2. Limits: the half-plane (Flamant) solution, whose stress at depth z has the
   Fourier transform F (1 + kz) e^{−kz} (checked by quadrature of Flamant's formula);
   at wavelengths short against the depth a frictionless rigid base is a mirror plane
   and doubles it. A layer much deeper than its period carries the load uniformly;
   a layer much thinner than its period has the profile of an infinite layer, whose
   peak is (F/πh) ∫ T.
3. The statement that a bonded base gives a negative dip only for small Poisson
   ratios, at the paper-scale pile's geometry.
"""

import numpy as np
import pytest
from scipy import integrate

from granrs.analysis import elastic_response, transfer_function


def airy_transfer(t, base, nu=0.3):
    """T(t) for one mode cos(kx) of a layer of thickness h, t = kh, from scratch.

    Units k = 1, depth z from the loaded top (z = 0) to the base (z = t). Airy
    function φ = cos(x) f(z), biharmonic: f'''' − 2f'' + f = 0, so f is a combination
    of e^{z−t}, z e^{z−t}, e^{−z}, z e^{−z} (scaled so that none overflows: the system
    stays well conditioned for any t). Stresses (tension positive): σ_zz = −f cos x,
    σ_xz = f' sin x, σ_xx = f'' cos x. Plane stress, displacements
    u = sin x (f'' + ν f)/E, w = cos x (f''' − (2+ν) f')/E (from ε_xx, ε_zz and
    ε_xz = (1+ν) σ_xz / E). Top: σ_zz = −cos x (a unit pressure mode), σ_xz = 0.
    Base: w = 0 and σ_xz = 0 (frictionless) or u = 0 (bonded).
    T = compressive base stress / applied pressure = f(t) / f(0)."""

    def derivs(z):
        a, b = np.exp(z - t), np.exp(-z)
        # row n: the n-th derivatives of the four basis functions
        return np.array([[a, (z + n) * a, (-1) ** n * b, (-1) ** n * (z - n) * b] for n in range(4)])

    top, bot = derivs(0.0), derivs(t)
    rows = [top[0], top[1]]
    if base == "frictionless":
        rows += [bot[1], bot[3]]             # σ_xz = 0, w = 0 (with f' = 0: f''' = 0)
    else:
        rows += [bot[2] + nu * bot[0], bot[3] - (2 + nu) * bot[1]]  # u = 0, w = 0
    coef = np.linalg.solve(np.array(rows), np.array([1.0, 0.0, 0.0, 0.0]))
    return float(bot[0] @ coef)


@pytest.mark.parametrize("base, nu", [("frictionless", 0.3), ("bonded", 0.0), ("bonded", 0.2),
                                      ("bonded", 0.3), ("bonded", 0.45), ("bonded", -0.5)])
def test_transfer_function_solves_the_layer_problem(base, nu):
    t = np.concatenate([np.geomspace(1e-3, 1.0, 12), np.linspace(1.2, 40.0, 40)])
    ref = np.array([airy_transfer(x, base, nu) for x in t])
    got = transfer_function(t, base=base, nu=nu)
    np.testing.assert_allclose(got, ref, rtol=1e-12)


def test_flamant_transform_and_the_mirror_of_a_frictionless_base():
    # Flamant: a point force F on a half-plane gives σ_zz = 2 F z³ / (π (x² + z²)²) at
    # depth z. Its Fourier transform, by quadrature, is F (1 + kz) e^{−kz}.
    z = 1.0
    for kz in (0.3, 1.0, 2.5):
        val, _ = integrate.quad(lambda x: 2 * z**3 / (np.pi * (x * x + z * z) ** 2), 0, np.inf,
                                weight="cos", wvar=kz / z)
        assert 2 * val == pytest.approx((1 + kz) * np.exp(-kz), rel=1e-9)
    # Short wavelengths against the depth do not see the top and bottom together: a
    # frictionless rigid base is a plane of mirror symmetry (the layer of thickness 2h
    # loaded from both sides), so the base sees twice the Flamant stress. The
    # correction is about −4t e^{−2t} relative (expanding T in e^{−2t}).
    t = np.array([5.0, 8.0, 12.0, 20.0, 30.0])
    ratio = transfer_function(t) / (2 * (1 + t) * np.exp(-t))
    assert np.all(np.abs(ratio - 1) < 4 * t * np.exp(-2 * t) + 1e-15), ratio
    # A bonded base is no mirror: it carries more than the free half-plane, less than twice.
    tb = transfer_function(t, base="bonded", nu=0.3) / ((1 + t) * np.exp(-t))
    assert np.all((tb > 1.0) & (tb < 2.0)), tb


@pytest.mark.parametrize("base", ["frictionless", "bonded"])
def test_a_deep_layer_carries_the_load_uniformly(base):
    # h = 3 l: the first harmonic is damped by T(6π) ≈ 2 · 19.8 e^{−18.8} ≈ 3e−7.
    l, F = 10.0, 2.0
    x = np.linspace(-l / 2, l / 2, 101)
    s = elastic_response(x, 3 * l, l, F=F, base=base, nu=0.3)
    assert np.abs(s * l / F - 1).max() < 2e-6


@pytest.mark.parametrize("base, nu", [("frictionless", 0.3), ("bonded", 0.3), ("bonded", 0.0)])
def test_a_thin_layer_has_the_profile_of_an_infinite_one(base, nu):
    # l = 40 h: the profile of an infinite layer decays like e^{−πx/h}·…, so the
    # periodic images add ~e^{−40} — nothing — and the mean F/l is the only trace of
    # the period: h σ(x) depends on x/h alone, and its peak is (1/π) ∫₀^∞ T(s) ds,
    # with T from the independent layer solution.
    h, F = 1.0, 1.0
    xs = np.linspace(0, 3, 13)
    a = elastic_response(xs * h, h, 40 * h, F=F, base=base, nu=nu) * h
    b = elastic_response(xs * 2 * h, 2 * h, 160 * h, F=F, base=base, nu=nu) * 2 * h
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    # At x = 0 the series (h/l)[1 + 2 Σ T(nΔ)], Δ = 2πh/l, is the trapezoid rule for
    # (1/π) ∫₀^∞ T(s) ds, exponentially accurate for a smooth even integrand; T < 1e−15
    # beyond s = 40.
    peak, _ = integrate.quad(lambda s: airy_transfer(s, base, nu), 0, 40, limit=400, epsabs=1e-14)
    assert a[0] == pytest.approx(peak / np.pi, rel=1e-11)


def test_a_bonded_base_dips_only_below_a_poisson_ratio_near_one_third():
    # The paper-scale pile's geometry (README: a layer of 22.2 <d> fitted to the
    # response, 173.3 <d> wide). A frictionless base always dips (to about
    # −0.14 F/l); a bonded one only for ν below a threshold ν*, found here by
    # bisection of the minimum over x. Measured ν* = 0.342; the README's "ν ≲ 0.3"
    # rounds it (and its "−0.03 F₀/l at ν = 0.2" is −0.034).
    h, l = 22.2, 173.3
    x = np.linspace(0, l / 2, 4001)

    def dip(nu):
        return float(elastic_response(x, h, l, base="bonded", nu=nu).min() * l)

    assert elastic_response(x, h, l).min() * l < -0.1
    lo, hi = 0.2, 0.45
    assert dip(lo) < 0 < dip(hi)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if dip(mid) < 0 else (lo, mid)
    nu_star = 0.5 * (lo + hi)
    assert 0.33 < nu_star < 0.35, nu_star
    assert -0.04 < dip(0.2) < -0.03
    # the packing's measured ν = 0.39 is above the threshold: no dip
    assert dip(0.389) > 0
