//! Coarse graining against quadrature and the exact identities.

use glam::DVec2;
use granrs::cg::{
    self, Boundary, Contacts, FloorKernel, Kernel, KernelKind, Segment, contact_segments, floor_stress, stress_at,
    virial,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Gauss–Legendre nodes and weights on [−1, 1] (Newton on P_n; exact to round-off).
fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|k| {
            let mut x = (std::f64::consts::PI * (k as f64 + 0.75) / (n as f64 + 0.5)).cos();
            let mut dp = 0.0;
            for _ in 0..100 {
                let (mut p0, mut p1) = (1.0, x);
                for m in 2..=n {
                    let p2 = ((2 * m - 1) as f64 * x * p1 - (m - 1) as f64 * p0) / m as f64;
                    p0 = p1;
                    p1 = p2;
                }
                dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
                let dx = p1 / dp;
                x -= dx;
                if dx.abs() < 1e-16 {
                    break;
                }
            }
            (x, 2.0 / ((1.0 - x * x) * dp * dp))
        })
        .collect()
}

/// ∫ f over [lo, hi] by composite 20-point Gauss–Legendre on `panels` panels: for the
/// smooth pieces of a Gaussian over at most a few widths, exact to ~1e-16 relative.
fn quad(f: impl Fn(f64) -> f64, lo: f64, hi: f64, panels: usize) -> f64 {
    let gl = gauss_legendre(20);
    let h = (hi - lo) / panels as f64;
    let mut s = 0.0;
    for p in 0..panels {
        let c = lo + (p as f64 + 0.5) * h;
        for &(x, wt) in &gl {
            s += wt * f(c + 0.5 * h * x);
        }
    }
    0.5 * h * s
}

/// ψ by quadrature along the segment, split where it crosses the support's rim
/// (found here by bisection on |p − t n̂| − ρ, not by the library's formula).
fn quad_psi(phi: impl Fn(f64) -> f64, rho: f64, a: DVec2, b: DVec2, r: DVec2) -> f64 {
    let e = b - a;
    let dist = |s: f64| (r - a - s * e).length() - rho;
    let n = 400;
    let mut breaks = vec![0.0];
    for k in 0..n {
        let (s0, s1) = (k as f64 / n as f64, (k + 1) as f64 / n as f64);
        if dist(s0).signum() != dist(s1).signum() {
            let (mut lo, mut hi) = (s0, s1);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if dist(mid).signum() == dist(lo).signum() { lo = mid } else { hi = mid }
            }
            breaks.push(0.5 * (lo + hi));
        }
    }
    breaks.push(1.0);
    let f = |s: f64| phi((r - a - s * e).length_squared());
    breaks.windows(2).map(|p| quad(f, p[0], p[1], 64)).sum()
}

fn gaussian_phi(w: f64, c: f64) -> impl Fn(f64) -> f64 {
    let norm = 1.0 / (std::f64::consts::PI * w * w * -(-c * c).exp_m1());
    move |r2: f64| {
        if r2 < c * c * w * w { norm * (-r2 / (w * w)).exp() } else { 0.0 }
    }
}

fn rel(a: f64, b: f64) -> f64 {
    if a == b { 0.0 } else { (a / b - 1.0).abs() }
}

#[test]
fn erf_difference_relative_accuracy() {
    // ∫ exp(−t²) by quadrature: both tails (where erf(u0) − erf(u1) in floating point
    // is exactly 0), the middle, and tiny intervals (the series branch).
    let cases = [
        (6.0, 5.0),
        (-5.0, -6.0),
        (20.0, 19.5),
        (0.3, -0.2),
        (1.01, 1.0),
        (3.0, 3.0 - 1e-9),
        (0.1, 0.1 - 1e-6),
        (-2.0, -2.0 - 0.05),
        (0.7, 0.69),
    ];
    for (u0, u1) in cases {
        let want = 2.0 / std::f64::consts::PI.sqrt() * quad(|t| (-t * t).exp(), u1, u0, 8);
        let got = cg::line::erf_diff(u0, u0 - u1);
        // a few ulp of the closed form plus the representation of u0 − u1 itself
        assert!(rel(got, want) < 1e-13, "({u0}, {u1}): {got} vs {want}");
    }
}

