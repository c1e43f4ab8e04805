//! The cost of a FIRE step, fused against separate passes (ignored; run by hand).

use super::tests::pile_of;
use super::*;
use crate::simulation::Options;
use std::time::Instant;

#[test]
#[ignore]
fn fire_step_cost() {
    let mut base = pile_of(60, 60, Options { threads: Some(1), ..Default::default() });
    let settle = RelaxOptions { max_steps: 20_000, ..Default::default() };
    relax(&mut base, settle).unwrap();
    let n = base.len() as f64;
    let block = 300u64;
    let (mut fused, mut separate, mut plain) = (vec![], vec![], vec![]);
    for round in 0..41 {
        let mut results = vec![];
        for &on in if round % 2 == 0 { &[true, false] } else { &[false, true] } {
            let mut sim = base.clone();
            let opts = RelaxOptions { max_steps: block, tol_force: 1e-300, tol_velocity: 1e-300, ..Default::default() };
            let mut r = Relaxer::new(&sim, opts).unwrap();
            r.fused = on;
            let t0 = Instant::now();
            while !r.advance(&mut sim, block).unwrap() {}
            let ns = t0.elapsed().as_secs_f64() * 1e9 / (block as f64 * n);
            if on {
                fused.push(ns)
            } else {
                separate.push(ns)
            }
            results.push((sim.positions(), sim.velocities(), sim.omega()));
        }
        assert!(results[0] == results[1], "fused and separate passes differ");
        let mut sim = base.clone();
        let t0 = Instant::now();
        sim.run(block).unwrap();
        plain.push(t0.elapsed().as_secs_f64() * 1e9 / (block as f64 * n));
    }
    for v in [&mut fused, &mut separate, &mut plain] {
        v.sort_by(f64::total_cmp);
    }
    for (what, k) in [("minima", 0), ("medians", fused.len() / 2)] {
        let (f, s, p) = (fused[k], separate[k], plain[k]);
        println!(
            "{} disks, ns per particle-step ({what} of {} blocks of {block} steps): FIRE fused {f:.2}, \
             FIRE separate passes {s:.2} (fused / separate {:.3}), plain run {p:.2} (FIRE fused / plain \
             {:.3}, separate / plain {:.3})",
            base.len(),
            fused.len(),
            f / s,
            f / p,
            s / p
        );
    }
}
