//! # l0flow-gpu
//!
//! The GPU backend of l0flow: every kernel of `l0flow-core`'s CPU reference as a WGSL
//! compute shader (the workspace's `shaders/`, embedded in the crate), run through wgpu
//! on Vulkan, Metal or DX12 — or on lavapipe (Mesa's software Vulkan) where there is no
//! GPU. [`GpuBackend`] implements `l0flow_core::Backend`, so the same drivers run on it
//! unchanged and take the same decisions: the data stays on the device for the whole
//! pyramid, and a batch of PCG iterations is one submission. A shared test suite holds it
//! to the CPU backend's errors and fields (`docs/method.md §8` in the repository).
//!
//! Register a ball onto the same ball 1.5 cells further along x on the GPU, and check it
//! against the CPU (the example does nothing where no adapter is found):
//!
//! ```
//! use l0flow_core::{cpu::CpuBackend, pipeline::register, Dims, Field4, Params};
//! use l0flow_gpu::{AdapterPreference, GpuBackend};
//!
//! let d = Dims::new(16, 16, 16, 8);
//! let ball = |cx: f32| Field4::from_fn(d, |[x, y, z, _t]| {
//!     ((x as f32 - cx).powi(2) + (y as f32 - 8.0).powi(2) + (z as f32 - 8.0).powi(2)).sqrt() - 4.0
//! });
//! let (a, b) = (ball(7.0), ball(8.5));
//! let params = Params::default();
//! match GpuBackend::new(AdapterPreference::Any) {
//!     Ok(gpu) => {
//!         println!("adapter: {}", gpu.adapter_info().name);
//!         let on_gpu = register(&gpu, &a, &b, &params, &mut |_| {})?;
//!         let on_cpu = register(&CpuBackend, &a, &b, &params, &mut |_| {})?;
//!         let (g, c) = (on_gpu.report.final_error, on_cpu.report.final_error);
//!         assert!(g < 0.3 * on_gpu.report.initial_error);
//!         assert!((g - c).abs() <= 1e-3 * c.max(1e-3), "GPU {g} against CPU {c}");
//!     }
//!     Err(e) => eprintln!("no GPU adapter, nothing to run: {e}"),
//! }
//! # Ok::<(), l0flow_core::Error>(())
//! ```

#![warn(missing_docs)]

pub mod backend;
pub mod context;
pub mod registry;
pub mod shaders;

pub use backend::{GpuBackend, GpuHalfVector, GpuMask, GpuScalar, GpuSplat, GpuVector};
pub use context::{AdapterPreference, GpuContext};
