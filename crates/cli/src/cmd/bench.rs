//! `l0flow bench`: achieved bandwidth of the bandwidth-bound kernels against the
//! machine's measured copy bandwidth, on the chosen backend.
//!
//! Bytes per cell are each kernel's minimum traffic (every input read once, every output
//! written once; stencil neighbours assumed cached), as documented next to each row.

use std::time::Instant;

use clap::Args;
use glam::Vec4;
use l0flow_core::kernels::ustep::OpParams;
use l0flow_core::{Backend, Dims, Field4, VecField4};
use rayon::prelude::*;

use crate::backend::{with_backend, BackendChoice, Job};

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Grid size n (the grid is n⁴).
    #[arg(long, default_value_t = 32)]
    pub size: usize,
    /// Compute backend.
    #[arg(long, value_enum, default_value_t = BackendChoice::Cpu)]
    pub backend: BackendChoice,
    /// Repetitions per kernel.
    #[arg(long, default_value_t = 5)]
    pub reps: usize,
}

/// Host copy bandwidth (read + write bytes per second) over a 256 MiB buffer, all threads.
pub fn copy_bandwidth() -> f64 {
    let n = 64 << 20; // f32s: 256 MiB each way
    let src = vec![1.0f32; n];
    let mut dst = vec![0.0f32; n];
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        dst.par_chunks_mut(1 << 16)
            .zip(src.par_chunks(1 << 16))
            .for_each(|(d, s)| d.copy_from_slice(s));
        best = best.min(t.elapsed().as_secs_f64());
    }
    std::hint::black_box(&dst);
    (2 * 4 * n) as f64 / best
}

struct BenchJob {
    size: usize,
    reps: usize,
    copy_bw: f64,
}

impl Job for BenchJob {
    type Output = ();
    fn run<B: Backend>(self, be: &B) -> anyhow::Result<()> {
        let d = Dims::cube(self.size);
        let cells = d.len() as f64;
        let a = Field4::from_fn(d, |[x, y, z, _]| {
            (x as f32 * 0.3).sin() * 3.0 + y as f32 * 0.01 - z as f32 * 0.1
        });
        let b = Field4::from_fn(d, |[x, y, z, _]| {
            (x as f32 * 0.31).sin() * 3.0 + y as f32 * 0.01 - z as f32 * 0.1
        });
        let u = VecField4::from_fn(d, |[x, y, _, _]| {
            Vec4::new(
                0.5 * (x as f32 * 0.1).sin(),
                0.3,
                -0.2 * (y as f32 * 0.1).cos(),
                0.1,
            )
        });
        let (ga, gb, gu) = (
            be.upload_scalar(&a)?,
            be.upload_scalar(&b)?,
            be.upload_vector(&u)?,
        );
        let (mut s, mut v, mut v2, mut v3) =
            (be.scalar(d)?, be.vector(d)?, be.vector(d)?, be.vector(d)?);
        let mut mask = be.mask(d)?;
        be.gradient(&gb, &mut v3);
        let p = OpParams {
            beta_t: 0.01,
            beta: 0.5,
        };
        println!("backend {}  grid {}  ({} cells)", be.describe(), d, d.len());
        println!(
            "host copy bandwidth: {:.1} GB/s (read + write, all threads)",
            self.copy_bw / 1e9
        );
        println!(
            "{:<22} {:>10} {:>10} {:>9} {:>8}",
            "kernel", "ms", "bytes/cell", "GB/s", "% copy"
        );
        let row = |name: &str, bytes: f64, f: &mut dyn FnMut()| {
            f();
            let mut best = f64::INFINITY;
            for _ in 0..self.reps {
                let t = Instant::now();
                f();
                best = best.min(t.elapsed().as_secs_f64());
            }
            let bw = bytes * cells / best;
            println!(
                "{:<22} {:>10.2} {:>10} {:>9.2} {:>7.0}%",
                name,
                1e3 * best,
                bytes,
                bw / 1e9,
                100.0 * bw / self.copy_bw
            );
        };
        row("apply + dot", 48.0, &mut || {
            be.apply(&v3, p, &gu, &mut v);
        });
        row("precondition + dots", 48.0, &mut || {
            be.precondition(&v3, p, &gu, &mut v);
        });
        row("xpay", 48.0, &mut || be.xpay(&gu, 0.5, &mut v2));
        row("dot", 32.0, &mut || {
            be.dot(&gu, &v2);
        });
        row("warp", 24.0, &mut || be.warp(&ga, &gu, 1.0, &mut s));
        row("compose", 48.0, &mut || be.compose(&gu, &v3, &mut v));
        row("gradient", 20.0, &mut || be.gradient(&ga, &mut v));
        row("error (metric)", 8.0, &mut || {
            be.error(&ga, &gb);
        });
        row("vstep mask", 16.0 + be.mask_bytes() as f64, &mut || {
            be.vstep_mask(&gu, 0.1, &mut mask);
        });
        row("add Dᵀv", 48.0 + be.mask_bytes() as f64, &mut || {
            be.add_dtv(&gu, &mask, 0.5, &mut v2)
        });
        let mut coarse = be.scalar(d.halved())?;
        row("restrict", 4.25, &mut || be.restrict(&ga, 0.5, &mut coarse));
        be.check()?;
        Ok(())
    }
}

pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    let copy_bw = copy_bandwidth();
    with_backend(
        a.backend,
        BenchJob {
            size: a.size,
            reps: a.reps.max(1),
            copy_bw,
        },
    )
}
