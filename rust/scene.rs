//! What a scene contains: the periodic box, gravity, the contact law and the disks.
//! A `Scene` is plain data, validated once; a `Simulation` is built from it and
//! chooses, from what the scene contains, which kernels it needs (no friction: no
//! history and no torques; no gravity: nothing added for it).

use crate::error::Result;
use crate::invalid;

/// Gravity `g` of a scene that does not name one: the paper's, in units `<m> = g = R_max = 1`.
pub const DEFAULT_GRAVITY: f64 = 1.0;
/// Areal density of a scene that does not name one.
pub const DEFAULT_DENSITY: f64 = 1.0;

/// The mass of a disk of radius `r` at areal density `density`: `ρ π R²` (the one
/// place this is computed; evaluated as `(ρ π) (R R)`, the order NumPy's
/// `density * np.pi * r**2` has, so either side gives the same bits).
#[inline]
pub fn disk_mass(density: f64, r: f64) -> f64 {
    density * std::f64::consts::PI * (r * r)
}

/// Parameters of the linear Cundall–Strack contact law (normal spring and dashpot, tangential spring with Coulomb sliding).
#[derive(Clone, Debug, PartialEq)]
pub struct ContactParams {
    /// Normal spring stiffness `k_n`.
    pub kn: f64,
    /// Tangential spring stiffness `k_t`.
    pub kt: f64,
    /// Coulomb friction coefficient (static = dynamic).
    pub mu: f64,
    /// Coulomb coefficient of contacts between a free and a fixed disk (a floor or
    /// wall of another material); `None`: `mu`.
    pub mu_fixed: Option<f64>,
    /// Normal dashpot as a fraction of critical, per pair: `γ_n = 2 ζ sqrt(k_n m_eff)`.
    pub damping_ratio: f64,
    /// Clamp the normal force at zero (no attraction from the dashpot).
    pub clamp_normal: bool,
}

impl Default for ContactParams {
    /// The paper's values in units `<m> = g = R_max = 1`.
    fn default() -> Self {
        Self { kn: 1.5e4, kt: 0.75e4, mu: 0.5, mu_fixed: None, damping_ratio: 1.0, clamp_normal: false }
    }
}

impl ContactParams {
    /// True when the tangential spring can carry force: the scene then keeps
    /// contact history and torques.
    pub fn frictional(&self) -> bool {
        (self.mu > 0.0 || self.mu_of_fixed() > 0.0) && self.kt > 0.0
    }

    /// The Coulomb coefficient of contacts with a fixed disk.
    pub fn mu_of_fixed(&self) -> f64 {
        self.mu_fixed.unwrap_or(self.mu)
    }

    pub fn validate(&self) -> Result<()> {
        check_nonneg("kn", self.kn)?;
        if self.kn == 0.0 {
            return Err(invalid!("kn = 0: the normal stiffness must be > 0"));
        }
        check_nonneg("kt", self.kt)?;
        check_nonneg("mu", self.mu)?;
        if let Some(m) = self.mu_fixed {
            check_nonneg("mu_fixed", m)?;
        }
        check_nonneg("damping_ratio", self.damping_ratio)?;
        Ok(())
    }
}

fn check_nonneg(name: &str, v: f64) -> Result<()> {
    if !v.is_finite() || v < 0.0 {
        return Err(invalid!("{name} = {v}: must be a finite number >= 0"));
    }
    Ok(())
}

/// Checks that no pair of disks can touch through two periodic images at once:
/// the minimum image gives a pair one separation, so the width must be at least
/// `2 (R_a + R_b)` for the largest free disk `a` and the largest other disk `b`
/// (two fixed disks never interact). A narrower box would silently drop one of the
/// two contacts.
pub fn check_width(width: f64, radius: &[f64], fixed: &[bool]) -> Result<()> {
    let Some(a) = (0..radius.len()).filter(|&k| !fixed[k]).max_by(|&p, &q| radius[p].total_cmp(&radius[q])) else {
        return Ok(());
    };
    let Some(b) = (0..radius.len()).filter(|&k| k != a).max_by(|&p, &q| radius[p].total_cmp(&radius[q])) else {
        return Ok(());
    };
    let need = 2.0 * (radius[a] + radius[b]);
    if width < need {
        return Err(invalid!(
            "width = {width}: disks {a} and {b} (radii {} and {}) could touch through two periodic images at once; \
             the periodic width must be at least 2 (R_a + R_b) = {need}",
            radius[a],
            radius[b]
        ));
    }
    Ok(())
}

