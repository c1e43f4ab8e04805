//! Raw-array entry points of the coarse graining (`granrs.cg` wraps them).
//!
//! Arrays in: contiguous float64 (N, 2) positions, (N,) radii, (N,) bool `fixed`,
//! (M,) int64 contact indices `i`, `j` and (M, 2) forces by `j` on `i`. Every call
//! releases the GIL while it computes. Results are handed to NumPy without a copy.

use glam::DVec2;
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use super::{slice, to_py, vec2_in, vec2_out};
use crate::cg::{self, Boundary, Contacts, Kernel, KernelKind};

fn indices(a: &PyReadonlyArray1<'_, i64>, name: &str) -> PyResult<Vec<usize>> {
    slice(a, name)?
        .iter()
        .enumerate()
        .map(|(k, &v)| {
            usize::try_from(v).map_err(|_| PyValueError::new_err(format!("{name}[{k}] = {v}: indices must be >= 0")))
        })
        .collect()
}

fn tensor_out<'py>(py: Python<'py>, v: Vec<[f64; 4]>) -> Bound<'py, PyArray3<f64>> {
    let n = v.len();
    let flat: Vec<f64> = v.into_iter().flatten().collect();
    Array3::from_shape_vec((n, 2, 2), flat).expect("shape").into_pyarray(py)
}

/// Contact arrays held as owned core types, so the GIL can be released.
struct OwnedContacts {
    width: f64,
    positions: Vec<DVec2>,
    radius: Vec<f64>,
    fixed: Vec<bool>,
    i: Vec<usize>,
    j: Vec<usize>,
    force: Vec<DVec2>,
}

impl OwnedContacts {
    fn new(
        width: f64,
        positions: &PyReadonlyArray2<'_, f64>,
        radius: &PyReadonlyArray1<'_, f64>,
        fixed: &PyReadonlyArray1<'_, bool>,
        i: &PyReadonlyArray1<'_, i64>,
        j: &PyReadonlyArray1<'_, i64>,
        force: &PyReadonlyArray2<'_, f64>,
    ) -> PyResult<Self> {
        Ok(Self {
            width,
            positions: vec2_in(positions, "positions")?,
            radius: slice(radius, "radius")?.to_vec(),
            fixed: slice(fixed, "fixed")?.to_vec(),
            i: indices(i, "i")?,
            j: indices(j, "j")?,
            force: vec2_in(force, "force")?,
        })
    }
    fn view(&self) -> Contacts<'_> {
        Contacts {
            width: self.width,
            positions: &self.positions,
            radius: &self.radius,
            fixed: &self.fixed,
            i: &self.i,
            j: &self.j,
            force: &self.force,
        }
    }
}

/// Floor stress `-Σ f_z K^(derivative)(x - x_i)` (periodic); shape (len(w), len(x)).
#[pyfunction]
#[pyo3(signature = (x_floor, fz, width, x, w, kernel="gaussian", cutoff=None, derivative=0, threads=None))]
#[allow(clippy::too_many_arguments)]
fn cg_floor_stress<'py>(
    py: Python<'py>,
    x_floor: PyReadonlyArray1<'py, f64>,
    fz: PyReadonlyArray1<'py, f64>,
    width: f64,
    x: PyReadonlyArray1<'py, f64>,
    w: PyReadonlyArray1<'py, f64>,
    kernel: &str,
    cutoff: Option<f64>,
    derivative: u8,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let kind = KernelKind::parse(kernel).map_err(to_py)?;
    let kernels =
        slice(&w, "w")?.iter().map(|&w| kind.floor(w, cutoff)).collect::<crate::Result<Vec<_>>>().map_err(to_py)?;
    let (xf, f, xs) = (slice(&x_floor, "x_floor")?, slice(&fz, "fz")?, slice(&x, "x")?);
    let nx = xs.len();
    let out = py
        .detach(|| cg::with_threads(threads, || cg::floor_stress(xf, f, width, xs, &kernels, derivative)))
        .and_then(|r| r)
        .map_err(to_py)?;
    Ok(Array2::from_shape_vec((kernels.len(), nx), out).expect("shape").into_pyarray(py))
}

