//! `l0flow bench`: achieved bandwidth of the bandwidth-bound kernels against the
//! machine's measured copy bandwidth, on the chosen backend.
//!
//! Bytes per cell are each kernel's minimum traffic (every input read once, every output
//! written once; stencil neighbours assumed cached), as documented next to each row.

use std::time::Instant;

use clap::Args;
use glam::Vec4;
use l0flow_core::backend::CgState;
use l0flow_core::kernels::ustep::OpParams;
use l0flow_core::profile::{copy_bandwidth, traffic, update_bandwidth};
use l0flow_core::solve::PcgWork;
use l0flow_core::{Backend, Dims, Field4, VecField4};

use crate::backend::{with_backend, BackendChoice, Job};

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Grid size n (the grid is n⁴).
    #[arg(long, default_value_t = 32)]
    pub size: usize,
    /// Compute backend.
    #[arg(long, value_enum, default_value_t = BackendChoice::Cpu)]
    pub backend: BackendChoice,
    /// Run the CPU and the GPU backend and print the ratio per kernel (overrides --backend).
    #[arg(long)]
    pub compare: bool,
    /// Repetitions per kernel (the best is reported).
    #[arg(long, default_value_t = 5)]
    pub reps: usize,
    /// Also write the table as JSON to this file.
    #[arg(long)]
    pub json: Option<std::path::PathBuf>,
}

/// One measured kernel.
#[derive(Clone, Debug, serde::Serialize)]
pub struct KernelRow {
    pub kernel: String,
    pub bytes_per_cell: f64,
    pub seconds: f64,
    pub bytes_per_second: f64,
    pub fraction_of_copy: f64,
}

/// One backend's table.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BackendTable {
    pub backend: String,
    pub cells: usize,
    pub rows: Vec<KernelRow>,
}

struct BenchJob {
    size: usize,
    reps: usize,
    copy_bw: f64,
}

