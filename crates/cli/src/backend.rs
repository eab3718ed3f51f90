//! Backend selection: `--backend cpu|gpu|auto`, and running a generic job on the choice.

use l0flow_core::{cpu::CpuBackend, Backend};

/// Which backend the user asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendChoice {
    /// The rayon CPU backend (the reference).
    Cpu,
    /// The wgpu backend (WGSL compute shaders): a GPU, or lavapipe in software.
    Gpu,
    /// A hardware GPU when one is present, else the CPU.
    Auto,
}

/// A job that runs on any backend.
pub trait Job {
    type Output;
    fn run<B: Backend>(self, be: &B) -> anyhow::Result<Self::Output>;
}

/// Runs `job` on the chosen backend.
pub fn with_backend<J: Job>(choice: BackendChoice, job: J) -> anyhow::Result<J::Output> {
    match choice {
        BackendChoice::Cpu => job.run(&CpuBackend),
        BackendChoice::Gpu => {
            let gpu = l0flow_gpu::GpuBackend::new(l0flow_gpu::AdapterPreference::Any)?;
            job.run(&gpu)
        }
        BackendChoice::Auto => {
            match l0flow_gpu::GpuBackend::new(l0flow_gpu::AdapterPreference::HardwareOnly) {
                Ok(gpu) => job.run(&gpu),
                Err(_) => job.run(&CpuBackend),
            }
        }
    }
}
