//! Measures a geometric multigrid V-cycle as the preconditioner of the u-step's conjugate
//! gradients against the block-Jacobi (Sherman–Morrison) preconditioner l0flow ships,
//! on a real u-step system, CPU backend: time and iterations to a relative residual.
//!
//! ```sh
//! cargo run --release --example multigrid_preconditioner -- A_DIR B_DIR [--levels N]
//! ```
//!
//! The system is the finest level's first one: band-clamped A and B (band 5), `g` the
//! gradient of A, right-hand side `g (A − B)`, `β_T = 0.01`, `β = 0.5` (the defaults).
//!
//! The V-cycle: damped block-Jacobi smoothing (ω = 0.8, ν sweeps before and after),
//! restriction by averaging 2⁴ children, quadrilinear prolongation, and re-discretised
//! coarse operators `ḡḡᵀ + β_T I + (β/4) L` (ḡ the averaged gradient; `L` in cell units
//! loses a factor 4 per halving), with 30 sweeps on the coarsest grid. Restriction is
//! not exactly the prolongation's transpose, so the outer iteration is flexible CG
//! (Polak–Ribière β), which tolerates a preconditioner that is not exactly symmetric.
//! Even grid sizes only (each level halves exactly).

use std::path::PathBuf;
use std::time::Instant;

use l0flow::core::io::{load, LoadOptions};
use l0flow::core::kernels::ustep::{self, OpParams};
use l0flow::core::kernels::{band, grad, resample};
use l0flow::core::solve::{pcg::pcg, LinearWork};
use l0flow::core::{cpu::CpuBackend, Field4, VecField4};
use rayon::prelude::*;

/// One grid of the hierarchy: its operator and scratch.
struct Level {
    g: VecField4,
    p: OpParams,
    b: VecField4,
    x: VecField4,
    r: VecField4,
    tmp: VecField4,
}

impl Level {
    fn new(g: VecField4, p: OpParams) -> Self {
        let d = g.dims();
        Level {
            g,
            p,
            b: VecField4::zeros(d),
            x: VecField4::zeros(d),
            r: VecField4::zeros(d),
            tmp: VecField4::zeros(d),
        }
    }
}

/// `coarse = mean of the 2⁴ children`, per component (even sizes).
fn restrict_vec(fine: &VecField4, coarse: &mut VecField4) {
    let (fd, cd) = (fine.dims(), coarse.dims());
    assert_eq!(fd.halved(), cd);
    for c in 0..4 {
        let src = fine.comp(c);
        coarse
            .comp_mut(c)
            .par_chunks_mut(cd.nx * cd.ny)
            .enumerate()
            .for_each(|(tz, plane)| {
                let (t, z) = (tz / cd.nz, tz % cd.nz);
                for y in 0..cd.ny {
                    for x in 0..cd.nx {
                        let mut acc = 0.0f32;
                        for ft in 2 * t..2 * t + 2 {
                            for fz in 2 * z..2 * z + 2 {
                                for fy in 2 * y..2 * y + 2 {
                                    let i = fd.idx(2 * x, fy, fz, ft);
                                    acc += src[i] + src[i + 1];
                                }
                            }
                        }
                        plane[y * cd.nx + x] = acc / 16.0;
                    }
                }
            });
    }
}

/// The preconditioner `z = V(r)`: one V-cycle from zero on `levels[k..]`.
fn vcycle(levels: &mut [Level], nu: usize, coarse_sweeps: usize) {
    let omega = 0.8;
    let (head, tail) = levels.split_first_mut().expect("a level");
    head.x.fill_zero();
    let sweeps = if tail.is_empty() { coarse_sweeps } else { nu };
    for _ in 0..sweeps {
        ustep::jacobi_sweep(&head.g, head.p, omega, &head.b, &head.x, &mut head.tmp);
        std::mem::swap(&mut head.x, &mut head.tmp);
    }
    if tail.is_empty() {
        return;
    }
    ustep::residual(&head.g, head.p, &head.b, &head.x, &mut head.r);
    restrict_vec(&head.r, &mut tail[0].b);
    vcycle(tail, nu, coarse_sweeps);
    // x += P e, P quadrilinear (`prolong` doubles, for deformations: halve it back).
    resample::prolong(&tail[0].x, &mut head.tmp);
    for c in 0..4 {
        head.x
            .comp_mut(c)
            .par_iter_mut()
            .zip(head.tmp.comp(c).par_iter())
            .for_each(|(x, e)| *x += 0.5 * e);
    }
    for _ in 0..nu {
        ustep::jacobi_sweep(&head.g, head.p, omega, &head.b, &head.x, &mut head.tmp);
        std::mem::swap(&mut head.x, &mut head.tmp);
    }
}

