"""Coarse graining: closed forms against quadrature, the exact identities
on a real relaxed packing, fluctuation exponents of uncorrelated forces, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

import granrs
from granrs import _granrs


# --- a real packing ---------------------------------------------------------------------------
def build_packing(seed: int = 1, width: float = 30.0, rows: int = 22):
    """A row of fixed floor disks (centres at z = 0, gaps 0.05 << 2 R_min), ~300 free
    polydisperse disks on a loose non-overlapping lattice above, relaxed by FIRE."""
    rng = np.random.default_rng(seed)
    scene = granrs.Scene(width=width, gravity=1.0)
    xs, rs, x = [], [], 0.0
    while True:
        r = rng.uniform(0.6, 1.0)
        if x + 2 * r + 0.05 > width:
            break
        xs.append(x + r)
        rs.append(r)
        x += 2 * r + 0.05
    scene.add_disks(np.array(xs) * width / x, 0.0, np.array(rs), fixed=True)
    ncol = int(width // 2.1)
    X, Z = np.meshgrid((np.arange(ncol) + 0.5) * width / ncol, 2.2 + 2.1 * np.arange(rows))
    n = X.size
    scene.add_disks(X.ravel() + rng.uniform(-0.02, 0.02, n), Z.ravel(), rng.uniform(0.5, 1.0, n))
    sim = granrs.Simulation(scene)
    info = sim.relax(tol_force=1e-7, tol_velocity=1e-7)
    assert info["converged"]
    return sim


@pytest.fixture(scope="module")
def packing():
    return build_packing()


def contact_forces_per_disk(sim) -> np.ndarray:
    c = sim.contact_arrays()
    f = np.column_stack([c["fx"], c["fz"]])
    out = np.zeros((sim.n_disks, 2))
    np.add.at(out, c["i"], f)
    np.add.at(out, c["j"], -f)
    return out


def boundary_forces(sim):
    """Contact points c_b and forces f_b (by the fixed disk on the free one), computed
    here from the contact table, independently of the library's segment builder."""
    c = sim.contact_arrays()
    fixed, pos, rad = sim.fixed, sim.positions, sim.radius
    n = np.column_stack([c["nx"], c["nz"]])  # from j to i
    f = np.column_stack([c["fx"], c["fz"]])
    pts, fb = [], []
    for k in range(len(c["i"])):
        i, j, d = c["i"][k], c["j"][k], c["overlap"][k]
        if fixed[j] and not fixed[i]:
            pts.append(pos[i] - (rad[i] - d / 2) * n[k])
            fb.append(f[k])
        elif fixed[i] and not fixed[j]:
            pts.append(pos[j] + (rad[j] - d / 2) * n[k])
            fb.append(-f[k])
    return np.array(pts), np.array(fb)


def divergence(fn, points, h):
    """d_b sigma_ab by 4th-order central differences with step h in x and z."""
    def d(axis):
        e = np.zeros(2)
        e[axis] = h
        s = [fn(points + k * e) for k in (-2, -1, 1, 2)]
        return (s[0] - 8 * s[1] + 8 * s[2] - s[3]) / (12 * h)
    dx, dz = d(0), d(1)
    return dx[:, :, 0] + dz[:, :, 1]


# --- closed forms against quadrature -------------------------------------------------------------
def quad_line(a, b, r, w, kernel, cutoff):
    """psi by adaptive quadrature of phi along the segment, with the breakpoints where
    the segment enters and leaves the support (found here from the quadratic)."""
    a, b, r = map(np.asarray, (a, b, r))
    e = b - a
    L = np.hypot(*e)
    rho = w * (cutoff if kernel == "gaussian" else 1.0)
    p = r - a
    # |p - s e|^2 = rho^2  ->  L^2 s^2 - 2 (p.e) s + |p|^2 - rho^2 = 0
    A, B, C = L * L, -2 * p @ e, p @ p - rho * rho
    disc = B * B - 4 * A * C
    pts = []
    if disc > 0:
        pts = [s for s in ((-B - np.sqrt(disc)) / (2 * A), (-B + np.sqrt(disc)) / (2 * A)) if 0 < s < 1]

    def phi(s):
        q = p - s * e
        r2 = q @ q
        if r2 >= rho * rho:
            return 0.0
        if kernel == "gaussian":
            return np.exp(-r2 / w**2) / (np.pi * w**2 * -np.expm1(-cutoff**2))
        return 1.0 / (np.pi * w**2)

    edges = [0.0, *sorted(pts), 1.0]
    total = 0.0
    for lo, hi in zip(edges[:-1], edges[1:]):
        # split each piece further so quad resolves narrow Gaussians to ~1e-15
        for u, v in zip(np.linspace(lo, hi, 9)[:-1], np.linspace(lo, hi, 9)[1:]):
            val, _ = integrate.quad(phi, u, v, epsabs=0.0, epsrel=2e-14, limit=200)
            total += val
    return total


