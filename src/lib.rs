//! # l0flow
//!
//! Register two takes of a liquid simulation in space-time with an L0-regularised 4D
//! optical flow, and make in-between takes from them without re-simulating. This facade
//! crate is one dependency for the whole library: [`core`] (`l0flow-core`: fields, file
//! formats, the CPU backend, the registration and in-between drivers) and [`gpu`]
//! (`l0flow-gpu`: the wgpu backend). The `l0flow` command is the `l0flow-cli` crate.
//!
//! Both backends implement [`core::Backend`], so one function serves either. Here a ball
//! and the same ball 1.5 cells further along x, registered both ways on the GPU where
//! there is one (else the CPU) and blended half-way:
//!
//! ```
//! use l0flow::core::{
//!     cpu::CpuBackend, interpolate::interpolate, kernels::metric::error, pipeline::register,
//!     Backend, Dims, Field4, Params, Result,
//! };
//! use l0flow::gpu::{AdapterPreference, GpuBackend};
//!
//! fn in_between<B: Backend>(be: &B, a: &Field4, b: &Field4) -> Result<Field4> {
//!     let p = Params::default();
//!     let ab = register(be, a, b, &p, &mut |_| {})?;
//!     let ba = register(be, b, a, &p, &mut |_| {})?;
//!     interpolate(be, a, b, &ab.u, Some(&ba.u), 0.5)
//! }
//!
//! let d = Dims::new(16, 16, 16, 8);
//! let ball = |cx: f32| Field4::from_fn(d, |[x, y, z, _t]| {
//!     ((x as f32 - cx).powi(2) + (y as f32 - 8.0).powi(2) + (z as f32 - 8.0).powi(2)).sqrt() - 4.0
//! });
//! let (a, b) = (ball(7.0), ball(8.5));
//! let half = match GpuBackend::new(AdapterPreference::Any) {
//!     Ok(gpu) => in_between(&gpu, &a, &b)?,
//!     Err(_) => in_between(&CpuBackend, &a, &b)?,
//! };
//! let middle = ball(7.75);
//! assert!(error(&half, &middle) < error(&a, &middle));
//! # Ok::<(), l0flow::core::Error>(())
//! ```
//!
//! The repository's `docs/library.md` is the guide to the crates; `docs/method.md` says
//! what the solver computes.

pub use l0flow_core as core;
pub use l0flow_gpu as gpu;