#[test]
fn gaussian_line_integral_matches_quadrature() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for &(w, c) in &[(0.7, 4.5), (2.0, 3.0), (0.3, 6.0)] {
        let k = Kernel::new("gaussian", w, Some(c)).unwrap();
        let phi = gaussian_phi(w, c);
        let mut worst = 0.0f64;
        for _ in 0..300 {
            let a = DVec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let len = [0.05, 1.0, 4.0][rng.random_range(0..3)];
            let ang: f64 = rng.random_range(0.0..6.3);
            let b = a + len * DVec2::new(ang.cos(), ang.sin());
            let spread = [0.5, 2.0, 5.0][rng.random_range(0..3)] * w;
            let r = a + spread * DVec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let got = k.line_integral(a, b, r);
            let want = quad_psi(&phi, c * w, a, b, r);
            if want == 0.0 {
                assert_eq!(got, 0.0);
            } else {
                worst = worst.max(rel(got, want));
            }
        }
        assert!(worst < 1e-12, "w {w} cutoff {c}: worst relative error {worst}");
    }
}

#[test]
fn gaussian_far_field_and_cutoff_edge() {
    // Far from the segment ψ ~ 1e−140: relative accuracy, cutoff 25.
    let (w, c) = (1.0, 25.0);
    let k = Kernel::new("gaussian", w, Some(c)).unwrap();
    let phi = gaussian_phi(w, c);
    let (a, b) = (DVec2::ZERO, DVec2::new(1.5, 0.0));
    for r in [DVec2::new(19.5, 0.0), DVec2::new(-18.0, 0.2), DVec2::new(0.7, 12.0), DVec2::new(14.0, 9.0)] {
        let want = quad_psi(&phi, c * w, a, b, r);
        assert!(want > 0.0 && want < 1e-60);
        assert!(rel(k.line_integral(a, b, r), want) < 1e-12, "{r}");
    }
    // At the cutoff (4.5 w): field points whose support only just reaches the
    // segment, across it (d → c w) and past its ends (a − h → L).
    let (w, c) = (0.8, 4.5);
    let k = Kernel::new("gaussian", w, Some(c)).unwrap();
    let phi = gaussian_phi(w, c);
    let rc = c * w;
    for r in [
        DVec2::new(0.7, rc * (1.0 - 1e-6)),
        DVec2::new(0.7, -rc * (1.0 - 1e-3)),
        DVec2::new(1.5 + rc * (1.0 - 1e-4), 0.0),
        DVec2::new(-rc * (1.0 - 1e-2), 0.0),
        DVec2::new(1.5 + rc * 0.7, rc * 0.7),
    ] {
        let want = quad_psi(&phi, rc, a, b, r);
        assert!(want > 0.0);
        let got = k.line_integral(a, b, r);
        // Near tangency the chord is ill-conditioned in d itself: δh/h = d²/(ρ² − d²)·δd/d,
        // so ulp-level errors in the input (here 1/(2·10⁻⁶) = 5·10⁵ ulp) are amplified;
        // both the closed form and the quadrature's bisected breakpoints feel it.
        let d = r.y.abs();
        let cond = if r.x > 0.0 && r.x < 1.5 { d * d / (rc * rc - d * d) } else { 1.0 };
        assert!(rel(got, want) < 1e-12 * cond.max(10.0), "{r}: {got} vs {want}");
    }
    // ... and exactly 0 just outside.
    assert_eq!(k.line_integral(a, b, DVec2::new(0.7, rc * (1.0 + 1e-12))), 0.0);
    assert_eq!(k.line_integral(a, b, DVec2::new(1.5 + rc * (1.0 + 1e-12), 0.0)), 0.0);
}

