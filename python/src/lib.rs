//! The `sf_gpi._sf_gpi` extension module: `sf-infer` and the parts of `sf-train` that Python
//! users need, behind PyO3. The Python package (`sf_gpi/`) re-exports these names and adds the
//! Gymnasium wrappers; nothing numeric is re-implemented on either side.

mod envs;
mod errors;
mod export;
mod json;
mod model;

use pyo3::prelude::*;

#[pymodule]
fn _sf_gpi(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<model::Model>()?;
    m.add_class::<model::Task>()?;
    m.add_class::<model::FoldedTask>()?;
    m.add_class::<envs::ReacherSim>()?;
    m.add_class::<envs::ReacherBatch>()?;
    m.add_class::<envs::TabularSim>()?;
    m.add_function(wrap_pyfunction!(export::export_tensors, m)?)?;
    m.add_function(wrap_pyfunction!(export::export_checkpoint, m)?)?;
    Ok(())
}
