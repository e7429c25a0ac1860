//! Simulator of a fully constrained planar cable-driven parallel robot with
//! elastic cables and motor drums, with the composite adaptive robust controller
//! of Babaghasabha, Khosravi and Taghirad (Nonlinear Dynamics, 2016) and the
//! baselines of its section 5.
//!
//! The physics, control and integration modules are plain Rust; only
//! `python` (behind the `python` feature) touches pyo3.

pub mod batch;
pub mod cables;
pub mod certified_table;
pub mod certify;
pub mod control;
pub mod dynamics;
pub mod elementary;
pub mod env;
pub mod error;
pub mod geometry;
pub mod integrate;
pub mod law;
pub mod open_loop;
pub mod params;
pub mod plant;
pub mod platform;
pub mod record;
pub mod rng;
pub mod robot_env;
pub mod robot_file;
pub mod sim;
pub mod simd;
pub mod small;
pub mod spatial;
pub mod spatial_certify;
pub mod spatial_control;
pub mod spatial_trajectory;
pub mod tension;
pub mod trajectory;
pub mod workspace;

#[cfg(feature = "python")]
mod python;

pub use error::{CdprError, Result};
