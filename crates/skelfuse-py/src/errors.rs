//! One place that turns core errors into the Python exceptions of `skelfuse.errors`.
//!
//! The classes live in Python (so that `ShapeError` can be both a `SkelfuseError` and a
//! `ValueError`); this module looks them up by name when an error is raised.

use pyo3::prelude::*;
use skelfuse_core::{FuseError, ModelError, RotationError, TopologyError, TransformError};

/// The `skelfuse.errors` classes the glue raises.
#[derive(Debug, Clone, Copy)]
pub enum Kind {
    /// Wrong shape, dtype or layout (also a `ValueError`).
    Shape,
    /// A value that is not allowed (also a `ValueError`).
    Value,
    /// A bad topology (also a `ValueError`).
    Topology,
    /// A bad rig / transform (also a `ValueError`).
    Rig,
    /// A bad or mismatched model file.
    Model,
    /// A malformed recording or stream.
    Recording,
    /// A malformed network frame.
    Wire,
    /// A camera problem.
    Device,
}

impl Kind {
    fn class_name(self) -> &'static str {
        match self {
            Kind::Shape => "ShapeError",
            Kind::Value => "InputValueError",
            Kind::Topology => "TopologyError",
            Kind::Rig => "RigError",
            Kind::Model => "ModelError",
            Kind::Recording => "RecordingError",
            Kind::Wire => "WireError",
            Kind::Device => "DeviceError",
        }
    }
}

/// A Python exception of class `kind` with `message`.
pub fn error(kind: Kind, message: impl Into<String>) -> PyErr {
    let message = message.into();
    Python::attach(|py| {
        let made = py
            .import("skelfuse.errors")
            .and_then(|m| m.getattr(kind.class_name()))
            .and_then(|c| c.call1((message.clone(),)));
        match made {
            Ok(instance) => PyErr::from_value(instance),
            Err(import_failed) => import_failed,
        }
    })
}

/// The exhaustive mapping of core errors (each handled once, here).
pub trait IntoPyErr {
    /// Convert into the matching Python exception.
    fn into_py_err(self) -> PyErr;
}

impl IntoPyErr for FuseError {
    fn into_py_err(self) -> PyErr {
        match self {
            FuseError::Shape { .. } => error(Kind::Shape, self.to_string()),
            FuseError::Value(m) => error(Kind::Value, m),
            FuseError::Model(e) => e.into_py_err(),
        }
    }
}

impl IntoPyErr for ModelError {
    fn into_py_err(self) -> PyErr {
        error(Kind::Model, self.to_string())
    }
}

impl IntoPyErr for RotationError {
    fn into_py_err(self) -> PyErr {
        match self {
            RotationError::Shape { .. } => error(Kind::Shape, self.to_string()),
            RotationError::NotFinite { .. } => error(Kind::Value, format!("RotationSolver: {self}")),
            RotationError::Model(_) => error(Kind::Value, format!("RotationSolver: {self}")),
        }
    }
}

impl IntoPyErr for TopologyError {
    fn into_py_err(self) -> PyErr {
        error(Kind::Topology, self.to_string())
    }
}

impl IntoPyErr for TransformError {
    fn into_py_err(self) -> PyErr {
        error(Kind::Rig, self.to_string())
    }
}

/// `result.map_err(IntoPyErr::into_py_err)` as a method.
pub trait ResultExt<T> {
    /// Convert the error side into a Python exception.
    fn py(self) -> PyResult<T>;
}

impl<T, E: IntoPyErr> ResultExt<T> for Result<T, E> {
    fn py(self) -> PyResult<T> {
        self.map_err(IntoPyErr::into_py_err)
    }
}