/// A scene: box, gravity, contact law, disks. Lengths, masses and forces are in
/// the user's units; the paper uses `<m> = g = R_max = 1`.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Periodic width in x.
    pub width: f64,
    /// Gravity `g` along −z (0 switches it off).
    pub gravity: f64,
    /// Areal density used when a disk's mass is not given: `m = ρ π R²`.
    pub density: f64,
    pub contact: ContactParams,
    pub x: Vec<f64>,
    pub z: Vec<f64>,
    pub radius: Vec<f64>,
    pub mass: Vec<f64>,
    pub fixed: Vec<bool>,
}

impl Scene {
    pub fn new(width: f64, gravity: f64, density: f64, contact: ContactParams) -> Result<Self> {
        if !width.is_finite() || width <= 0.0 {
            return Err(invalid!("width = {width}: the periodic width must be a finite number > 0"));
        }
        if !gravity.is_finite() {
            return Err(invalid!("gravity = {gravity}: must be finite (0 switches gravity off)"));
        }
        if !density.is_finite() || density <= 0.0 {
            return Err(invalid!("density = {density}: must be a finite number > 0"));
        }
        contact.validate()?;
        Ok(Self { width, gravity, density, contact, x: vec![], z: vec![], radius: vec![], mass: vec![], fixed: vec![] })
    }

    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Adds disks; `mass = None` gives `ρ π R²`. Returns the index of the first new
    /// disk. Nothing is added when any value is rejected.
    pub fn add_disks(
        &mut self,
        x: &[f64],
        z: &[f64],
        radius: &[f64],
        mass: Option<&[f64]>,
        fixed: &[bool],
    ) -> Result<usize> {
        let n = x.len();
        if z.len() != n || radius.len() != n || fixed.len() != n || mass.is_some_and(|m| m.len() != n) {
            return Err(invalid!(
                "x, z, radius, mass and fixed must have the same length (got x: {}, z: {}, radius: {}, mass: {}, fixed: {})",
                n,
                z.len(),
                radius.len(),
                mass.map_or(n, |m| m.len()),
                fixed.len()
            ));
        }
        for k in 0..n {
            let id = self.len() + k;
            if !x[k].is_finite() || !z[k].is_finite() {
                return Err(invalid!("disk {id}: position ({}, {}) must be finite", x[k], z[k]));
            }
            // Beyond 2^52 widths the wrap into [0, width) overflows or loses every digit.
            let widths = x[k].abs() / self.width;
            if widths.is_nan() || widths >= 4.5e15 {
                return Err(invalid!(
                    "disk {id}: x = {}: more than 2^52 periodic widths ({}) from the origin; \
                     it cannot be wrapped into the box",
                    x[k],
                    self.width
                ));
            }
            if !radius[k].is_finite() || radius[k] <= 0.0 {
                return Err(invalid!("disk {id}: radius = {}: must be a finite number > 0", radius[k]));
            }
            if 2.0 * radius[k] >= self.width {
                return Err(invalid!(
                    "disk {id}: diameter {} is not smaller than the periodic width {}",
                    2.0 * radius[k],
                    self.width
                ));
            }
            if let Some(m) = mass {
                if !m[k].is_finite() || m[k] <= 0.0 {
                    return Err(invalid!("disk {id}: mass = {}: must be a finite number > 0", m[k]));
                }
            }
        }
        let first = self.len();
        self.x.extend_from_slice(x);
        self.z.extend_from_slice(z);
        self.radius.extend_from_slice(radius);
        match mass {
            Some(m) => self.mass.extend_from_slice(m),
            None => self.mass.extend(radius.iter().map(|&r| disk_mass(self.density, r))),
        }
        self.fixed.extend_from_slice(fixed);
        Ok(first)
    }
}