@pytest.mark.parametrize("kernel", ["gaussian", "heaviside"])
def test_line_integral_matches_quadrature(kernel):
    rng = np.random.default_rng(3)
    w, cutoff = 0.7, 4.5
    worst = 0.0
    for _ in range(60):
        a = rng.uniform(-1, 1, 2)
        b = a + rng.normal(size=2) * rng.choice([0.05, 1.0, 3.0])
        # points near the segment, near the edge of the support and beyond it
        r = a + rng.normal(size=2) * rng.choice([0.3, 1.0, 3.0])
        got = _granrs.cg_line_integral(tuple(a), tuple(b), r[None, :], w, kernel, cutoff)[0]
        want = quad_line(a, b, r, w, kernel, cutoff)
        if want == 0.0:
            assert got == 0.0
        else:
            worst = max(worst, abs(got / want - 1))
    # quad at epsrel 2e-14 on 8 sub-pieces; the closed forms are a few ulp
    assert worst < 1e-11, worst


def test_line_integral_far_field_relative():
    """Far from the segment (18 w along its axis, 12 w across it) psi ~ 1e-140: the
    erfc differences keep full relative precision where erf differences give 0."""
    w, cutoff = 1.0, 25.0
    a, b = (0.0, 0.0), (1.5, 0.0)
    for r in ([19.5, 0.0], [-18.0, 0.3], [0.7, 12.0], [14.0, 9.0]):
        got = _granrs.cg_line_integral(a, b, np.array([r]), w, "gaussian", cutoff)[0]
        want = quad_line(a, b, r, w, "gaussian", cutoff)
        assert want > 0 and want < 1e-60
        assert abs(got / want - 1) < 1e-11, (r, got, want)


def test_line_integral_short_segment_limit():
    """L -> 0 gives phi(p), smoothly: the series branch of the erf difference."""
    w = 1.3
    r = np.array([[0.4, -0.9]])
    phi = _granrs.cg_kernel(r, w, "gaussian", None)[0]
    for L in (0.0, 1e-12, 1e-8, 1e-4):
        psi = _granrs.cg_line_integral((0.0, 0.0), (L, 0.0), r, w, "gaussian", None)[0]
        # psi = phi(p) + O(L) (the kernel's gradient along the segment times L/2)
        assert abs(psi / phi - 1) < 2 * L / w + 1e-15, (L, psi, phi)


def test_kernel_normalisation_and_cutoff():
    """phi integrates to 1 (the renormalised truncated kernel) and vanishes past c w."""
    w, c = 0.8, 4.5
    val, _ = integrate.quad(
        lambda r: 2 * np.pi * r * _granrs.cg_kernel(np.array([[r, 0.0]]), w, "gaussian", c)[0],
        0, c * w, epsabs=0, epsrel=1e-13, limit=200)
    assert abs(val - 1) < 1e-12
    assert _granrs.cg_kernel(np.array([[c * w * (1 + 1e-12), 0.0]]), w, "gaussian", c)[0] == 0.0


def test_identity_line_gradient():
    """(r_j - r_i) . grad psi = phi(r - r_i) - phi(r - r_j), by a 4th-order central
    difference along r_j - r_i with a step of 0.01 w (truncation ~ 1e-9 of phi's scale)."""
    rng = np.random.default_rng(5)
    w = 0.9
    scale = 1 / (np.pi * w * w)
    for kernel in ("gaussian", "heaviside"):
        for _ in range(40):
            a = rng.uniform(-1, 1, 2)
            b = a + rng.normal(size=2)
            e = b - a
            r = a + rng.normal(size=2) * 1.5
            h = 0.01 * w / np.hypot(*e)
            pts = np.array([r + k * h * e for k in (-2, -1, 1, 2)])
            if kernel == "heaviside":
                # psi has kinks where the segment's ends cross the disk's rim, and a
                # square-root edge where the line is tangent: keep the stencil clear.
                da, db = np.hypot(*(r - a)), np.hypot(*(r - b))
                across = abs(e[0] * (r - a)[1] - e[1] * (r - a)[0]) / np.hypot(*e)
                if min(abs(da - w), abs(db - w), abs(across - w)) < 0.05 * w:
                    continue
            psi = _granrs.cg_line_integral(tuple(a), tuple(b), pts, w, kernel, None)
            grad = (psi[0] - 8 * psi[1] + 8 * psi[2] - psi[3]) / (12 * h)
            phis = _granrs.cg_kernel(np.array([r - a, r - b]), w, kernel, None)
            assert abs(grad - (phis[0] - phis[1])) < 1e-8 * scale, (kernel, grad, phis)