#[test]
fn heaviside_chord_matches_sampling() {
    // An independent check of the chord: the fraction of 2·10⁶ equally spaced
    // points of the segment inside the disk (error ≤ 1/2·10⁶ per crossing).
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let w = 1.1;
    let k = Kernel::new("heaviside", w, None).unwrap();
    let n = 2_000_000;
    for _ in 0..20 {
        let a = DVec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let b = a + DVec2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0));
        let r = DVec2::new(rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5));
        let inside = (0..n)
            .filter(|&q| {
                let s = (q as f64 + 0.5) / n as f64;
                (r - a - s * (b - a)).length_squared() < w * w
            })
            .count();
        let want = inside as f64 / n as f64 / (std::f64::consts::PI * w * w);
        let got = k.line_integral(a, b, r);
        assert!((got - want).abs() <= 2.0 / n as f64, "{got} vs {want}");
    }
}

#[test]
fn short_segment_limit() {
    for name in ["gaussian", "heaviside"] {
        let k = Kernel::new(name, 1.3, None).unwrap();
        let r = DVec2::new(0.4, -0.9);
        let phi = k.point(r);
        assert_eq!(k.line_integral(DVec2::ZERO, DVec2::ZERO, r), phi);
        for len in [1e-14, 1e-10, 1e-6] {
            let psi = k.line_integral(DVec2::ZERO, DVec2::new(len, 0.0), r);
            // ψ − φ = O(L |∇φ|): below 2 L/w relative for this point
            assert!(rel(psi, phi) < 2.0 * len / 1.3 + 1e-15, "{name} {len}: {psi} vs {phi}");
        }
    }
}

#[test]
fn identity_gradient_of_line_integral() {
    // (r_j − r_i)·∇ψ = φ(r − r_i) − φ(r − r_j), by a 4th-order difference along
    // r_j − r_i, step 1e−3 w; cutoff 6 makes the kernel smooth to round-off.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let w = 0.9;
    let k = Kernel::new("gaussian", w, Some(6.0)).unwrap();
    let scale = 1.0 / (std::f64::consts::PI * w * w);
    for _ in 0..200 {
        let a = DVec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let b = a + DVec2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0));
        let r = a + 2.0 * DVec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let e = b - a;
        let h = 1e-3 * w / e.length();
        let f = |s: f64| k.line_integral(a, b, r + s * e);
        let grad = (f(-2.0 * h) - 8.0 * f(-h) + 8.0 * f(h) - f(2.0 * h)) / (12.0 * h);
        let want = k.point(r - a) - k.point(r - b);
        assert!((grad - want).abs() < 1e-10 * scale, "{grad} vs {want}");
    }
}

fn random_bonds(rng: &mut ChaCha8Rng, n: usize, width: f64, height: f64) -> Vec<Segment> {
    (0..n)
        .map(|_| {
            let a = DVec2::new(rng.random_range(0.0..width), rng.random_range(0.0..height));
            let ang: f64 = rng.random_range(0.0..6.3);
            let len = rng.random_range(0.5..2.0);
            Segment {
                a,
                b: a + len * DVec2::new(ang.cos(), ang.sin()),
                force: DVec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)),
            }
        })
        .collect()
}

#[test]
fn periodic_seam_matches_sum_over_images() {
    // Bonds crossing x = 0 / x = width: the binned, wrapped field equals a brute-force
    // sum of ψ over the images x + k·width of each bond, k = −3..3.
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let width = 12.0;
    let mut segs = random_bonds(&mut rng, 60, width, 6.0);
    segs.push(Segment { a: DVec2::new(0.2, 3.0), b: DVec2::new(-0.9, 3.4), force: DVec2::new(1.0, 0.5) });
    segs.push(Segment { a: DVec2::new(11.7, 1.0), b: DVec2::new(12.8, 1.2), force: DVec2::new(-0.3, 1.0) });
    for name in ["gaussian", "heaviside"] {
        // w = 1.8: the Gaussian's support (8.1) is wider than half the box
        let k = Kernel::new(name, 1.8, None).unwrap();
        let pts: Vec<DVec2> = (0..200).map(|q| DVec2::new(-3.0 + 0.09 * q as f64, 0.5 + 0.025 * q as f64)).collect();
        let got = stress_at(&segs, width, &pts, &k).unwrap();
        for (p, g) in pts.iter().zip(&got) {
            let mut want = [0.0; 4];
            for s in &segs {
                let r = s.a - s.b;
                for img in -3..=3 {
                    let sh = DVec2::new(img as f64 * width, 0.0);
                    let psi = k.line_integral(s.a + sh, s.b + sh, *p);
                    want[0] += s.force.x * r.x * psi;
                    want[1] += s.force.x * r.y * psi;
                    want[2] += s.force.y * r.x * psi;
                    want[3] += s.force.y * r.y * psi;
                }
            }
            for c in 0..4 {
                assert!((g[c] - want[c]).abs() < 1e-12, "{name} {p}: {g:?} vs {want:?}");
            }
        }
    }
}

