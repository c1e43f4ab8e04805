//! The periodic box: periodic in x with width `width`, open in z.
//!
//! Positions are kept wrapped into `[0, width)` after every step, so the minimum
//! image of a pair separation needs at most one shift by `±width`. This makes the
//! state (and so a saved and reloaded simulation) independent of when the
//! neighbour list was last rebuilt.

use glam::DVec2;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeriodicBox {
    pub width: f64,
    half: f64,
}

impl PeriodicBox {
    pub fn new(width: f64) -> Self {
        Self { width, half: 0.5 * width }
    }

    /// Minimum image of an x separation `dx` of two wrapped positions
    /// (`|dx| < width`).
    #[inline(always)]
    pub fn min_image_x(&self, dx: f64) -> f64 {
        // Two selects rather than `round`: the baseline x86-64 target has no
        // rounding instruction, and the branches are almost never taken.
        let dx = if dx > self.half { dx - self.width } else { dx };
        if dx < -self.half { dx + self.width } else { dx }
    }

    /// Minimum-image separation `a − b`.
    #[inline(always)]
    pub fn delta(&self, a: DVec2, b: DVec2) -> DVec2 {
        DVec2::new(self.min_image_x(a.x - b.x), a.y - b.y)
    }

    /// Wraps an x coordinate into `[0, width)` (deterministically; a tiny negative
    /// `x` may round to `width` and is then mapped to 0).
    #[inline(always)]
    pub fn wrap_x(&self, x: f64) -> f64 {
        if (0.0..self.width).contains(&x) {
            x
        } else {
            let w = x - self.width * (x / self.width).floor();
            // floor can round to exactly `width` for tiny negative x
            if w >= self.width { 0.0 } else { w }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_image_and_wrap() {
        let b = PeriodicBox::new(10.0);
        assert_eq!(b.min_image_x(9.0), -1.0);
        assert_eq!(b.min_image_x(-9.0), 1.0);
        assert_eq!(b.min_image_x(4.0), 4.0);
        assert_eq!(b.wrap_x(10.5), 0.5);
        assert_eq!(b.wrap_x(-0.5), 9.5);
        assert_eq!(b.wrap_x(3.0), 3.0);
        assert_eq!(b.wrap_x(-1e-18), 0.0);
        assert!(b.wrap_x(-1e-18) < 10.0);
    }
}