/// The bonds of Eq. (1): (a, b, force) arrays of shape (S, 2) each.
#[pyfunction]
#[pyo3(signature = (width, positions, radius, fixed, i, j, force, boundary="contact"))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn cg_segments<'py>(
    py: Python<'py>,
    width: f64,
    positions: PyReadonlyArray2<'py, f64>,
    radius: PyReadonlyArray1<'py, f64>,
    fixed: PyReadonlyArray1<'py, bool>,
    i: PyReadonlyArray1<'py, i64>,
    j: PyReadonlyArray1<'py, i64>,
    force: PyReadonlyArray2<'py, f64>,
    boundary: &str,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
    let b = Boundary::parse(boundary).map_err(to_py)?;
    let c = OwnedContacts::new(width, &positions, &radius, &fixed, &i, &j, &force)?;
    let segs = cg::contact_segments(&c.view(), b).map_err(to_py)?;
    let a: Vec<DVec2> = segs.iter().map(|s| s.a).collect();
    let bb: Vec<DVec2> = segs.iter().map(|s| s.b).collect();
    let f: Vec<DVec2> = segs.iter().map(|s| s.force).collect();
    Ok((vec2_out(py, &a), vec2_out(py, &bb), vec2_out(py, &f)))
}

/// Eq. (1) contact stress at points; shape (P, 2, 2), sigma[p, a, b] with a, b in (x, z).
#[pyfunction]
#[pyo3(signature = (width, positions, radius, fixed, i, j, force, points, w, kernel="gaussian",
                    cutoff=None, boundary="contact", threads=None, cull=true))]
#[allow(clippy::too_many_arguments)]
fn cg_stress<'py>(
    py: Python<'py>,
    width: f64,
    positions: PyReadonlyArray2<'py, f64>,
    radius: PyReadonlyArray1<'py, f64>,
    fixed: PyReadonlyArray1<'py, bool>,
    i: PyReadonlyArray1<'py, i64>,
    j: PyReadonlyArray1<'py, i64>,
    force: PyReadonlyArray2<'py, f64>,
    points: PyReadonlyArray2<'py, f64>,
    w: f64,
    kernel: &str,
    cutoff: Option<f64>,
    boundary: &str,
    threads: Option<usize>,
    cull: bool,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let k = Kernel::new(kernel, w, cutoff).map_err(to_py)?;
    let b = Boundary::parse(boundary).map_err(to_py)?;
    let c = OwnedContacts::new(width, &positions, &radius, &fixed, &i, &j, &force)?;
    let pts = vec2_in(&points, "points")?;
    let out = py
        .detach(|| {
            cg::with_threads(threads, || {
                let segs = cg::contact_segments(&c.view(), b)?;
                cg::stress_at_with(&segs, width, &pts, &k, cull)
            })
        })
        .and_then(|r| r)
        .map_err(to_py)?;
    Ok(tensor_out(py, out))
}

/// CG densities `Σ values_i φ(r - r_i)`; values (N, k) -> result (P, k).
#[pyfunction]
#[pyo3(signature = (width, positions, values, points, w, kernel="gaussian", cutoff=None, threads=None))]
#[allow(clippy::too_many_arguments)]
fn cg_density<'py>(
    py: Python<'py>,
    width: f64,
    positions: PyReadonlyArray2<'py, f64>,
    values: PyReadonlyArray2<'py, f64>,
    points: PyReadonlyArray2<'py, f64>,
    w: f64,
    kernel: &str,
    cutoff: Option<f64>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let k = Kernel::new(kernel, w, cutoff).map_err(to_py)?;
    let pos = vec2_in(&positions, "positions")?;
    let v = values.as_array();
    let ncomp = v.ncols();
    if v.nrows() != pos.len() {
        return Err(PyValueError::new_err(format!(
            "values: expected {} rows (one per position), got shape {:?}",
            pos.len(),
            v.shape()
        )));
    }
    let vals: Vec<f64> = v.iter().copied().collect();
    let pts = vec2_in(&points, "points")?;
    let out = py
        .detach(|| cg::with_threads(threads, || cg::density_at(width, &pos, &vals, ncomp, &pts, &k)))
        .and_then(|r| r)
        .map_err(to_py)?;
    Ok(Array2::from_shape_vec((pts.len(), ncomp), out).expect("shape").into_pyarray(py))
}