#[test]
fn stress_integrates_to_virial() {
    // ∫σ d²r over the periodic strip = Σ f ⊗ (a − b), by the trapezoid rule on a grid
    // of spacing w/3 (aliasing ~ exp(−9π²); the kinks at the cutoff are 1.6e−9 of φ).
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let width = 20.0;
    let segs = random_bonds(&mut rng, 150, width, 10.0);
    let w = 1.2;
    let k = Kernel::new("gaussian", w, None).unwrap();
    let h = w / 3.0;
    let nx = (width / h).ceil() as usize;
    let hx = width / nx as f64;
    let (z0, z1) = (-4.5 * w - 2.5, 10.0 + 4.5 * w + 2.5);
    let nz = ((z1 - z0) / h).ceil() as usize;
    let pts: Vec<DVec2> =
        (0..nz).flat_map(|iz| (0..nx).map(move |ix| DVec2::new(ix as f64 * hx, z0 + iz as f64 * h))).collect();
    let s = stress_at(&segs, width, &pts, &k).unwrap();
    let v = virial(&segs);
    let vmax = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    for c in 0..4 {
        let integral: f64 = s.iter().map(|t| t[c]).sum::<f64>() * hx * h;
        assert!((integral - v[c]).abs() < 1e-9 * vmax, "{c}: {integral} vs {}", v[c]);
    }
}

#[test]
fn contact_point_segments() {
    // A free disk resting on a fixed one: with Boundary::ContactPoint the bond runs
    // from the free centre to the middle of the overlap, carrying the force on it;
    // with Centre it is the plain pair bond.
    let pos = [DVec2::new(9.9, 0.0), DVec2::new(0.3, 1.0)];
    let radius = [0.6, 0.6];
    let fixed = [true, false];
    let f = DVec2::new(0.1, -2.0); // by 1 on 0
    let c = Contacts { width: 10.0, positions: &pos, radius: &radius, fixed: &fixed, i: &[0], j: &[1], force: &[f] };
    let s = contact_segments(&c, Boundary::ContactPoint).unwrap();
    assert_eq!(s.len(), 1);
    let rji = DVec2::new(0.4, 1.0); // r_1 − r_0, minimum image across the seam
    let d = rji.length();
    let overlap = 1.2 - d;
    assert!((s[0].a - pos[1]).length() < 1e-15);
    let cpt = pos[1] - (0.6 - 0.5 * overlap) * rji / d;
    assert!((s[0].b - cpt).length() < 1e-14);
    assert_eq!(s[0].force, -f);
    let s = contact_segments(&c, Boundary::Centre).unwrap();
    assert!((s[0].a - s[0].b - (-rji)).length() < 1e-14);
    assert_eq!(s[0].force, f);
    // two fixed disks carry nothing as a boundary
    let c2 = Contacts { fixed: &[true, true], ..c };
    assert!(contact_segments(&c2, Boundary::ContactPoint).unwrap().is_empty());
}

fn random_floor(rng: &mut ChaCha8Rng, n: usize, width: f64) -> (Vec<f64>, Vec<f64>) {
    let xs = (0..n).map(|_| rng.random_range(0.0..width)).collect();
    let fs = (0..n).map(|_| rng.random_range(-2.0..0.5)).collect();
    (xs, fs)
}

