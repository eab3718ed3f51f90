//! Kernel benchmarks, CPU and GPU side by side, with throughput in bytes moved per cell
//! (each kernel's minimum traffic: every input read once, every output written once).
//!
//! `cargo bench --bench kernels` (set `L0FLOW_BENCH_SIZE=64` for 64⁴; default 32⁴).
//! Without a GPU adapter only the CPU rows run.

// Every timed closure returns the kernel's result (unit for most), after waiting for it.
#![allow(clippy::let_unit_value)]

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use glam::Vec4;
use l0flow::core::kernels::ustep::OpParams;
use l0flow::core::{cpu::CpuBackend, Backend, Dims, Field4, VecField4};
use l0flow::gpu::{AdapterPreference, GpuBackend};

fn size() -> usize {
    std::env::var("L0FLOW_BENCH_SIZE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(32)
}

fn inputs(d: Dims) -> (Field4, Field4, VecField4, VecField4) {
    let a = Field4::from_fn(d, |[x, y, z, t]| {
        ((x as f32 * 0.3).sin() + (y as f32 * 0.2).cos()) * 3.0 - z as f32 * 0.1 + t as f32 * 0.05
    });
    let b = Field4::from_fn(d, |[x, y, z, _]| {
        ((x as f32 * 0.31).sin() + (y as f32 * 0.2).cos()) * 3.0 - z as f32 * 0.1
    });
    let u = VecField4::from_fn(d, |[x, y, _, _]| {
        Vec4::new(
            0.5 * (x as f32 * 0.1).sin(),
            0.3,
            -0.2 * (y as f32 * 0.1).cos(),
            0.1,
        )
    });
    let g = VecField4::from_fn(d, |[x, _, z, _]| {
        Vec4::new((x as f32 * 0.1).cos(), 0.2, (z as f32 * 0.05).sin(), 0.1)
    });
    (a, b, u, g)
}

fn bench_backend<B: Backend>(c: &mut Criterion, name: &str, be: &B) {
    let n = size();
    let d = Dims::cube(n);
    let cells = d.len() as u64;
    let (a, b, u, g) = inputs(d);
    let (ga, gb, gu, gg) = (
        be.upload_scalar(&a).unwrap(),
        be.upload_scalar(&b).unwrap(),
        be.upload_vector(&u).unwrap(),
        be.upload_vector(&g).unwrap(),
    );
    let (mut s, mut v, mut v2) = (
        be.scalar(d).unwrap(),
        be.vector(d).unwrap(),
        be.vector(d).unwrap(),
    );
    let mut mask = be.mask(d).unwrap();
    let p = OpParams {
        beta_t: 0.01,
        beta: 0.5,
        beta_time: 0.0,
    };
    let mut grp = c.benchmark_group(format!("kernels {n}^4"));
    grp.sample_size(10);
    // bytes per cell: apply reads g (16) + x (16), writes Ax (16)
    grp.throughput(Throughput::Bytes(48 * cells));
    grp.bench_function(BenchmarkId::new("apply+dot", name), |bch| {
        bch.iter(|| {
            let out = be.apply(&gg, p, &gu, &mut v);
            be.finish();
            out
        })
    });
    // PCG's kernels on its 16-bit vectors (the solver's): apply reads g (16) + d (8),
    // writes q (8); the fused update reads g, d, q, x, r (56), writes x, r, z (32).
    let (mut hd, mut hq, mut hr, mut hz) = (
        be.half_vector(d).unwrap(),
        be.half_vector(d).unwrap(),
        be.half_vector(d).unwrap(),
        be.half_vector(d).unwrap(),
    );
    be.to_half(&gu, 1.0, &mut hd);
    be.to_half(&gg, 1.0, &mut hr);
    grp.throughput(Throughput::Bytes(32 * cells));
    grp.bench_function(BenchmarkId::new("apply_half+dot", name), |bch| {
        bch.iter(|| {
            let out = be.apply_half(&gg, p, &hd, &mut hq);
            be.finish();
            out
        })
    });
    grp.throughput(Throughput::Bytes(88 * cells));
    grp.bench_function(BenchmarkId::new("cg_update_half", name), |bch| {
        bch.iter(|| {
            // α = 0: the traffic and operations of an update, r unchanged.
            let out = be.cg_update_half(&gg, p, 0.0, 0.0, &hd, &hq, &mut v2, &mut hr, &mut hz);
            be.finish();
            out
        })
    });
    // warp: reads u (16) + psi (4, cached neighbours), writes 4
    grp.throughput(Throughput::Bytes(24 * cells));
    grp.bench_function(BenchmarkId::new("warp", name), |bch| {
        bch.iter(|| {
            let out = be.warp(&ga, &gu, 1.0, &mut s);
            be.finish();
            out
        })
    });
    // metric: reads two scalars
    grp.throughput(Throughput::Bytes(8 * cells));
    grp.bench_function(BenchmarkId::new("error", name), |bch| {
        bch.iter(|| {
            let out = be.error(&ga, &gb);
            be.finish();
            out
        })
    });
    // the L0 step's finiteness check: reads u (16)
    grp.throughput(Throughput::Bytes(16 * cells));
    grp.bench_function(BenchmarkId::new("all_finite", name), |bch| {
        bch.iter(|| {
            let out = be.all_finite(&gu);
            be.finish();
            out
        })
    });
    // v-step mask: reads u (16), writes the mask (1 CPU / 4 GPU)
    grp.throughput(Throughput::Bytes(17 * cells));
    grp.bench_function(BenchmarkId::new("vstep_mask", name), |bch| {
        bch.iter(|| {
            let out = be.vstep_mask(&gu, 0.1, &mut mask);
            be.finish();
            out
        })
    });
    // Dᵀv: reads u (16) + mask (1) + b (16), writes b (16)
    grp.throughput(Throughput::Bytes(49 * cells));
    grp.bench_function(BenchmarkId::new("add_dtv", name), |bch| {
        bch.iter(|| {
            let out = be.add_dtv(&gu, &mask, 0.5, &mut v2);
            be.finish();
            out
        })
    });
    // compose: reads du (16) + u1 (16), writes 16 (the CPU also writes and reads its
    // interleaved copy of u1, 32 more)
    grp.throughput(Throughput::Bytes(48 * cells));
    grp.bench_function(BenchmarkId::new("compose", name), |bch| {
        bch.iter(|| {
            let out = be.compose(&gu, &gg, &mut v);
            be.finish();
            out
        })
    });
    // restriction: reads the fine field (4 per fine cell), writes 1/16 of it
    let mut coarse = be.scalar(d.halved()).unwrap();
    grp.throughput(Throughput::Bytes(4 * cells + cells / 4));
    grp.bench_function(BenchmarkId::new("restrict", name), |bch| {
        bch.iter(|| {
            let out = be.restrict(&ga, 0.5, &mut coarse);
            be.finish();
            out
        })
    });
    grp.finish();
}

fn kernels(c: &mut Criterion) {
    bench_backend(c, "cpu", &CpuBackend);
    match GpuBackend::new(AdapterPreference::Any) {
        Ok(g) => {
            let name = if l0flow::gpu::context::is_software(g.adapter_info()) {
                "gpu-software"
            } else {
                "gpu"
            };
            bench_backend(c, name, &g)
        }
        Err(e) => eprintln!("no GPU adapter ({e}): CPU rows only"),
    }
}

criterion_group!(benches, kernels);
criterion_main!(benches);
