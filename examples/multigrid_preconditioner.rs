//! Measures the multigrid-preconditioned CG that l0flow ships (`--solver mg`,
//! [`l0flow::core::solve::mg`]) against the block-Jacobi (Sherman–Morrison) PCG
//! (`--solver pcg`) on a real u-step system, CPU backend: time and iterations to a
//! relative residual.
//!
//! ```sh
//! cargo run --release --example multigrid_preconditioner -- A_DIR B_DIR
//! ```
//!
//! The system is the finest level's first one: band-clamped A and B (band 5), `g` the
//! gradient of A, right-hand side `g (A − B)`, `β_T = 0.01`, `β = 0.5` (the defaults).
//! Both solvers run through [`linear_solve`], the entry point the pipeline uses, so this
//! measures the shipped V-cycle (ν = `mg_sweeps` sweeps before and after each correction).

use std::path::PathBuf;
use std::time::Instant;

use l0flow::core::backend::prelude::*;
use l0flow::core::io::{load, LoadOptions};
use l0flow::core::kernels::ustep::OpParams;
use l0flow::core::solve::{linear_solve, linear_solve_from_zero, mg, LinearWork};
use l0flow::core::{cpu::CpuBackend, Field4, LinearSolver, Params, VecField4};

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
    let be = CpuBackend;
    let (mut sa, mut sb) = (Field4::zeros(d), Field4::zeros(d));
    be.clamp_band(&a, 5.0, &mut sa);
    be.clamp_band(&b, 5.0, &mut sb);
    let mut g = VecField4::zeros(d);
    be.gradient(&sa, &mut g);
    let mut rhs = VecField4::zeros(d);
    be.data_rhs(&g, &sa, &sb, &mut rhs);
    let p = OpParams {
        beta_t: 0.01,
        beta: 0.5,
    };
    println!("system: {d}, β_T = {}, β = {}", p.beta_t, p.beta);
    println!(
        "V-cycle levels: {}",
        std::iter::once(d)
            .chain(mg::coarse_dims(d))
            .map(|l| l.nx.to_string())
            .collect::<Vec<_>>()
            .join(" → ")
    );
    println!(
        "{:<28} {:>6} {:>6} {:>9} {:>10}",
        "preconditioner", "tol", "iters", "seconds", "rel. res."
    );
    let mut w = LinearWork::new(&be, d).unwrap();
    let mut x = VecField4::zeros(d);
    let params = |solver, tol: f32, nu| Params {
        solver,
        tol,
        mg_sweeps: nu,
        max_linear_iters: 5000,
        ..Params::default()
    };
    // Every buffer (the hierarchy's too) is touched once before anything is timed
    // (first-touch page faults of 268 MB vectors would otherwise land in the first rows).
    for solver in [LinearSolver::Pcg, LinearSolver::Multigrid] {
        linear_solve_from_zero(&be, &params(solver, 0.5, 1), &g, p, &rhs, &mut x, &mut w).unwrap();
    }
    for tol in [1e-2, 1e-3, 1e-4] {
        let runs = [
            ("block-Jacobi PCG".to_string(), LinearSolver::Pcg, 1),
            (
                "V(1,1) multigrid FPCG".to_string(),
                LinearSolver::Multigrid,
                1,
            ),
            (
                "V(2,2) multigrid FPCG".to_string(),
                LinearSolver::Multigrid,
                2,
            ),
        ];
        for (name, solver, nu) in runs {
            x.fill_zero();
            let t0 = Instant::now();
            let s =
                linear_solve(&be, &params(solver, tol, nu), &g, p, &rhs, &mut x, &mut w).unwrap();
            println!(
                "{:<28} {:>6.0e} {:>6} {:>9.3} {:>10.2e}",
                name,
                tol,
                s.iterations,
                t0.elapsed().as_secs_f64(),
                s.rel_residual
            );
        }
    }
}
