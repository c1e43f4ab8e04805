//! The stiffness of a static state for Python (`granrs.linear` wraps it): the
//! contacts at rest, the zero modes, the CSR arrays of `K` and the contact-force
//! increments of a displacement. Arrays in are contiguous; arrays out are handed to
//! NumPy without a copy; the GIL is released while the core computes.

use glam::DVec2;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::engine::Engine;
use super::{slice, to_py};
use crate::stiffness::{Floppy, Mode, StaticState, Stiffness};

#[pyclass(module = "granrs._granrs", frozen)]
pub struct StiffnessCore {
    st: Stiffness,
}

fn index_list(a: &PyReadonlyArray1<'_, i64>, n: usize, name: &str) -> PyResult<Vec<usize>> {
    slice(a, name)?
        .iter()
        .map(|&v| {
            usize::try_from(v)
                .ok()
                .filter(|&v| v < n)
                .ok_or_else(|| PyValueError::new_err(format!("{name}: index {v} is not a disk (0..{n})")))
        })
        .collect()
}

impl StiffnessCore {
    fn modes(&self, sliding: &PyReadonlyArray1<'_, bool>) -> PyResult<Vec<Mode>> {
        self.st.modes(slice(sliding, "sliding")?).map_err(to_py)
    }

    fn dq(&self, dq: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<[f64; 3]>> {
        let v = dq.as_array();
        if v.ncols() != 3 || v.nrows() != self.st.n_disks() {
            return Err(PyValueError::new_err(format!(
                "dq: expected shape ({}, 3), got {:?}",
                self.st.n_disks(),
                v.shape()
            )));
        }
        Ok(v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect())
    }
}

#[pymethods]
impl StiffnessCore {
    /// The contacts of the engine's state at rest (its velocities are ignored).
    #[new]
    fn new(py: Python<'_>, engine: PyRef<'_, Engine>) -> PyResult<Self> {
        let state = StaticState::of(engine.sim());
        let st = py.detach(|| Stiffness::new(&state)).map_err(to_py)?;
        Ok(Self { st })
    }

    /// The contacts of the engine's scene with other positions ((N, 2), the user's
    /// numbering) and other histories (pairs `i < j` and their `ξ`; other pairs start
    /// at 0), at rest: the engine's state is not changed. `candidates_i, candidates_j`
    /// (optional): pairs `i < j`, sorted, that hold every touching pair; the same
    /// contacts as without them, found without the grid's search.
    #[staticmethod]
    #[pyo3(signature = (engine, positions, history_i, history_j, history_xi, candidates_i=None, candidates_j=None))]
    #[allow(clippy::too_many_arguments)]
    fn at(
        py: Python<'_>,
        engine: PyRef<'_, Engine>,
        positions: PyReadonlyArray2<'_, f64>,
        history_i: PyReadonlyArray1<'_, i64>,
        history_j: PyReadonlyArray1<'_, i64>,
        history_xi: PyReadonlyArray1<'_, f64>,
        candidates_i: Option<PyReadonlyArray1<'_, i64>>,
        candidates_j: Option<PyReadonlyArray1<'_, i64>>,
    ) -> PyResult<Self> {
        let mut state = StaticState::scene_of(engine.sim());
        let n = state.pos.len();
        let p = positions.as_array();
        if p.ncols() != 2 || p.nrows() != n {
            return Err(PyValueError::new_err(format!("positions: expected shape ({n}, 2), got {:?}", p.shape())));
        }
        state.pos = p.rows().into_iter().map(|r| DVec2::new(r[0], r[1])).collect();
        let (hi, hj) = (index_list(&history_i, n, "history_i")?, index_list(&history_j, n, "history_j")?);
        let hx = slice(&history_xi, "history_xi")?;
        if hj.len() != hi.len() || hx.len() != hi.len() {
            return Err(PyValueError::new_err(format!(
                "history_i, history_j, history_xi: {}, {} and {} values (one per pair)",
                hi.len(),
                hj.len(),
                hx.len()
            )));
        }
        state.history = hi.iter().zip(&hj).zip(hx).map(|((&i, &j), &x)| (i as u32, j as u32, x)).collect();
        let candidates: Option<Vec<(u32, u32)>> = match (&candidates_i, &candidates_j) {
            (None, None) => None,
            (Some(ci), Some(cj)) => {
                let (ci, cj) = (index_list(ci, n, "candidates_i")?, index_list(cj, n, "candidates_j")?);
                if ci.len() != cj.len() {
                    return Err(PyValueError::new_err(format!(
                        "candidates_i, candidates_j: {} and {} values (one per pair)",
                        ci.len(),
                        cj.len()
                    )));
                }
                Some(ci.iter().zip(&cj).map(|(&i, &j)| (i as u32, j as u32)).collect())
            }
            _ => return Err(PyValueError::new_err("candidates_i and candidates_j: give both or neither")),
        };
        let st = py.detach(|| Stiffness::with_candidates(&state, candidates.as_deref())).map_err(to_py)?;
        Ok(Self { st })
    }

