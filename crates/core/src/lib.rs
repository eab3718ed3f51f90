//! # l0flow-core
//!
//! The 4D level-set fields, file formats, CPU (rayon) reference kernels and the
//! registration drivers of l0flow: an L0-regularised 4D optical flow that registers two
//! takes of a liquid simulation in space-time, and the in-betweens made from it. The
//! method is described in the repository's `docs/method.md`; the sections cited in this
//! crate's docs (`docs/method.md §5`) are that page's.
//!
//! - [`Field4`], [`VecField4`]: a level set and a deformation on a 4D grid ([`Dims`]; x
//!   fastest, then y, z, t), in cells of that grid.
//! - [`io`]: mantaflow `.uni` sequences, OpenVDB level sets, NumPy `.npy`/`.npz`, the flow
//!   file.
//! - [`pipeline::register`]: the pyramid of residual iterations (L2 or L0, [`Params`]),
//!   written once over the [`Backend`] trait; [`cpu::CpuBackend`] is the reference
//!   backend, `l0flow-gpu` the other.
//! - [`interpolate::interpolate`]: the in-between that follows the material;
//!   [`kernels::metric::error`] and [`levelset::pieces::pieces`]: the two measures.
//! - [`resolution`]: coarse-grid solves applied at full resolution, frame by frame.
//!
//! A whole job on two synthetic takes — a ball, and the same ball 1.5 cells further along
//! x — registered both ways and blended half-way:
//!
//! ```
//! use l0flow_core::{cpu::CpuBackend, interpolate, kernels::metric, pipeline, Dims, Field4, Params};
//!
//! let d = Dims::new(16, 16, 16, 8);
//! let ball = |cx: f32| Field4::from_fn(d, |[x, y, z, _t]| {
//!     let r2 = (x as f32 - cx).powi(2) + (y as f32 - 8.0).powi(2) + (z as f32 - 8.0).powi(2);
//!     r2.sqrt() - 4.0 // signed distance in cells, negative inside
//! });
//! let (a, b) = (ball(7.0), ball(8.5));
//!
//! let params = Params::default(); // L0, the defaults of `l0flow register`
//! let ab = pipeline::register(&CpuBackend, &a, &b, &params, &mut |_| {})?;
//! let ba = pipeline::register(&CpuBackend, &b, &a, &params, &mut |_| {})?;
//! assert!(ab.report.final_error < 0.3 * ab.report.initial_error);
//!
//! let half = interpolate::interpolate(&CpuBackend, &a, &b, &ab.u, Some(&ba.u), 0.5)?;
//! let middle = ball(7.75);
//! assert!(metric::error(&half, &middle) < metric::error(&a, &middle));
//! # Ok::<(), l0flow_core::Error>(())
//! ```
//!
//! Reading and writing files (`no_run`: the paths are yours):
//!
//! ```no_run
//! use l0flow_core::{cpu::CpuBackend, io, pipeline::register, Params};
//! let a = io::load("takeA/cache".as_ref(), Default::default())?.field;
//! let b = io::load("takeB/cache".as_ref(), Default::default())?.field;
//! let reg = register(&CpuBackend, &a, &b, &Params::default(), &mut |_| {})?;
//! io::npy::write_flow("a2b.npz".as_ref(), &reg.u)?;
//! # Ok::<(), l0flow_core::Error>(())
//! ```

#![warn(missing_docs)]

pub mod backend;
pub mod blender;
pub mod cancel;
pub mod cpu;
pub mod error;
pub mod field;
pub mod interpolate;
pub mod io;
pub mod kernels;
pub mod levelset;
pub mod params;
pub mod pipeline;
pub mod profile;
pub mod report;
pub mod resolution;
pub mod solve;
pub mod space;

pub use backend::Backend;
pub use error::{Error, Result};
pub use field::{Dims, Field4, Frames, HalfVecField4, VecField4};
pub use params::{GradientChoice, LinearSolver, Method, Params};

/// Sets the number of rayon worker threads for the whole process (call once, early).
pub fn rayon_threads(n: usize) -> std::result::Result<(), rayon::ThreadPoolBuildError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build_global()
}
