//! # l0flow
//!
//! The facade crate: re-exports [`l0flow_core`] (fields, formats, the CPU reference
//! backend and the drivers) as `core` and [`l0flow_gpu`] (the wgpu backend) as `gpu`, so
//! that the workspace's top-level `tests/` and `benches/` — and library users — depend on
//! one crate. The `l0flow` command-line tool is the `l0flow-cli` crate.

pub use l0flow_core as core;
pub use l0flow_gpu as gpu;
