//! The contact law and the integrator checked from outside, against quantities the
//! test computes itself: the history of a contact that opens while its pair stays
//! in the neighbour list, the torques of a frictional pair of free disks and what
//! their lever arms do to the angular momentum, the contact time and the default
//! step from the masses, and the convergence order of the normal dashpot.

mod common;

use glam::DVec2;
use granrs::{ContactParams, Options, Scene, Simulation};
use std::f64::consts::PI;

fn params(mu: f64, zeta: f64) -> ContactParams {
    ContactParams { mu, damping_ratio: zeta, ..ContactParams::default() }
}

/// The history of pair (i, j) as the neighbour list holds it; `None`: not listed.
fn listed_xi(sim: &Simulation, i: u32, j: u32) -> Option<f64> {
    sim.pairs_history().iter().find(|h| h.0 == i && h.1 == j).map(|h| h.2)
}

// ----- history: cleared when the contact opens, rebuilt from zero when it closes ------

/// Two free disks (radius 0.5), no gravity, overlapping by `overlap` along x, disk 1
/// sliding past disk 0 along z without slipping (μ large: the spring loads fully).
fn shearing_pair(overlap: f64) -> Simulation {
    let mut s = Scene::new(40.0, 0.0, 1.0, params(100.0, 0.0)).unwrap();
    s.add_disks(&[10.0, 11.0 - overlap], &[5.0, 5.0], &[0.5, 0.5], None, &[false, false]).unwrap();
    let mut sim = Simulation::new(&s, Options::default()).unwrap();
    sim.set_velocities(&[DVec2::new(0.0, -0.5), DVec2::new(0.0, 0.5)]).unwrap();
    sim
}

#[test]
fn history_is_cleared_when_a_listed_pair_opens_and_restarts_from_zero_when_it_closes() {
    let mut sim = shearing_pair(2e-3);
    sim.run(20).unwrap();
    let xi_loaded = listed_xi(&sim, 0, 1).unwrap();
    let c = sim.contacts();
    assert_eq!(c.len(), 1);
    // The spring carries real force: a stale history would be visible.
    assert!(xi_loaded.abs() > 1e-3 && !c[0].sliding, "ξ {xi_loaded}, {c:?}");
    let rebuilds = sim.rebuild_count();

    // Open the contact in one step (separating speed × Δt > the overlap) so that the
    // spring does not unload through the Coulomb bound on the way: the history is
    // still large when the disks part.
    let v = sim.velocities().to_vec();
    let sep = 4e-3 / sim.dt();
    sim.set_velocities(&[v[0] - DVec2::new(0.5 * sep, 0.0), v[1] + DVec2::new(0.5 * sep, 0.0)]).unwrap();
    sim.run(1).unwrap();
    assert!(sim.contacts().is_empty(), "the contact should have opened");
    // Open but listed: the gap (2e−3) is far inside the skin (0.1 <d>), no rebuild ran.
    assert_eq!(sim.rebuild_count(), rebuilds, "the pair must stay in the same list");
    assert_eq!(listed_xi(&sim, 0, 1), Some(0.0), "an open contact keeps no spring");

    // Close it again from the open state, and compare with a fresh simulation started
    // from the same open state (which has no history by construction): the re-closed
    // contact must evolve bit for bit like a new one, i.e. from ξ = 0.
    // The gap is 2e−3 after the opening step; approach at 0.8e−3 per step, so that
    // the disks touch again inside the third step (never exactly at a step's end).
    let v = sim.velocities().to_vec();
    let approach = 0.5 * (sep + 0.8e-3 / sim.dt());
    let back = [v[0] + DVec2::new(approach, 0.0), v[1] - DVec2::new(approach, 0.0)];
    sim.set_velocities(&back).unwrap();
    let mut fresh = {
        let mut s = Scene::new(40.0, 0.0, 1.0, params(100.0, 0.0)).unwrap();
        let p = sim.positions();
        s.add_disks(&[p[0].x, p[1].x], &[p[0].y, p[1].y], &[0.5, 0.5], None, &[false, false]).unwrap();
        let mut f = Simulation::new(&s, Options::default()).unwrap();
        f.set_velocities(&back).unwrap();
        f.set_omega(&sim.omega()).unwrap();
        f
    };
    assert_eq!(fresh.dt(), sim.dt());
    for _ in 0..6 {
        sim.run(1).unwrap();
        fresh.run(1).unwrap();
    }
    let (a, b) = (sim.contacts(), fresh.contacts());
    assert_eq!(a.len(), 1, "the contact should have closed again");
    assert_eq!(a, b, "a re-closed contact must start from zero history");
    assert_eq!(sim.positions(), fresh.positions());
    assert_eq!(sim.velocities(), fresh.velocities());
    assert_eq!(sim.omega(), fresh.omega());
    assert_eq!(sim.rebuild_count(), rebuilds, "still the same list");
    // And it has built up less than a step's worth of the old spring per step in contact.
    let xi_new = listed_xi(&sim, 0, 1).unwrap();
    assert!(xi_new.abs() < 0.1 * xi_loaded.abs(), "ξ {xi_new} after re-closing vs {xi_loaded} before");
}

