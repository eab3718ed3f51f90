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

use std::time::Instant;

use l0flow::core::solve::{linear_solve, linear_solve_from_zero, mg, LinearWork};
use l0flow::core::{cpu::CpuBackend, LinearSolver, Params, VecField4};

#[path = "support/ustep_system.rs"]
mod ustep_system;

fn main() {
    let ustep_system::System { dims: d, g, rhs, p } = ustep_system::from_args();
    let be = CpuBackend;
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
    let mut w = LinearWork::<CpuBackend>::new(d);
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