# --- identities on the real packing -------------------------------------------------------------
@pytest.mark.parametrize("w", [0.5, 1.5, 5.0])
def test_floor_profile_integrates_to_floor_force(packing, w):
    sim = packing
    l = sim.width
    xf, f = granrs.floor_forces(sim)
    total = -f[:, 1].sum()
    # the floor carries the weight of the free disks (to the relaxation tolerance)
    weight = sim.mass[~sim.fixed].sum() * sim.gravity
    assert abs(total / weight - 1) < 1e-6
    # periodic trapezoid (= the mean) with h <= w/4: the smooth part's aliasing error
    # exp(-pi^2 w^2 / h^2) is nil; what is left is the kernel's jump at the cutoff,
    # K(c w) = exp(-c^2) / (sqrt(pi) w), times h, per unit force: <= exp(-c^2)/(4 sqrt(pi))
    n = int(np.ceil(4 * l / w))
    x = np.arange(n) * (l / n)
    s = granrs.floor_stress(sim, x, w)
    bound = np.exp(-4.5**2) / (4 * np.sqrt(np.pi)) * np.abs(f[:, 1]).sum() / total
    assert abs(s.mean() * l / total - 1) < 2 * bound + 1e-13
    # the box: each force's box of length L = w is sampled by floor(L/h) or ceil(L/h)
    # grid points, so the midpoint sum is off by at most h/L per force
    n = 20_003
    x = (np.arange(n) + 0.5) * (l / n)
    s = granrs.floor_stress(sim, x, w, kernel="heaviside")
    assert abs(s.mean() * l - total) <= np.abs(f[:, 1]).sum() * (l / n) / w


def test_floor_derivatives_exact(packing):
    """The kernel-derivative profiles agree with finite differences of the profile
    (4th order, step 1e-3 w: truncation ~1e-12 of the scale). Cutoff 6, so that the
    truncated kernel's jump (exp(-36) of its peak) cannot spoil a straddling stencil."""
    sim = packing
    w = 1.2
    x = np.linspace(0, sim.width, 301)
    s0, s1, s2 = granrs.floor_stress_derivatives(sim, x, w, cutoff=6.0)
    h = 1e-3 * w
    f = [granrs.floor_stress(sim, x + k * h, w, cutoff=6.0) for k in (-2, -1, 0, 1, 2)]
    d1 = (f[0] - 8 * f[1] + 8 * f[3] - f[4]) / (12 * h)
    d2 = (-f[0] + 16 * f[1] - 30 * f[2] + 16 * f[3] - f[4]) / (12 * h * h)
    assert np.allclose(s0, f[2], rtol=0, atol=0)
    assert np.max(np.abs(d1 - s1)) < 1e-8 * np.max(np.abs(s1))
    assert np.max(np.abs(d2 - s2)) < 1e-5 * np.max(np.abs(s2))  # round-off eps/h^2 dominates
    with pytest.raises(ValueError, match="Dirac"):
        granrs.floor_stress(sim, x, w, kernel="heaviside", derivative=1)


def _grid(sim, w, h, cutoff=4.5):
    z = sim.positions[:, 1]
    zlo, zhi = z.min() - sim.radius.max() - cutoff * w - 1, z.max() + sim.radius.max() + cutoff * w + 1
    nx = int(np.ceil(sim.width / h))
    xs = np.arange(nx) * (sim.width / nx)
    zs = np.arange(zlo, zhi, h)
    X, Z = np.meshgrid(xs, zs)
    return np.column_stack([X.ravel(), Z.ravel()]), (sim.width / nx) * (zs[1] - zs[0])