// ----- torques of a frictional pair of free disks and the angular momentum ------------

/// Two free disks of different radii, no gravity, touching obliquely and rubbing
/// (relative tangential velocity and spins), far from the seam. Undamped, so that the
/// normal force is a function of the positions alone and the contact table (made from
/// the state after a step) sees the same Coulomb bound as the step did.
fn rubbing_pair(mu: f64) -> Simulation {
    let (ri, rj) = (0.7, 0.4);
    let mut s = Scene::new(1000.0, 0.0, 1.0, params(mu, 0.0)).unwrap();
    let d = ri + rj - 5e-3;
    let a: f64 = 0.6; // direction of r_ij = r_i − r_j
    s.add_disks(&[400.0 + d * a.cos(), 400.0], &[3.0 + d * a.sin(), 3.0], &[ri, rj], None, &[false, false]).unwrap();
    let mut sim = Simulation::new(&s, Options::default()).unwrap();
    sim.set_velocities(&[DVec2::new(0.3, -0.4), DVec2::new(-0.2, 0.5)]).unwrap();
    sim.set_omega(&[1.5, -2.0]).unwrap();
    sim
}

#[test]
fn torques_of_a_frictional_free_pair_are_minus_r_ft_on_both_disks() {
    for mu in [100.0, 0.05] {
        let mut sim = rubbing_pair(mu);
        let mut saw_sliding = false;
        for _ in 0..5 {
            sim.run(2).unwrap();
            // The contact as the state stands, and the net torques of the last force
            // evaluation: with no other contact and no external torque, the torques
            // are the contact's alone.
            let c = sim.contacts();
            assert_eq!(c.len(), 1);
            let c = c[0];
            saw_sliding |= c.sliding;
            let tau = sim.net_torques().unwrap().to_vec();
            let (ri, rj) = (sim.radius()[0], sim.radius()[1]);
            assert!(c.ft.abs() > 1e-3, "the pair should carry tangential force ({})", c.ft);
            // F_t as the contact table gives it from the state after the step (ξ, which
            // the step left at −F_t/k_t when sliding, and the Coulomb bound of the
            // undamped normal force), against the torques the step applied.
            let tol = 1e-12 * c.ft.abs();
            assert!((tau[0] + ri * c.ft).abs() < tol, "τ_i {} vs −R_i F_t {}", tau[0], -ri * c.ft);
            assert!((tau[1] + rj * c.ft).abs() < tol, "τ_j {} vs −R_j F_t {}", tau[1], -rj * c.ft);
            // Same sign, in the ratio of the radii.
            assert!(tau[0] * tau[1] > 0.0, "torques must have the same sign: {tau:?}");
            assert!((tau[0] / tau[1] - ri / rj).abs() < 1e-14 * ri / rj, "{tau:?}");
            // Forces are equal and opposite: the pair force on i is f, on j −f.
            let f = sim.net_forces().unwrap().to_vec();
            assert!((f[0] + f[1]).length() < 1e-15 * f[0].length(), "{f:?}");
        }
        assert_eq!(saw_sliding, mu < 1.0, "μ {mu}: the small μ should slide, the large one stick");
    }
}

