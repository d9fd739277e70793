//! The `skelfuse._core` extension: conversion, validation, GIL release and error mapping around
//! `skelfuse-core`. No algorithms live here.

mod arrays;
mod association;
mod cpu;
mod delimited;
mod devices;
mod errors;
mod fuser;
mod geometry;
mod matching;
mod model;
mod one_euro;
mod rotations;
mod topology;
mod wire;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<topology::PyTopology>()?;
    m.add("K4ABT_32", topology::PyTopology { inner: skelfuse_core::Topology::k4abt_32() })?;
    m.add("KINECT_V2_25", topology::PyTopology { inner: skelfuse_core::Topology::kinect_v2_25() })?;
    // The confidence levels (one home: skelfuse_core::levels).
    use skelfuse_core::levels;
    for (name, level) in [("NONE", levels::NONE), ("LOW", levels::LOW), ("MEDIUM", levels::MEDIUM), ("HIGH", levels::HIGH), ("OBSERVED", levels::OBSERVED)] {
        m.add(name, level)?;
    }
    m.add_function(wrap_pyfunction!(geometry::transform_points, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::normalize, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::denormalize, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::estimate_bone_lengths, m)?)?;
    m.add_class::<model::PyFusionModel>()?;
    m.add_class::<fuser::PyFuser>()?;
    m.add_class::<fuser::PyFusedFrame>()?;
    m.add_function(wrap_pyfunction!(fuser::mlp_features, m)?)?;
    m.add_function(wrap_pyfunction!(fuser::world_offset, m)?)?;
    m.add_function(wrap_pyfunction!(model::views_level_mean, m)?)?;
    m.add_function(wrap_pyfunction!(model::views_offset, m)?)?;
    m.add_function(wrap_pyfunction!(model::body_from_world, m)?)?;
    matching::register(m)?;
    association::register(m)?;
    one_euro::register(m)?;
    rotations::register(m)?;
    delimited::register(m)?;
    devices::register(m)?;
    wire::register(m)?;
    cpu::register(m)?;
    Ok(())
}