@pytest.mark.parametrize("boundary", ["center", "contact"])
def test_integral_of_stress_is_virial(packing, boundary):
    """int sigma d^2r = sum over bonds f (x) (a - b); for "center" that is the virial
    1/2 sum_{i != j} f_ij (x) r_ij of the contact table itself. Trapezoid with h = w/3:
    aliasing ~ exp(-pi^2 9) ~ 1e-39; the kinks at the cutoff are ~1e-9 of the kernel."""
    sim = packing
    w = 1.5
    pts, cell = _grid(sim, w, w / 3)
    integral = granrs.stress(sim, pts, w, boundary=boundary).sum(axis=0) * cell
    if boundary == "center":
        c = sim.contact_arrays()
        f = np.column_stack([c["fx"], c["fz"]])
        r = sim.positions[c["i"]] - sim.positions[c["j"]]
        r[:, 0] -= sim.width * np.round(r[:, 0] / sim.width)
    else:
        seg = granrs.contact_segments(sim, boundary="contact")
        f, r = seg["force"], seg["a"] - seg["b"]
    virial = np.einsum("ka,kb->ab", f, r)
    assert np.max(np.abs(integral - virial)) < 1e-8 * np.max(np.abs(virial))


@pytest.mark.parametrize("w", [0.4, 1.5, 4.0])
@pytest.mark.parametrize("boundary", ["center", "contact"])
@pytest.mark.parametrize("cutoff", [None, 6.0])
def test_momentum_balance_pointwise(packing, w, boundary, cutoff):
    """div sigma = -sum_i F^contact_i phi(r - r_i) (+ boundary forces at the contact
    points for "contact"), at random points, by 4th-order central differences.

    With cutoff 6 (exp(-36) = 2e-16) the kernel is smooth to round-off: step 1e-3 w,
    truncation ~ (1e-3)^4 and round-off ~ 1e-16/1e-3 of the field's scale, measured
    <= 1e-11; tolerance 5e-11. With the default cutoff 4.5 the truncated kernel jumps
    by exp(-4.5^2) = 1.6e-9 of its peak at c w (the identity still holds, but a stencil
    straddling a jump sees it): step 3e-3 w, tolerance 1e-8."""
    sim = packing
    h, tol = (1e-3 * w, 5e-11) if cutoff else (3e-3 * w, 1e-8)
    rng = np.random.default_rng(11)
    zmax = sim.positions[:, 1].max()
    pts = np.column_stack([rng.uniform(0, sim.width, 40), rng.uniform(-1.0, zmax, 40)])
    div = divergence(lambda p: granrs.stress(sim, p, w, boundary=boundary, cutoff=cutoff), pts, h)
    kw = {"cutoff": cutoff}
    fc = contact_forces_per_disk(sim)
    if boundary == "center":
        src = -granrs.density_from_arrays(sim.positions, fc, sim.width, pts, w, **kw)
    else:
        free = ~sim.fixed
        cb, fb = boundary_forces(sim)
        src = (-granrs.density_from_arrays(sim.positions[free], fc[free], sim.width, pts, w, **kw)
               + granrs.density_from_arrays(cb, fb, sim.width, pts, w, **kw))
    scale = np.abs(fc).max() / (np.pi * w * w)
    assert np.max(np.abs(div - src)) < tol * scale
    # static state: the contact forces balance gravity, so div sigma is the CG weight
    # density (plus the boundary forces), to the relaxation tolerance of the packing
    if boundary == "contact":
        m = np.where(sim.fixed, 0.0, sim.mass)
        weight = granrs.density_from_arrays(sim.positions, np.column_stack([0 * m, -m * sim.gravity]),
                                            sim.width, pts, w, **kw)
        # the difference is -sum_free F_net_i phi(r - r_i), bounded by max|F_net| n_CG(r)
        resid = np.abs(sim.net_forces()[~sim.fixed]).max()
        n_cg = granrs.density_from_arrays(sim.positions[~sim.fixed], np.ones(int((~sim.fixed).sum())),
                                          sim.width, pts, w, **kw)
        err = np.abs(div - (weight + granrs.density_from_arrays(cb, fb, sim.width, pts, w, **kw))).max(axis=1)
        assert np.all(err <= np.sqrt(2) * resid * n_cg + tol * scale)


def test_threads_bit_identical(packing):
    sim = packing
    rng = np.random.default_rng(2)
    pts = np.column_stack([rng.uniform(0, sim.width, 500), rng.uniform(0, 40, 500)])
    a = granrs.stress(sim, pts, 1.5, threads=1)
    b = granrs.stress(sim, pts, 1.5, threads=2)
    assert np.array_equal(a, b)
    x = np.linspace(0, sim.width, 777)
    assert np.array_equal(granrs.floor_stress(sim, x, [0.5, 2.0], threads=1),
                          granrs.floor_stress(sim, x, [0.5, 2.0], threads=2))