#[test]
fn the_lever_arms_change_angular_momentum_by_minus_overlap_times_ft() {
    // With f = F_n n + F_t t on i (−f on j) and torques τ_i = −R_i F_t, τ_j = −R_j F_t,
    // the pair changes the total angular momentum about the origin at the rate
    //   r_i × f + r_j × (−f) + τ_i + τ_j = r_ij × f − (R_i + R_j) F_t
    //                                    = d F_t − (R_i + R_j) F_t = −δ F_t
    // (r_ij = d n, n × t = 1): the lever arms are the radii, not the distances to the
    // contact point (R_i − δ/2 would conserve it), so L is conserved only up to the
    // overlap, by −Σ δ F_t. Velocity Verlet makes the change over one step exactly
    // the trapezoid Δt (G(t) + G(t + Δt))/2 of that rate G: the orbital part because
    // r(t+Δt) − r(t) is parallel to the half-step velocity, the spin part because the
    // two half-kicks use τ(t) and τ(t + Δt). The test sums that trapezoid over a
    // rubbing contact (the contact's δ and F_t from the state after each step).
    let mut sim = rubbing_pair(100.0);
    let dt = sim.dt();
    let rate = |s: &Simulation| -> f64 { s.contacts().iter().map(|c| -c.overlap * c.ft).sum() };
    let l0 = common::angular_momentum(&sim);
    sim.run(1).unwrap(); // the first step evaluates the forces of the state as given
    let (mut predicted, mut g_prev) = (0.0, rate(&sim));
    let l1 = common::angular_momentum(&sim);
    for _ in 0..200 {
        sim.run(1).unwrap();
        let g = rate(&sim);
        predicted += 0.5 * dt * (g_prev + g);
        g_prev = g;
    }
    let change = common::angular_momentum(&sim) - l1;
    // Rounding: L ≈ m |r| |v| ≈ 400 per disk, so its ulp is ~6e−14; 200 steps of a few
    // roundings each stay below 1e−10. The change itself is ~1e−4: a real effect,
    // 1e6 times the rounding, and a contact-point lever arm would make it 0.
    assert!(predicted.abs() > 1e-6, "the test needs a measurable change ({predicted})");
    assert!((change - predicted).abs() < 1e-10, "ΔL {change} vs trapezoid of −δ F_t {predicted}");
    assert!((l1 - l0).abs() < 1e-3, "first step: {l0} -> {l1}");
}

// ----- the contact time and the default step, from the masses -------------------------

#[test]
fn contact_time_and_default_step_follow_from_the_two_lightest_free_masses() {
    // t_c = π sqrt(m_eff,min / k_n), m_eff = m_i m_j/(m_i + m_j) for two free disks and
    // the free disk's mass against a fixed one (infinitely heavy), minimised over the
    // pairs that could touch: the two lightest free disks, or the only free disk.
    // Masses from ρ π R² (ρ = 2.5 here), or given.
    let rho = 2.5;
    let kn = 3e4;
    let p = ContactParams { kn, kt: 0.5 * kn, ..params(0.5, 1.0) };
    let radii = [0.9, 0.35, 0.6, 0.3, 1.0];
    let fixed = [false, false, false, true, true]; // the smallest disk is fixed: it must not count
    let x = [1.0, 4.0, 7.0, 10.0, 13.0];
    let mut s = Scene::new(30.0, 1.0, rho, p.clone()).unwrap();
    s.add_disks(&x, &[2.0; 5], &radii, None, &fixed).unwrap();
    let sim = Simulation::new(&s, Options::default()).unwrap();
    let m = |r: f64| rho * PI * r * r;
    let mass = sim.mass();
    for (k, (&mk, &r)) in mass.iter().zip(&radii).enumerate() {
        assert!((mk - m(r)).abs() <= 1e-15 * m(r), "mass of disk {k}");
    }
    let (m1, m2) = (m(0.35), m(0.6));
    let tc = PI * (m1 * m2 / (m1 + m2) / kn).sqrt();
    assert!((sim.contact_time() - tc).abs() <= 1e-15 * tc, "t_c {} vs {tc}", sim.contact_time());
    assert!((sim.dt() - tc / 50.0).abs() <= 1e-15 * tc / 50.0, "dt {} vs t_c/50 {}", sim.dt(), tc / 50.0);

    // Given masses (not ρπR²): the lightest free disk by mass, not by radius.
    let mut s = Scene::new(30.0, 1.0, rho, p.clone()).unwrap();
    let masses = [0.2, 5.0, 0.7, 0.01, 9.0];
    s.add_disks(&x, &[2.0; 5], &radii, Some(&masses), &fixed).unwrap();
    let sim = Simulation::new(&s, Options::default()).unwrap();
    let tc = PI * (0.2 * 0.7 / 0.9 / kn).sqrt();
    assert!((sim.contact_time() - tc).abs() <= 1e-15 * tc, "t_c {} vs {tc}", sim.contact_time());
    assert!((sim.dt() - tc / 50.0).abs() <= 1e-15 * tc / 50.0);

    // One free disk: it can only touch fixed disks, m_eff = its mass.
    let mut s = Scene::new(30.0, 1.0, rho, p).unwrap();
    s.add_disks(&x[..3], &[2.0; 3], &radii[..3], None, &[true, false, true]).unwrap();
    let sim = Simulation::new(&s, Options::default()).unwrap();
    let tc = PI * (m(0.35) / kn).sqrt();
    assert!((sim.contact_time() - tc).abs() <= 1e-15 * tc, "t_c {} vs {tc}", sim.contact_time());
    assert!((sim.dt() - tc / 50.0).abs() <= 1e-15 * tc / 50.0);
}

