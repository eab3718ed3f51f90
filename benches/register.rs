//! End-to-end registration benchmarks: `register` (L0 and L2, the defaults) on the bundled
//! real pair `data/droplets` (32³ cells × 32 frames, A → B), CPU and GPU side by side.
//!
//! ```sh
//! cargo bench --bench register                      # 32⁴, every backend present
//! cargo bench --bench register -- NONE              # the guard lines only (below)
//! L0FLOW_BENCH_64=1 cargo bench --bench register    # also 64⁴ (slow)
//! ```
//!
//! The 64⁴ rows read `A/` and `B/` of a 64³ × 64-frame droplets bake from the folder in
//! `L0FLOW_BENCH_64_DATA`; each sample is one whole registration, so criterion's minimum
//! of 10 samples makes them minutes long on a 2-core machine. Without a GPU adapter only
//! the CPU rows run; on a software adapter (lavapipe) the GPU rows take ten times the
//! CPU's, so they run only with `L0FLOW_BENCH_SOFTWARE_GPU=1`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use l0flow::core::io::{load, LoadOptions};
use l0flow::core::{cpu::CpuBackend, pipeline, Backend, Field4, Method, Params};
use l0flow::gpu::{AdapterPreference, GpuBackend};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn pair(dir: &Path) -> (Field4, Field4) {
    let get = |s: &str| {
        load(&dir.join(s), LoadOptions::default())
            .unwrap_or_else(|e| panic!("loading {}: {e}", dir.join(s).display()))
            .field
    };
    (get("A"), get("B"))
}

fn bench_pair<B: Backend>(
    c: &mut Criterion,
    group: &str,
    name: &str,
    be: &B,
    a: &Field4,
    b: &Field4,
) {
    let mut grp = c.benchmark_group(group);
    grp.sample_size(10);
    grp.measurement_time(Duration::from_secs(30));
    grp.throughput(Throughput::Elements(a.dims().len() as u64));
    for method in [Method::L0, Method::L2] {
        let params = Params {
            method,
            ..Params::default()
        };
        let id = format!("{}/{name}", if method == Method::L0 { "l0" } else { "l2" });
        grp.bench_function(BenchmarkId::from_parameter(id), |bch| {
            bch.iter(|| {
                pipeline::register(be, a, b, &params, &mut |_| {})
                    .expect("registration")
                    .report
                    .final_error
            })
        });
    }
    grp.finish();
}

fn gpu() -> Option<(GpuBackend, &'static str)> {
    match GpuBackend::new(AdapterPreference::Any) {
        Ok(g) => {
            if !l0flow::gpu::context::is_software(g.adapter_info()) {
                Some((g, "gpu"))
            } else if std::env::var_os("L0FLOW_BENCH_SOFTWARE_GPU").is_some() {
                Some((g, "gpu-software"))
            } else {
                eprintln!(
                    "software GPU adapter only: GPU rows skipped (set L0FLOW_BENCH_SOFTWARE_GPU=1)"
                );
                None
            }
        }
        Err(e) => {
            eprintln!("no GPU adapter ({e}): CPU rows only");
            None
        }
    }
}

/// The regression guard (no timing assertion): the 32⁴ end-to-end time beside the copy
/// bandwidth measured in the same minute, and their product — the time in units of
/// "bytes this machine could copy meanwhile", which stays put when the machine is merely
/// busier or slower and grows when the code does more work (docs/performance.md).
fn guard(a: &Field4, b: &Field4) {
    let bw_before = l0flow::core::profile::copy_bandwidth(3);
    let best = |f: &mut dyn FnMut()| {
        (0..3)
            .map(|_| {
                let t = std::time::Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let params = Params::default();
    let mut flows = Vec::new();
    let reg = best(&mut || {
        flows = vec![
            pipeline::register(&CpuBackend, a, b, &params, &mut |_| {})
                .expect("registration")
                .u,
        ];
    });
    let u12 = flows.pop().expect("a flow");
    let between = best(&mut || {
        let mut f = l0flow::core::interpolate::interpolate(&CpuBackend, a, b, &u12, None, 0.5)
            .expect("in-between");
        l0flow::core::levelset::volume::keep_blended_volume(&mut f, a, b, 0.5);
    });
    let bw_after = l0flow::core::profile::copy_bandwidth(3);
    let bw = 0.5 * (bw_before + bw_after);
    println!(
        "guard: copy bandwidth {:.1} GB/s (before {:.1}, after {:.1})",
        bw / 1e9,
        bw_before / 1e9,
        bw_after / 1e9
    );
    for (what, secs) in [
        ("register 32^4 L0 (defaults, A -> B)", reg),
        ("in-between 32^4 (material, one-way, volume kept)", between),
    ] {
        println!(
            "guard: {what}: {secs:.3} s = {:.1} GB of copy traffic",
            secs * bw / 1e9
        );
    }
}

fn register(c: &mut Criterion) {
    let (a, b) = pair(&repo().join("data/droplets"));
    guard(&a, &b);
    let gpu = gpu();
    bench_pair(c, "register droplets 32^4", "cpu", &CpuBackend, &a, &b);
    if let Some((g, name)) = &gpu {
        bench_pair(c, "register droplets 32^4", name, g, &a, &b);
    }
    if std::env::var_os("L0FLOW_BENCH_64").is_some() {
        let dir = std::env::var_os("L0FLOW_BENCH_64_DATA")
            .map(PathBuf::from)
            .unwrap_or_else(|| repo().join("../shared/data/mantaflow/droplets"));
        let (a, b) = pair(&dir);
        bench_pair(c, "register droplets 64^4", "cpu", &CpuBackend, &a, &b);
        if let Some((g, name)) = &gpu {
            bench_pair(c, "register droplets 64^4", name, g, &a, &b);
        }
    }
}

criterion_group!(benches, register);
criterion_main!(benches);