def test_shapes_and_seam(packing):
    sim = packing
    x = np.linspace(0, sim.width, 50)
    assert granrs.floor_stress(sim, x, 1.0).shape == (50,)
    ws = np.array([0.5, 1.0, 2.0])
    prof = granrs.floor_stress(sim, x, ws)
    assert prof.shape == (3, 50)
    assert np.array_equal(prof[1], granrs.floor_stress(sim, x, 1.0))
    pts = np.array([[1.0, 3.0], [sim.width - 0.2, 5.0], [7.0, 8.0]])
    s = granrs.stress(sim, pts, 1.0)
    assert s.shape == (3, 2, 2)
    assert granrs.stress(sim, pts, ws).shape == (3, 3, 2, 2)
    # periodic in x: a shift by the width changes nothing beyond round-off
    shifted = granrs.stress(sim, pts + [sim.width, 0.0], 1.0)
    assert np.allclose(s, shifted, rtol=1e-12, atol=1e-12 * np.abs(s).max())
    g = granrs.stress_grid(sim, x[:7], [2.0, 4.0], 1.0)
    assert g.shape == (2, 7, 2, 2)


def test_raw_arrays_match_simulation(packing):
    """The raw-array path (what LAMMPS data would take) gives the same numbers."""
    sim = packing
    c = sim.contact_arrays()
    pts = np.array([[3.0, 4.0], [20.0, 10.0]])
    raw = granrs.stress_from_contacts(sim.positions, c["i"], c["j"], np.column_stack([c["fx"], c["fz"]]),
                                      sim.width, pts, 1.0, radius=sim.radius, fixed=sim.fixed)
    assert np.array_equal(raw, granrs.stress(sim, pts, 1.0))


# --- kinetic stress -------------------------------------------------------------------------------
def test_kinetic_stress():
    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 10, (400, 2))
    m = rng.uniform(0.5, 2.0, 400)
    pts = np.array([[5.0, 5.0], [1.0, 9.0]])
    # a uniform flow carries no kinetic stress: v' = v - V = 0
    v = np.tile([0.3, -1.2], (400, 1))
    k = granrs.kinetic_stress_from_arrays(pos, v, m, 100.0, pts, 1.5)
    assert np.max(np.abs(k)) < 1e-12
    # a Galilean boost changes nothing; random velocities give a positive pressure
    v = rng.normal(size=(400, 2))
    k1 = granrs.kinetic_stress_from_arrays(pos, v, m, 100.0, pts, 1.5)
    k2 = granrs.kinetic_stress_from_arrays(pos, v + [5.0, -3.0], m, 100.0, pts, 1.5)
    assert np.allclose(k1, k2, rtol=1e-9, atol=1e-12)
    assert np.all(np.trace(k1, axis1=1, axis2=2) > 0)
    # the definition: sum m (v - V)(v - V) phi with V = p / rho at the point
    phi = _granrs.cg_kernel(np.ascontiguousarray(pts[0] - pos), 1.5, "gaussian", None)
    # positions in [0, 10) of a box 100 wide: no periodic image within 4.5 w = 6.75
    rho = (m * phi).sum()
    V = (m[:, None] * v * phi[:, None]).sum(0) / rho
    vp = v - V
    want = np.einsum("k,ka,kb->ab", m * phi, vp, vp)
    assert np.allclose(k1[0], want, rtol=1e-12)


# --- fluctuations of uncorrelated forces ------------------------------------------------------------
def fit_slope(w, y):
    return np.polyfit(np.log(w), np.log(y), 1)[0]


def test_floor_fluctuations_uncorrelated():
    """Uncorrelated floor forces: std of sigma_zz ~ w^(-1/2). With 200 realisations of
    1000 forces on a box of 1000 and w in [4, 32], each std rests on >= 200 * 1000/32
    ~ 6000 independent windows (relative error ~1%), so the fitted exponent is good to
    ~0.01; we allow 0.04."""
    rng = np.random.default_rng(7)
    l, n = 1000.0, 1000
    ws = np.array([4.0, 8.0, 16.0, 32.0])
    x = np.arange(0, l, 4.0)
    acc = np.zeros(len(ws))
    reps = 200
    for _ in range(reps):
        xf = rng.uniform(0, l, n)
        f = rng.normal(size=n)
        s = granrs.floor_stress_from_forces(xf, f, l, x, ws)
        acc += (s**2).mean(axis=1)
    std = np.sqrt(acc / reps)
    slope = fit_slope(ws, std)
    assert abs(slope + 0.5) < 0.04, slope
    # and the amplitude: Var = n/l * int K^2 = (n/l) / (sqrt(2 pi) w)
    assert np.allclose(std, np.sqrt(n / l / (np.sqrt(2 * np.pi) * ws)), rtol=0.05)


