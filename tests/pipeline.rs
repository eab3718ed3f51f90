//! The backend-generic pipeline suite, instantiated for every backend.

mod suite;

use l0flow::core::cpu::CpuBackend;
use l0flow::gpu::{AdapterPreference, GpuBackend};

/// The GPU backend, or `None` (a loud skip) when there is no adapter — unless
/// `L0FLOW_REQUIRE_GPU=1` (CI) makes a missing adapter a failure.
pub fn gpu_or_skip() -> Option<GpuBackend> {
    match GpuBackend::new(AdapterPreference::Any) {
        Ok(g) => Some(g),
        Err(e) => {
            if std::env::var("L0FLOW_REQUIRE_GPU").is_ok_and(|v| v == "1") {
                panic!("L0FLOW_REQUIRE_GPU=1 but the GPU backend is unavailable: {e}");
            }
            eprintln!("!!!!! GPU backend unavailable ({e}): skipping GPU pipeline tests !!!!!");
            None
        }
    }
}

backend_suite!(cpu, || Some(CpuBackend), 32);
backend_suite!(gpu, gpu_or_skip, 16);

/// CPU and GPU run the same registration to the same result (SPEC §8: the same error
/// figure to 1e-3 relative; deformations within a small absolute tolerance).
#[test]
fn gpu_matches_cpu_on_real_pairs() {
    let Some(gpu) = gpu_or_skip() else { return };
    suite::backends_agree(&CpuBackend, &gpu);
}