// ----- the normal dashpot is second order ---------------------------------------------

/// Relative coordinate of a pressed pair: two free disks of radius 0.5 pushed together
/// by opposite loads `f`, released from `x0` beyond their static overlap at rest.
/// Frictionless, no gravity: a damped linear oscillator of mass m/2 that stays in
/// contact (x0 is a fifth of the static overlap), so that no contact opens or closes
/// inside a step (that error is first order whatever the dashpot).
fn pressed_pair_gap(zeta: f64, steps_per_tc: f64, t_end_tc: f64) -> (f64, f64) {
    let f = 20.0;
    let mut s = Scene::new(20.0, 0.0, 1.0, params(0.0, zeta)).unwrap();
    let static_overlap = f / s.contact.kn;
    let x0 = 0.2 * static_overlap;
    let d0 = 1.0 - static_overlap + x0;
    s.add_disks(&[5.0, 5.0 + d0], &[1.0, 1.0], &[0.5, 0.5], None, &[false, false]).unwrap();
    let mut sim = Simulation::new(&s, Options::default()).unwrap();
    let tc = sim.contact_time();
    let n = (t_end_tc * steps_per_tc).round() as u64;
    sim.set_dt(t_end_tc * tc / n as f64, false).unwrap();
    sim.apply_force(&[0, 1], &[DVec2::new(f, 0.0), DVec2::new(-f, 0.0)], 0.0).unwrap();
    sim.run(n).unwrap();
    assert_eq!(sim.contacts().len(), 1, "the pair must stay in contact");
    let x = (sim.positions()[1].x - sim.positions()[0].x) - (1.0 - static_overlap);
    // Exact: x(t) = x0 e^{−ζ ω t} (cos ω_d t + ζ/sqrt(1 − ζ²) sin ω_d t), ω = π / t_c.
    let w = PI / tc;
    let wd = w * (1.0 - zeta * zeta).sqrt();
    let t = sim.time();
    let exact = x0 * (-zeta * w * t).exp() * ((wd * t).cos() + zeta / (1.0 - zeta * zeta).sqrt() * (wd * t).sin());
    (x - exact, x0)
}

/// The same oscillator, integrated here with velocity Verlet and a dashpot on the
/// half-step velocity (LAMMPS' choice): the scheme the test must reject.
fn half_step_dashpot_error(zeta: f64, steps_per_tc: f64, t_end_tc: f64) -> f64 {
    let (m, kn) = (PI * 0.25 / 2.0, 1.5e4);
    let w = (kn / m).sqrt();
    let tc = PI / w;
    let gamma = 2.0 * zeta * (kn * m).sqrt();
    let n = (t_end_tc * steps_per_tc).round() as u64;
    let dt = t_end_tc * tc / n as f64;
    let x0 = 1.0;
    let (mut x, mut v) = (x0, 0.0);
    let mut a = -kn * x / m;
    for _ in 0..n {
        let vh = v + 0.5 * dt * a;
        x += dt * vh;
        a = (-kn * x - gamma * vh) / m;
        v = vh + 0.5 * dt * a;
    }
    let wd = w * (1.0 - zeta * zeta).sqrt();
    let t = n as f64 * dt;
    let exact = x0 * (-zeta * w * t).exp() * ((wd * t).cos() + zeta / (1.0 - zeta * zeta).sqrt() * (wd * t).sin());
    (x - exact) / x0
}