impl Job for BenchJob {
    type Output = BackendTable;
    fn run<B: Backend>(self, be: &B) -> anyhow::Result<BackendTable> {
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
        let (mut s, mut v, mut v2, mut g) =
            (be.scalar(d)?, be.vector(d)?, be.vector(d)?, be.vector(d)?);
        let mut mask = be.mask(d)?;
        be.gradient(&gb, &mut g);
        let p = OpParams {
            beta_t: 0.01,
            beta: 0.5,
            beta_time: 0.0,
        };
        let (reps, copy_bw) = (self.reps, self.copy_bw);
        let mut rows: Vec<KernelRow> = Vec::new();
        let push = |rows: &mut Vec<KernelRow>, name: &str, bytes: f64, seconds: f64| {
            let bw = bytes * cells / seconds;
            rows.push(KernelRow {
                kernel: name.to_string(),
                bytes_per_cell: bytes,
                seconds,
                bytes_per_second: bw,
                fraction_of_copy: bw / copy_bw,
            });
        };
        let row = |rows: &mut Vec<KernelRow>, name: &str, bytes: f64, f: &mut dyn FnMut()| {
            let t = best_of(be, reps, f);
            push(rows, name, bytes, t)
        };
        let m = be.mask_bytes() as f64 - 1.0;
        row(
            &mut rows,
            "apply + x·Ax",
            traffic::APPLY as f64,
            &mut || {
                be.apply(&g, p, &gu, &mut v);
            },
        );
        row(
            &mut rows,
            "residual + r·r",
            traffic::RESIDUAL as f64,
            &mut || {
                be.residual(&g, p, &gu, &gu, &mut v);
            },
        );
        row(
            &mut rows,
            "precondition + dots",
            traffic::PRECONDITION as f64,
            &mut || {
                be.precondition(&g, p, &gu, &mut v);
            },
        );
        {
            // PCG's kernels on its 16-bit vectors, and one iteration as the solver runs it
            // (a batch of 8, per iteration).
            let mut w = PcgWork::new(be, d)?;
            let mut h = be.half_vector(d)?;
            let t_half = best_of(be, reps, &mut || {
                be.to_half(&gu, 1.0, &mut w.r);
            });
            push(
                &mut rows,
                "to 16 bits + r·r",
                traffic::TO_HALF as f64,
                t_half,
            );
            be.to_half(&g, 1.0, &mut w.d);
            row(
                &mut rows,
                "apply (16-bit) + d·Ad",
                traffic::APPLY_HALF as f64,
                &mut || {
                    be.apply_half(&g, p, &w.d, &mut w.q);
                },
            );
            row(
                &mut rows,
                "residual (16-bit) + r·r",
                traffic::RESIDUAL_HALF as f64,
                &mut || {
                    be.residual_half(&g, p, &gu, &gu, 1.0, &mut h);
                },
            );
            let t_pre = best_of(be, reps, &mut || {
                be.precondition_half(&g, p, &w.r, &mut w.z);
            });
            push(
                &mut rows,
                "precondition (16-bit) + dots",
                traffic::PRECONDITION_HALF as f64,
                t_pre,
            );
            let mut x = be.vector(d)?;
            row(
                &mut rows,
                "cg update (16-bit) + dots",
                traffic::CG_UPDATE_HALF as f64,
                &mut || {
                    // α = 0: the same traffic and operations, and r stays as it is.
                    be.cg_update_half(&g, p, 0.0, 0.0, &w.d, &w.q, &mut x, &mut w.r, &mut h);
                },
            );
            row(
                &mut rows,
                "xpay (16-bit)",
                traffic::XPAY_HALF as f64,
                &mut || be.xpay_half(&w.z, 0.5, &mut h),
            );
            let mut cg = || {
                let rr = be.to_half(&gu, 1.0, &mut w.r);
                let [rz, _] = be.precondition_half(&g, p, &w.r, &mut w.z);
                std::mem::swap(&mut w.z, &mut w.d);
                be.cg_iterations(&g, p, CgState { rz, rr }, 0.0, 8, &mut x, &mut w);
            };
            let best = best_of(be, reps, &mut cg);
            // Less the set-up (a conversion and a preconditioner pass), measured above.
            let per = ((best - t_half - t_pre) / 8.0).max(1e-9);
            push(
                &mut rows,
                "PCG iteration",
                traffic::CG_ITERATION as f64,
                per,
            );
        }
        row(&mut rows, "xpay", traffic::XPAY as f64, &mut || {
            be.xpay(&gu, 0.5, &mut v2)
        });
        row(&mut rows, "dot", traffic::DOT as f64, &mut || {
            be.dot(&gu, &v2);
        });
        row(
            &mut rows,
            "all finite",
            traffic::ALL_FINITE as f64,
            &mut || {
                be.all_finite(&gu);
            },
        );
        row(
            &mut rows,
            "jacobi sweep",
            traffic::JACOBI_SWEEP as f64,
            &mut || be.jacobi_sweep(&g, p, 0.8, &gu, &v2, &mut v),
        );
        row(
            &mut rows,
            "vstep mask",
            traffic::VSTEP_MASK as f64 + m,
            &mut || {
                be.vstep_mask(&gu, 0.1, &mut mask);
            },
        );
        row(
            &mut rows,
            "add Dᵀv",
            traffic::ADD_DTV as f64 + m,
            &mut || be.add_dtv(&gu, &mask, 0.5, &mut v2),
        );
        row(&mut rows, "data rhs", traffic::DATA_RHS as f64, &mut || {
            be.data_rhs(&g, &ga, &gb, &mut v2)
        });
        row(&mut rows, "warp", traffic::WARP as f64, &mut || {
            be.warp(&ga, &gu, 1.0, &mut s)
        });
        row(&mut rows, "compose", traffic::COMPOSE as f64, &mut || {
            be.compose(&gu, &g, &mut v)
        });
        row(&mut rows, "gradient", traffic::GRADIENT as f64, &mut || {
            be.gradient(&ga, &mut v)
        });
        row(
            &mut rows,
            "error (metric)",
            traffic::ERROR as f64,
            &mut || {
                be.error(&ga, &gb);
            },
        );
        row(&mut rows, "blend", traffic::BLEND as f64, &mut || {
            be.blend(&ga, &gb, 0.5, &mut s)
        });
        row(
            &mut rows,
            "project step",
            traffic::PROJECT_STEP as f64,
            &mut || be.project_step(&ga, &gb, 1.5, 0.5, &mut v),
        );
        {
            // The refinement's re-warp after a projection step: only the cells the step
            // moved (those near either surface) are looked up again.
            let mut moved = be.vector(d)?;
            be.project_step(&ga, &gb, 1.5, 0.5, &mut moved);
            let whole = l0flow_core::Frames::whole(d.nt);
            row(
                &mut rows,
                "rewarp (moved cells)",
                traffic::REWARP as f64,
                &mut || be.rewarp_frames(&ga, &gu, &moved, 1.0, whole, &mut s),
            );
        }
        {
            // The in-between's forward splat (docs/method.md §7), one direction at α = 0.5; the
            // accumulators are reused across repetitions (the same work each time).
            let whole = l0flow_core::Frames::whole(d.nt);
            // A clamped level set's far air is one value: b capped at −4 (two thirds of its
            // cells at 64⁴, as 68–73 % of the real 64⁴ takes' cells are), with that as the
            // sources' ceiling, as the in-between makes its splat.
            let capped = Field4::from_vec(d, b.data().iter().map(|v| v.min(-4.0)).collect())?;
            let mut sp = be.splat(d, capped.max_value())?;
            let gb = be.upload_scalar_owned(capped)?;
            row(
                &mut rows,
                "splat key",
                traffic::SPLAT_KEY as f64,
                &mut || be.splat_key(&mut sp, &gb, &gu, 0.5, whole),
            );
            row(
                &mut rows,
                "splat accumulate",
                traffic::SPLAT_ACCUMULATE as f64,
                &mut || {
                    be.splat_accumulate(
                        &mut sp,
                        &gb,
                        &gu,
                        0.5,
                        1.0,
                        l0flow_core::interpolate::ACCEPT,
                        whole,
                    )
                },
            );
            // The same sources as a list (how a block takes the far-moving sources of
            // frames outside its dense window): every cell, with its cell's coordinates.
            let (lp, la, lu) = {
                let (hp, hu) = (be.download_scalar(&gb)?, be.download_vector(&gu)?);
                let n = Dims::new(d.len(), 1, 1, 1);
                let at = [0, 1, 2, 3].map(|k| {
                    (0..d.len())
                        .map(|i| d.coords(i)[k] as f32)
                        .collect::<Vec<f32>>()
                });
                let u = [0, 1, 2, 3].map(|k| hu.comp(k).to_vec());
                (
                    be.upload_scalar_owned(Field4::from_vec(n, hp.data().to_vec())?)?,
                    be.upload_vector_owned(VecField4::from_components(n, at)?)?,
                    be.upload_vector_owned(VecField4::from_components(n, u)?)?,
                )
            };
            row(
                &mut rows,
                "splat key list",
                traffic::SPLAT_KEY_LIST as f64,
                &mut || be.splat_key_list(&mut sp, &lp, &la, &lu, 0.5, whole),
            );
            row(
                &mut rows,
                "splat accum. list",
                traffic::SPLAT_ACCUMULATE_LIST as f64,
                &mut || {
                    be.splat_accumulate_list(
                        &mut sp,
                        &lp,
                        &la,
                        &lu,
                        0.5,
                        1.0,
                        l0flow_core::interpolate::ACCEPT,
                        whole,
                    )
                },
            );
            row(
                &mut rows,
                "splat resolve",
                traffic::SPLAT_RESOLVE as f64,
                &mut || be.splat_resolve(&sp, &mut v),
            );
            row(
                &mut rows,
                "fill holes",
                traffic::FILL_HOLES as f64,
                &mut || be.fill_holes(&v, Some(&gu), &mut v2),
            );
            // The in-between's passes as it runs them (in place, over the holes, on the
            // CPU), from a copy of the resolved flow so that every repetition fills the
            // same holes: counted at the copy's bytes, the holes' traffic on top.
            let mut v3 = be.vector(d)?;
            let mut failed = None;
            row(
                &mut rows,
                "copy + fill holes ×4",
                traffic::COPY_VECTOR as f64,
                &mut || {
                    be.copy_vector(&v, &mut v3);
                    let passes = l0flow_core::interpolate::FILL_PASSES;
                    if let Err(e) = be.fill_holes_passes(&mut v3, passes, &gu) {
                        failed = Some(e);
                    }
                },
            );
            if let Some(e) = failed {
                return Err(e.into());
            }
        }
        let mut coarse = be.scalar(d.halved())?;
        row(&mut rows, "restrict", traffic::RESTRICT, &mut || {
            be.restrict(&ga, 0.5, &mut coarse)
        });
        let coarse_v = be.vector(d.halved())?;
        row(&mut rows, "prolong", traffic::PROLONG as f64, &mut || {
            be.prolong(&coarse_v, &mut v)
        });
        be.check()?;
        Ok(BackendTable {
            backend: be.describe(),
            cells: d.len(),
            rows,
        })
    }
}