#[test]
fn floor_profile_integrates_to_total_force() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let width = 50.0;
    let (xs, fs) = random_floor(&mut rng, 40, width);
    let total: f64 = -fs.iter().sum::<f64>();
    let abs_sum: f64 = fs.iter().map(|f| f.abs()).sum();
    // Gaussian, including w > width (many images): periodic trapezoid with h = w/8;
    // what remains is the jump exp(−c²)/(√π w) at the cutoff times h, per unit force.
    for w in [0.7, 5.0, 80.0] {
        let k = KernelKind::Gaussian.floor(w, None).unwrap();
        let n = ((8.0 * width / w).ceil() as usize).max(64);
        let x: Vec<f64> = (0..n).map(|q| q as f64 * width / n as f64).collect();
        let s = floor_stress(&xs, &fs, width, &x, &[k], 0).unwrap();
        let integral = s.iter().sum::<f64>() * width / n as f64;
        let bound = (-20.25f64).exp() / std::f64::consts::PI.sqrt() / 8.0 * abs_sum;
        assert!((integral - total).abs() < 2.0 * bound + 1e-12 * abs_sum, "w {w}");
    }
    // Box of length L = w: the midpoint sum is off by at most h/L per force.
    let w = 3.3;
    let n = 100_003;
    let x: Vec<f64> = (0..n).map(|q| (q as f64 + 0.5) * width / n as f64).collect();
    let k = KernelKind::Heaviside.floor(w, None).unwrap();
    let s = floor_stress(&xs, &fs, width, &x, &[k], 0).unwrap();
    let integral = s.iter().sum::<f64>() * width / n as f64;
    assert!((integral - total).abs() <= abs_sum * (width / n as f64) / w);
}

#[test]
fn floor_derivatives_from_kernel() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let width = 30.0;
    let (xs, fs) = random_floor(&mut rng, 25, width);
    let w = 1.5;
    // cutoff 6: the truncated kernel's jump (exp(−36) of the peak) is below round-off,
    // so a difference stencil straddling it is still exact
    let k = [KernelKind::Gaussian.floor(w, Some(6.0)).unwrap()];
    let x: Vec<f64> = (0..200).map(|q| q as f64 * 0.15).collect();
    let h = 1e-3 * w;
    let at = |dx: f64, d: u8| {
        let xx: Vec<f64> = x.iter().map(|v| v + dx).collect();
        floor_stress(&xs, &fs, width, &xx, &k, d).unwrap()
    };
    let (f, d1, d2) = ([at(-2.0 * h, 0), at(-h, 0), at(0.0, 0), at(h, 0), at(2.0 * h, 0)], at(0.0, 1), at(0.0, 2));
    let m1 = d1.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let m2 = d2.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for q in 0..x.len() {
        let fd1 = (f[0][q] - 8.0 * f[1][q] + 8.0 * f[3][q] - f[4][q]) / (12.0 * h);
        let fd2 = (-f[0][q] + 16.0 * f[1][q] - 30.0 * f[2][q] + 16.0 * f[3][q] - f[4][q]) / (12.0 * h * h);
        // truncation (1e−3)⁴; round-off eps/h for d1 and eps/h² (≈1e−10) for d2
        assert!((fd1 - d1[q]).abs() < 1e-9 * m1);
        assert!((fd2 - d2[q]).abs() < 1e-5 * m2);
    }
    let bx = [FloorKernel::Box(cg::Box1d::new(w).unwrap())];
    assert!(floor_stress(&xs, &fs, width, &x, &bx, 1).is_err());
}

#[test]
fn floor_fluctuations_scale_as_inverse_sqrt_w() {
    // Uncorrelated floor forces: Var σ_zz = (n/l) ∫K² = (n/l)/(√(2π) w). 100
    // realisations × 250 points on a box of 1000 with 1000 forces; the fitted slope of
    // log std vs log w over w = 4..32 is good to ~0.01 (≥ 3000 independent windows per
    // width); we allow 0.04.
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let (width, n) = (1000.0, 1000);
    let ws = [4.0, 8.0, 16.0, 32.0];
    let kernels: Vec<FloorKernel> = ws.iter().map(|&w| KernelKind::Gaussian.floor(w, None).unwrap()).collect();
    let x: Vec<f64> = (0..250).map(|q| q as f64 * 4.0).collect();
    let mut var = vec![0.0; ws.len()];
    let reps = 100;
    for _ in 0..reps {
        let xs: Vec<f64> = (0..n).map(|_| rng.random_range(0.0..width)).collect();
        // uniform on [−√3, √3]: unit variance
        let fs: Vec<f64> = (0..n).map(|_| rng.random_range(-1.732_050_8..1.732_050_8)).collect();
        let s = floor_stress(&xs, &fs, width, &x, &kernels, 0).unwrap();
        for (iw, row) in s.chunks(x.len()).enumerate() {
            var[iw] += row.iter().map(|v| v * v).sum::<f64>() / (x.len() * reps) as f64;
        }
    }
    let slope = fit_slope(&ws, &var.iter().map(|v| v.sqrt()).collect::<Vec<_>>());
    assert!((slope + 0.5).abs() < 0.04, "slope {slope}");
}

