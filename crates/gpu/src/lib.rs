//! # l0flow-gpu
//!
//! The GPU backend of l0flow: every kernel of `l0flow-core`'s CPU reference as a WGSL
//! compute shader (the workspace's `shaders/`), run through wgpu — on a real GPU, or on
//! lavapipe (Mesa's software Vulkan) where there is none. [`GpuBackend`] implements
//! `l0flow_core::Backend`, so the same drivers run on it unchanged.
//!
//! ```no_run
//! use l0flow_core::{pipeline::register, Field4, Dims, Params};
//! use l0flow_gpu::{AdapterPreference, GpuBackend};
//! let gpu = GpuBackend::new(AdapterPreference::Any)?;
//! let a = Field4::filled(Dims::cube(16), 1.0);
//! let reg = register(&gpu, &a, &a, &Params::default(), &mut |_| {})?;
//! # Ok::<(), l0flow_core::Error>(())
//! ```

#![warn(missing_docs)]

pub mod backend;
pub mod context;
pub mod registry;
pub mod shaders;

pub use backend::{GpuBackend, GpuHalfVector, GpuMask, GpuScalar, GpuSplat, GpuVector};
pub use context::{AdapterPreference, GpuContext};
