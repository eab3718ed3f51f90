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

/// CPU and GPU run the same registration to the same result (docs/method.md §8: the same error
/// figure to 1e-3 relative; deformations within a small absolute tolerance).
#[test]
fn gpu_matches_cpu_on_real_pairs() {
    let Some(gpu) = gpu_or_skip() else { return };
    suite::backends_agree(&CpuBackend, &gpu);
}

/// The `--grid` path (flows on a coarse grid, applied block by block at full resolution)
/// runs on the GPU too, to the CPU's result.
#[test]
fn gpu_matches_cpu_on_the_grid_path() {
    let Some(gpu) = gpu_or_skip() else { return };
    suite::grid_path_agrees(&CpuBackend, &gpu);
}

/// The CPU backend is bit-reproducible: the same inputs and parameters give the same
/// flow, whatever the number of threads (reductions sum in plane order).
#[test]
fn cpu_results_are_bit_identical_across_runs_and_thread_counts() {
    use l0flow::core::{pipeline::register, Dims, Params};
    let d = Dims::cube(16);
    let a = suite::ball4(d, [7.0, 7.5, 8.0, 7.5], 5.0);
    let b = suite::ball4(d, [8.5, 7.0, 8.0, 8.0], 5.0);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| register(&CpuBackend, &a, &b, &Params::default(), &mut |_| {}).unwrap())
    };
    let (r1, r2, r3) = (run(2), run(2), run(1));
    assert_eq!(r1.u, r2.u, "two runs with 2 threads differ");
    assert_eq!(r1.u, r3.u, "1 and 2 threads differ");
    assert_eq!(r1.report.final_error, r3.report.final_error);
}