    #[getter]
    fn frictional(&self) -> bool {
        self.st.frictional()
    }

    #[getter]
    fn n_disks(&self) -> usize {
        self.st.n_disks()
    }

    /// The contacts as a dict of 1-D arrays: i, j, nx, nz, dist, fn, ft, mu, ratio
    /// (|k_t ξ| / (μ F_n)).
    fn contacts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.st.contacts();
        let d = PyDict::new(py);
        d.set_item("i", c.iter().map(|c| c.i as i64).collect::<Vec<_>>().into_pyarray(py))?;
        d.set_item("j", c.iter().map(|c| c.j as i64).collect::<Vec<_>>().into_pyarray(py))?;
        let col = |f: &dyn Fn(&crate::stiffness::Contact) -> f64| c.iter().map(f).collect::<Vec<f64>>();
        d.set_item("nx", col(&|c| c.n.x).into_pyarray(py))?;
        d.set_item("nz", col(&|c| c.n.y).into_pyarray(py))?;
        d.set_item("dist", col(&|c| c.dist).into_pyarray(py))?;
        d.set_item("fn", col(&|c| c.fnorm).into_pyarray(py))?;
        d.set_item("ft", col(&|c| c.ft).into_pyarray(py))?;
        d.set_item("mu", col(&|c| c.mu).into_pyarray(py))?;
        d.set_item("ratio", col(&|c| c.ratio).into_pyarray(py))?;
        d.set_item("xi", col(&|c| c.xi).into_pyarray(py))?;
        d.set_item("sliding", c.iter().map(|c| c.sliding).collect::<Vec<_>>().into_pyarray(py))?;
        Ok(d)
    }