/// Kinetic stress `Σ m v'v' φ` (compressive positive); shape (P, 2, 2).
#[pyfunction]
#[pyo3(signature = (width, positions, velocities, mass, points, w, kernel="gaussian", cutoff=None, threads=None))]
#[allow(clippy::too_many_arguments)]
fn cg_kinetic_stress<'py>(
    py: Python<'py>,
    width: f64,
    positions: PyReadonlyArray2<'py, f64>,
    velocities: PyReadonlyArray2<'py, f64>,
    mass: PyReadonlyArray1<'py, f64>,
    points: PyReadonlyArray2<'py, f64>,
    w: f64,
    kernel: &str,
    cutoff: Option<f64>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let k = Kernel::new(kernel, w, cutoff).map_err(to_py)?;
    let pos = vec2_in(&positions, "positions")?;
    let vel = vec2_in(&velocities, "velocities")?;
    let m = slice(&mass, "mass")?.to_vec();
    let pts = vec2_in(&points, "points")?;
    let out = py
        .detach(|| cg::with_threads(threads, || cg::kinetic_stress_at(width, &pos, &vel, &m, &pts, &k)))
        .and_then(|r| r)
        .map_err(to_py)?;
    Ok(tensor_out(py, out))
}

/// `ψ(r) = ∫₀¹ φ(r − a − s (b − a)) ds` for one segment, no periodicity (for checks).
#[pyfunction]
#[pyo3(signature = (a, b, points, w, kernel="gaussian", cutoff=None))]
fn cg_line_integral<'py>(
    py: Python<'py>,
    a: (f64, f64),
    b: (f64, f64),
    points: PyReadonlyArray2<'py, f64>,
    w: f64,
    kernel: &str,
    cutoff: Option<f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let k = Kernel::new(kernel, w, cutoff).map_err(to_py)?;
    let (a, b) = (DVec2::new(a.0, a.1), DVec2::new(b.0, b.1));
    let pts = vec2_in(&points, "points")?;
    Ok(pts.iter().map(|&r| k.line_integral(a, b, r)).collect::<Vec<f64>>().into_pyarray(py))
}

/// `φ(R)` at each row of `points` (for checks).
#[pyfunction]
#[pyo3(signature = (points, w, kernel="gaussian", cutoff=None))]
fn cg_kernel<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    w: f64,
    kernel: &str,
    cutoff: Option<f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let k = Kernel::new(kernel, w, cutoff).map_err(to_py)?;
    let pts = vec2_in(&points, "points")?;
    Ok(pts.iter().map(|&r| k.point(r)).collect::<Vec<f64>>().into_pyarray(py))
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(cg_floor_stress, m)?)?;
    m.add_function(wrap_pyfunction!(cg_segments, m)?)?;
    m.add_function(wrap_pyfunction!(cg_stress, m)?)?;
    m.add_function(wrap_pyfunction!(cg_density, m)?)?;
    m.add_function(wrap_pyfunction!(cg_kinetic_stress, m)?)?;
    m.add_function(wrap_pyfunction!(cg_line_integral, m)?)?;
    m.add_function(wrap_pyfunction!(cg_kernel, m)?)?;
    Ok(())
}