#[test]
fn the_normal_dashpot_converges_at_second_order() {
    // Error of the damped oscillation at t = 2.5 t_c against the exact solution, for
    // Δt = t_c/50 … t_c/800: each halving of Δt must divide it by about 4 (observed
    // order between 1.8 and 2.2). A half-step dashpot has a first-order error
    // ζ ω Δt/2 in its damping rate: the same measure gives an order near 1, which the
    // test checks too, so the bound does discriminate.
    for zeta in [0.2, 0.5] {
        let (t_end, spt) = (2.5, [50.0, 100.0, 200.0, 400.0, 800.0]);
        let errs: Vec<f64> = spt
            .iter()
            .map(|&n| {
                let (e, x0) = pressed_pair_gap(zeta, n, t_end);
                (e / x0).abs()
            })
            .collect();
        let half: Vec<f64> = spt.iter().map(|&n| half_step_dashpot_error(zeta, n, t_end).abs()).collect();
        for k in 1..spt.len() {
            let order = (errs[k - 1] / errs[k]).log2();
            let order_half = (half[k - 1] / half[k]).log2();
            eprintln!(
                "ζ {zeta}: dt = t_c/{}: error {:.3e}, order {order:.3}; half-step dashpot {:.3e}, order {order_half:.3}",
                spt[k], errs[k], half[k]
            );
            assert!((1.8..2.2).contains(&order), "ζ {zeta}, t_c/{}: order {order} ({errs:?})", spt[k]);
            assert!((0.8..1.3).contains(&order_half), "ζ {zeta}: the half-step reference should be first order");
        }
        // At the default step the predicted-velocity dashpot is also far more accurate.
        assert!(errs[1] < 0.2 * half[1], "ζ {zeta}: {} vs half-step {}", errs[1], half[1]);
    }
}

// ----- the energy balance of a run counts the loads' work ------------------------------

#[test]
fn the_energy_balance_counts_the_work_of_the_loads() {
    // A free disk, no gravity, pushed from rest by a load ramped over 2 time units
    // and then held, run in chunks of 1, 7 and 997 steps: its kinetic energy comes
    // from the load's work alone. Were the work left out of the balance, every
    // chunk would look like energy from nowhere (gain = the whole kinetic energy,
    // above the allowed quarter of it) and fail.
    for chunk in [1u64, 7, 997] {
        let mut s = Scene::new(200.0, 0.0, 1.0, params(0.5, 1.0)).unwrap();
        s.add_disks(&[10.0, 150.0], &[0.0, 0.0], &[0.5, 0.5], None, &[false, true]).unwrap();
        let mut sim = Simulation::new(&s, Options::default()).unwrap();
        sim.apply_force(&[0], &[DVec2::new(3.0, -1.0)], 2.0).unwrap();
        let steps = (4.0 / sim.dt()) as u64;
        let mut done = 0;
        while done < steps {
            let n = chunk.min(steps - done);
            sim.run(n).unwrap_or_else(|e| panic!("chunks of {chunk}: {e}"));
            done += n;
        }
        // All of the load's work is kinetic energy now. Held, the load does F·Δr;
        // during the ramp (F t/T, from rest) it does F²T²/8m while the disk moves
        // F T²/6m along F: 3/4 of F·Δr. So KE = F·Δr − F·Δr_ramp/4.
        let m = PI * 0.25;
        let f = DVec2::new(3.0, -1.0);
        let work = f.dot(sim.positions()[0] - DVec2::new(10.0, 0.0)) - 0.25 * f.length_squared() * 4.0 / (6.0 * m);
        let ke = sim.kinetic_energy();
        assert!(ke > 1.0);
        // The integrator's error on the ramp's work is O(Δt/T) ~ 1e−4.
        assert!((ke - work).abs() < 1e-3 * ke, "chunks of {chunk}: KE {ke}, work {work}");
    }
}