fn fit_slope(x: &[f64], y: &[f64]) -> f64 {
    let lx: Vec<f64> = x.iter().map(|v| v.ln()).collect();
    let ly: Vec<f64> = y.iter().map(|v| v.ln()).collect();
    let n = x.len() as f64;
    let (mx, my) = (lx.iter().sum::<f64>() / n, ly.iter().sum::<f64>() / n);
    let sxy: f64 = lx.iter().zip(&ly).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = lx.iter().map(|a| (a - mx) * (a - mx)).sum();
    sxy / sxx
}

#[test]
fn threads_give_identical_results() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let segs = random_bonds(&mut rng, 2000, 60.0, 20.0);
    let k = Kernel::new("gaussian", 1.5, None).unwrap();
    let pts: Vec<DVec2> = (0..3000).map(|q| DVec2::new(q as f64 * 0.02, (q % 37) as f64 * 0.5)).collect();
    let one = cg::with_threads(Some(1), || stress_at(&segs, 60.0, &pts, &k).unwrap()).unwrap();
    let two = cg::with_threads(Some(2), || stress_at(&segs, 60.0, &pts, &k).unwrap()).unwrap();
    assert_eq!(one, two);
}

#[test]
fn bad_input_is_refused() {
    for w in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(Kernel::new("gaussian", w, None).is_err());
        assert!(Kernel::new("heaviside", w, None).is_err());
        assert!(KernelKind::Gaussian.floor(w, None).is_err());
    }
    let e = Kernel::new("lucy", 1.0, None).unwrap_err().to_string();
    assert!(e.contains("lucy") && e.contains("gaussian"), "{e}");
    assert!(Kernel::new("gaussian", 1.0, Some(0.5)).is_err());
    assert!(Boundary::parse("wall").is_err());
    let k = Kernel::new("gaussian", 1.0, None).unwrap();
    assert!(stress_at(&[], 10.0, &[DVec2::new(f64::NAN, 0.0)], &k).is_err());
    assert!(cg::with_threads(Some(0), || ()).is_err());
}

#[test]
fn the_least_widths_are_binned_in_finite_time() {
    // A box and a kernel 5e−324 wide (the least positive double): the cell list's cell
    // size, the larger of half the kernel's reach and 1e−12 of the box, underflowed to
    // 0, and the binning, which grows a cell size too small for its cell budget by
    // 1.5 at a time, never ended. Each call is now carried out or refused.
    let tiny = 5e-324;
    let pos = [DVec2::new(0.0, 0.0), DVec2::new(0.0, 10.0), DVec2::new(0.0, -3.0)];
    let vel = [DVec2::new(1.0, 0.0); 3];
    let points = [DVec2::ZERO, DVec2::new(0.0, 10.0)];
    for name in ["gaussian", "heaviside"] {
        for (width, w) in [(tiny, tiny), (tiny, 1.0), (1.0, tiny), (1e-300, 1e-310)] {
            let Ok(kernel) = Kernel::new(name, w, None) else { continue };
            let start = std::time::Instant::now();
            let density = cg::density_at(width, &pos, &[1.0; 3], 1, &points, &kernel);
            let kinetic = cg::kinetic_stress_at(width, &pos, &vel, &[1.0; 3], &points, &kernel);
            assert!(start.elapsed().as_secs_f64() < 5.0, "{name}, width {width:e}, w {w:e}: too slow");
            for r in [density.map(|_| ()), kinetic.map(|_| ())] {
                if let Err(e) = r {
                    assert!(e.to_string().contains("periodic widths"), "{e}");
                }
            }
        }
    }
}