/// Flexible PCG with the V-cycle: iterations and seconds to `|r| ≤ tol |b|`.
fn mg_pcg(
    levels: &mut [Level],
    b: &VecField4,
    tol: f64,
    nu: usize,
    max: usize,
) -> (usize, f64, f64) {
    let t0 = Instant::now();
    let d = b.dims();
    let (g, p) = (levels[0].g.clone(), levels[0].p);
    let (mut x, mut r, mut q) = (VecField4::zeros(d), b.clone(), VecField4::zeros(d));
    let bb = ustep::dot(b, b);
    let target = tol * tol * bb;
    let precondition = |levels: &mut [Level], r: &VecField4| {
        levels[0].b = r.clone();
        vcycle(levels, nu, 30);
        levels[0].x.clone()
    };
    let mut z = precondition(levels, &r);
    let mut dir = z.clone();
    let mut rz = ustep::dot(&r, &z);
    let mut k = 0;
    let mut rr = bb;
    while k < max && rr > target {
        let dq = ustep::apply(&g, p, &dir, &mut q);
        let alpha = (rz / dq) as f32;
        for c in 0..4 {
            for (xi, di) in x.comp_mut(c).iter_mut().zip(dir.comp(c)) {
                *xi += alpha * di;
            }
            for (ri, qi) in r.comp_mut(c).iter_mut().zip(q.comp(c)) {
                *ri -= alpha * qi;
            }
        }
        rr = ustep::dot(&r, &r);
        k += 1;
        if rr <= target {
            break;
        }
        let z_new = precondition(levels, &r);
        // Polak–Ribière: β = r·(z_new − z) / (r_old·z_old).
        let beta = ((ustep::dot(&r, &z_new) - ustep::dot(&r, &z)) / rz) as f32;
        rz = ustep::dot(&r, &z_new);
        z = z_new;
        ustep::xpay(&z, beta, &mut dir);
    }
    std::hint::black_box(&x);
    (k, t0.elapsed().as_secs_f64(), (rr / bb).sqrt())
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let default = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/droplets");
    let (a_dir, b_dir) = match &args[..] {
        [a, b, ..] => (PathBuf::from(a), PathBuf::from(b)),
        _ => (default.join("A"), default.join("B")),
    };
    let get = |p: &PathBuf| load(p, LoadOptions::default()).expect("loading").field;
    let (a, b) = (get(&a_dir), get(&b_dir));
    let d = a.dims();
    assert!(
        d.as_array().iter().all(|n| n % 8 == 0),
        "this experiment needs sizes divisible by 8, got {d}"
    );
    let (mut sa, mut sb) = (Field4::zeros(d), Field4::zeros(d));
    band::clamp_band(&a, 5.0, &mut sa);
    band::clamp_band(&b, 5.0, &mut sb);
    let mut g = VecField4::zeros(d);
    grad::gradient(&sa, &mut g);
    let mut rhs = VecField4::zeros(d);
    ustep::data_rhs(&g, &sa, &sb, &mut rhs);
    let p = OpParams {
        beta_t: 0.01,
        beta: 0.5,
    };
    println!("system: {d}, β_T = {}, β = {}", p.beta_t, p.beta);

    // The hierarchy: down to a shortest axis of 8.
    let mut levels = vec![Level::new(g.clone(), p)];
    while levels.last().unwrap().g.dims().min_axis() > 8 {
        let last = levels.last().unwrap();
        let cd = last.g.dims().halved();
        let mut gc = VecField4::zeros(cd);
        restrict_vec(&last.g, &mut gc);
        let pc = OpParams {
            beta_t: last.p.beta_t,
            beta: last.p.beta / 4.0,
        };
        levels.push(Level::new(gc, pc));
    }
    println!(
        "V-cycle levels: {}",
        levels
            .iter()
            .map(|l| l.g.dims().nx.to_string())
            .collect::<Vec<_>>()
            .join(" → ")
    );

    println!(
        "{:<28} {:>6} {:>6} {:>9} {:>10}",
        "preconditioner", "tol", "iters", "seconds", "rel. res."
    );
    // Every buffer is touched once before anything is timed (first-touch page faults
    // of 268 MB vectors would otherwise land in the first rows).
    let be = CpuBackend;
    let mut w = LinearWork::new(&be, d).unwrap();
    let mut x = VecField4::zeros(d);
    pcg(&be, &g, p, &rhs, &mut x, true, &mut w, 0.5, 5).unwrap();
    mg_pcg(&mut levels, &rhs, 0.5, 1, 2);
    for tol in [1e-2, 1e-3, 1e-4] {
        x.fill_zero();
        let t0 = Instant::now();
        let s = pcg(&be, &g, p, &rhs, &mut x, true, &mut w, tol, 5000).unwrap();
        let secs = t0.elapsed().as_secs_f64();
        println!(
            "{:<28} {:>6.0e} {:>6} {:>9.3} {:>10.2e}",
            "block-Jacobi PCG (shipped)", tol, s.iterations, secs, s.rel_residual
        );
        for nu in [1, 2] {
            let (k, secs, rel) = mg_pcg(&mut levels, &rhs, tol, nu, 500);
            println!(
                "{:<28} {:>6.0e} {:>6} {:>9.3} {:>10.2e}",
                format!("V({nu},{nu}) multigrid FPCG"),
                tol,
                k,
                secs,
                rel
            );
        }
    }
}
