//! # l0flow-core
//!
//! The 4D field types, file formats, the CPU (rayon) reference kernels and the
//! registration drivers of l0flow — an L0-regularised 4D optical flow that registers two
//! liquid simulations in space-time and blends them (see `shared/SPEC.md`).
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