def test_field_fluctuations_uncorrelated():
    """Uncorrelated bond forces in 2-D: std of sigma ~ w^(-1). Short bonds (0.2) keep
    psi ~ phi (corrections ~ (L/w)^2 / 12 < 0.4%). 20 realisations of 10,000 bonds in
    80 x 120, points at z in [25, 95] (farther than c w = 18 from the open edges at
    w = 4); each std rests on >= 20 * 80 * 70 / (pi 4^2) ~ 2000 independent patches
    (~1.5%), so the exponent over w = 1..4 is good to ~0.015; we allow 0.06."""
    rng = np.random.default_rng(9)
    l, H, n = 80.0, 120.0, 10_000
    ws = np.array([1.0, 2.0, 4.0])
    X, Z = np.meshgrid(np.arange(0, l, 2.0), np.arange(25, 95, 2.0))
    pts = np.column_stack([X.ravel(), Z.ravel()])
    acc = np.zeros(len(ws))
    reps = 20
    for _ in range(reps):
        a = np.column_stack([rng.uniform(0, l, n), rng.uniform(0, H, n)])
        ang = rng.uniform(0, 2 * np.pi, n)
        b = a + 0.2 * np.column_stack([np.cos(ang), np.sin(ang)])
        pos = np.concatenate([a, b])
        i, j = np.arange(n), np.arange(n, 2 * n)
        f = rng.normal(size=(n, 2))
        s = granrs.stress_from_contacts(pos, i, j, f, l, pts, ws)
        acc += (s[..., 0, 0] ** 2).mean(axis=1)
    std = np.sqrt(acc / reps)
    slope = fit_slope(ws, std)
    assert abs(slope + 1.0) < 0.06, slope
    # amplitude: Var sigma_xx = (n / area) <f_x^2 r_x^2> int phi^2, int phi^2 = 1/(2 pi w^2),
    # <f_x^2> = 1, <r_x^2> = 0.2^2 / 2 (same 5% margin as the floor)
    want = np.sqrt(n / (l * H) * 0.02 / (2 * np.pi * ws**2))
    assert np.allclose(std, want, rtol=0.06), (std, want)


# --- bad input -------------------------------------------------------------------------------------
def test_bad_input(packing):
    sim = packing
    x = np.linspace(0, 10, 5)
    pts = np.array([[1.0, 2.0]])
    for w in (0.0, -1.0, np.nan, np.inf, [1.0, 0.0], [[1.0]]):
        with pytest.raises(ValueError, match="w"):
            granrs.floor_stress(sim, x, w)
        with pytest.raises(ValueError, match="w"):
            granrs.stress(sim, pts, w)
    with pytest.raises(ValueError, match="kernel"):
        granrs.floor_stress(sim, x, 1.0, kernel="lucy")
    with pytest.raises(ValueError, match="kernel"):
        granrs.stress(sim, pts, 1.0, kernel="Gaussian")
    for bad in (np.zeros((3, 3)), np.zeros(2), np.zeros((2, 2, 1)), [[1.0, np.nan]]):
        with pytest.raises(ValueError, match="points"):
            granrs.stress(sim, bad, 1.0)
    with pytest.raises(ValueError, match="cutoff"):
        granrs.stress(sim, pts, 1.0, cutoff=0.5)
    with pytest.raises(ValueError, match="boundary"):
        granrs.stress(sim, pts, 1.0, boundary="wall")
    with pytest.raises(ValueError, match="derivative"):
        granrs.floor_stress(sim, x, 1.0, derivative=3)
    with pytest.raises(ValueError, match="threads"):
        granrs.stress(sim, pts, 1.0, threads=0)
    with pytest.raises(ValueError, match="indices"):
        granrs.stress_from_contacts(np.zeros((2, 2)), [0], [5], [[1.0, 0.0]], 10.0, pts, 1.0)
    # the compiled layer refuses on its own too
    with pytest.raises(ValueError, match="w = 0"):
        _granrs.cg_line_integral((0.0, 0.0), (1.0, 0.0), pts, 0.0)