    /// The generalised contact forces `(F_x, F_z, τ/R)` on each disk, (N, 3), summed
    /// in contact order (gravity and loads not included).
    fn contact_forces<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let q = self.st.contact_forces();
        let flat: Vec<f64> = q.iter().flatten().copied().collect();
        Array2::from_shape_vec((q.len(), 3), flat).expect("shape").into_pyarray(py)
    }

    /// The 6 × 6 blocks of the contacts `which` (indices into `contacts`) over
    /// `(x_i, z_i, s_i, x_j, z_j, s_j)` (rows `−∂Q/∂q`), (len(which), 6, 6), for the
    /// statuses `sliding` (as `assemble` uses them).
    fn blocks<'py>(
        &self,
        py: Python<'py>,
        sliding: PyReadonlyArray1<'_, bool>,
        which: PyReadonlyArray1<'_, i64>,
    ) -> PyResult<Bound<'py, numpy::PyArray3<f64>>> {
        let modes = self.modes(&sliding)?;
        let m = modes.len();
        let which: Vec<usize> = slice(&which, "which")?
            .iter()
            .map(|&v| {
                usize::try_from(v)
                    .ok()
                    .filter(|&v| v < m)
                    .ok_or_else(|| PyValueError::new_err(format!("which: index {v} is not a contact (0..{m})")))
            })
            .collect::<PyResult<_>>()?;
        let flat: Vec<f64> = which.iter().flat_map(|&k| self.st.local(k, modes[k]).into_iter().flatten()).collect();
        Ok(numpy::ndarray::Array3::from_shape_vec((which.len(), 6, 6), flat).expect("shape").into_pyarray(py))
    }

    /// `(rattlers, free_rotations)`: the zero modes of the contact network when the
    /// contacts flagged in `sliding` slide.
    #[allow(clippy::type_complexity)]
    fn floppy<'py>(
        &self,
        py: Python<'py>,
        sliding: PyReadonlyArray1<'_, bool>,
    ) -> PyResult<(Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<i64>>)> {
        let modes = self.modes(&sliding)?;
        let f = self.st.floppy(&modes);
        let out = |v: Vec<usize>| v.into_iter().map(|d| d as i64).collect::<Vec<_>>().into_pyarray(py);
        Ok((out(f.rattlers), out(f.free_rotations)))
    }

    /// `K` without the given rattlers and free rotations, as CSR arrays
    /// `(indptr, indices, data, dof_disk, dof_component)`.
    #[allow(clippy::type_complexity)]
    fn assemble<'py>(
        &self,
        py: Python<'py>,
        sliding: PyReadonlyArray1<'_, bool>,
        rattlers: PyReadonlyArray1<'_, i64>,
        free_rotations: PyReadonlyArray1<'_, i64>,
    ) -> PyResult<(
        Bound<'py, PyArray1<i64>>,
        Bound<'py, PyArray1<i64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<i64>>,
        Bound<'py, PyArray1<i64>>,
    )> {
        let modes = self.modes(&sliding)?;
        let n = self.st.n_disks();
        let floppy = Floppy {
            rattlers: index_list(&rattlers, n, "rattlers")?,
            free_rotations: index_list(&free_rotations, n, "free_rotations")?,
        };
        let (dofs, k) = py.detach(|| {
            let dofs = self.st.dofs(&floppy);
            let k = self.st.assemble(&modes, &dofs);
            (dofs, k)
        });
        let k = k.map_err(to_py)?;
        let i64s = |v: Vec<usize>| v.into_iter().map(|x| x as i64).collect::<Vec<_>>().into_pyarray(py);
        let (disk, comp): (Vec<usize>, Vec<usize>) = dofs.of.into_iter().unzip();
        Ok((i64s(k.indptr), i64s(k.indices), k.data.into_pyarray(py), i64s(disk), i64s(comp)))
    }

    /// Contact-force increments of the displacement `dq` ((N, 3): Δx, Δz, Δs per
    /// disk): `(df, dfn, dft)` with `df` (M, 2) the increment of the force by j on i.
    #[allow(clippy::type_complexity)]
    fn increments<'py>(
        &self,
        py: Python<'py>,
        sliding: PyReadonlyArray1<'_, bool>,
        dq: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
        let modes = self.modes(&sliding)?;
        let dq = self.dq(&dq)?;
        let inc = py.detach(|| self.st.increments(&modes, &dq)).map_err(to_py)?;
        let df: Vec<DVec2> = inc.iter().map(|x| x.0).collect();
        let flat: Vec<f64> = df.iter().flat_map(|v| [v.x, v.y]).collect();
        let df = Array2::from_shape_vec((df.len(), 2), flat).expect("shape").into_pyarray(py);
        Ok((
            df,
            inc.iter().map(|x| x.1).collect::<Vec<_>>().into_pyarray(py),
            inc.iter().map(|x| x.2).collect::<Vec<_>>().into_pyarray(py),
        ))
    }

    /// Per contact, how far `dq` drives the spring past the Coulomb bound (> 0:
    /// sliding is consistent; ≤ 0: sticking is).
    fn slip_drive<'py>(&self, py: Python<'py>, dq: PyReadonlyArray2<'_, f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let dq = self.dq(&dq)?;
        Ok(self.st.slip_drive(&dq).map_err(to_py)?.into_pyarray(py))
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<StiffnessCore>()
}