/// The best of `reps` timed runs of `f`, each waited for, after one untimed run.
fn best_of<B: Backend>(be: &B, reps: usize, f: &mut dyn FnMut()) -> f64 {
    f();
    be.finish();
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        f();
        be.finish();
        best = best.min(t.elapsed().as_secs_f64());
    }
    best
}

fn print_table(t: &BackendTable, copy_bw: f64) {
    println!("backend {}  ({} cells)", t.backend, t.cells);
    println!(
        "{:<22} {:>10} {:>10} {:>9} {:>8}",
        "kernel", "ms", "bytes/cell", "GB/s", "% copy"
    );
    for r in &t.rows {
        println!(
            "{:<22} {:>10.3} {:>10} {:>9.2} {:>7.0}%",
            r.kernel,
            1e3 * r.seconds,
            r.bytes_per_cell,
            r.bytes_per_second / 1e9,
            100.0 * r.bytes_per_second / copy_bw
        );
    }
}

pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    if a.size == 0 {
        anyhow::bail!("--size must be at least 1");
    }
    let copy_bw = copy_bandwidth(5);
    let update_bw = update_bandwidth(5);
    println!(
        "host copy bandwidth: {:.1} GB/s (read + write, {} threads, 256 MiB buffers); \
         in-place update a += s·b: {:.1} GB/s",
        copy_bw / 1e9,
        rayon::current_num_threads(),
        update_bw / 1e9
    );
    let job = |size| BenchJob {
        size,
        reps: a.reps.max(1),
        copy_bw,
    };
    let tables = if a.compare {
        let cpu = with_backend(BackendChoice::Cpu, job(a.size))?;
        let gpu = with_backend(BackendChoice::Gpu, job(a.size))?;
        vec![cpu, gpu]
    } else {
        vec![with_backend(a.backend, job(a.size))?]
    };
    for t in &tables {
        print_table(t, copy_bw);
    }
    if let [cpu, gpu] = &tables[..] {
        println!("{:<22} {:>12}", "kernel", "gpu / cpu time");
        for (c, g) in cpu.rows.iter().zip(&gpu.rows) {
            println!("{:<22} {:>12.2}", c.kernel, g.seconds / c.seconds);
        }
    }
    if let Some(path) = &a.json {
        let doc = serde_json::json!({
            "size": a.size,
            "copy_bandwidth": copy_bw,
            "update_bandwidth": update_bw,
            "threads": rayon::current_num_threads(),
            "tables": tables,
        });
        l0flow_core::io::atomic::write_bytes(path, serde_json::to_string_pretty(&doc)?.as_bytes())?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}
