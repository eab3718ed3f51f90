//! Solvers written once over [`Backend`]: the linear u-step solves ([`pcg`], [`jacobi`])
//! and the increment solves of one residual iteration ([`l2`], [`l0`]).

pub mod jacobi;
pub mod l0;
pub mod l2;
pub mod mg;
pub mod pcg;

use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::field::Dims;
use crate::kernels::ustep::OpParams;
use crate::params::{LinearSolver, Params};

/// Scratch vectors of a linear solve, allocated once per level. `V` is a backend's vector
/// type ([`Buffers::Vector`](crate::backend::Buffers::Vector)).
pub struct LinearWork<V> {
    /// The residual `b − A x`.
    pub r: V,
    /// The preconditioned residual `M⁻¹ r` (PCG), or the next iterate (Jacobi).
    pub z: V,
    /// The search direction (PCG).
    pub d: V,
    /// `A d` (PCG).
    pub q: V,
    /// The multigrid hierarchy below this grid, made on the first multigrid solve.
    pub mg: Option<mg::Hierarchy<V>>,
    /// This grid.
    pub dims: Dims,
}

impl<V> LinearWork<V> {
    /// Allocates the scratch for a grid.
    pub fn new<B: Backend<Vector = V>>(be: &B, dims: Dims) -> Result<Self> {
        Ok(LinearWork {
            r: be.vector(dims)?,
            z: be.vector(dims)?,
            d: be.vector(dims)?,
            q: be.vector(dims)?,
            mg: None,
            dims,
        })
    }
}

/// What a linear solve did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveStats {
    /// Iterations run.
    pub iterations: usize,
    /// Final relative residual `|b − A x| / |b|`.
    pub rel_residual: f64,
    /// The residual reached the tolerance within the iteration limit.
    pub converged: bool,
}

impl SolveStats {
    /// A solve with nothing to do (`b = 0`, so `x = 0`).
    pub fn solved() -> Self {
        SolveStats {
            iterations: 0,
            rel_residual: 0.0,
            converged: true,
        }
    }
}

/// `b·b` for a solve to start from; `None` when `b = 0` (then `x` is set to 0, the exact
/// solution); an error when `b` is not finite.
fn rhs_norm2<B: Backend>(be: &B, b: &B::Vector, x: &mut B::Vector) -> Result<Option<f64>> {
    let bb = be.dot(b, b);
    if bb == 0.0 {
        be.zero_vector(x);
        return Ok(None);
    }
    if !bb.is_finite() {
        return Err(Error::Numerical("the right-hand side is not finite".into()));
    }
    Ok(Some(bb))
}

/// Solves `A(p) x = b` with the solver chosen in `params`, warm-started from `x`.
pub fn linear_solve<B: Backend>(
    be: &B,
    params: &Params,
    g: &B::Vector,
    p: OpParams,
    b: &B::Vector,
    x: &mut B::Vector,
    work: &mut LinearWork<B::Vector>,
) -> Result<SolveStats> {
    solve_from(be, params, g, p, b, x, false, work)
}

/// [`linear_solve`] from `x = 0` (which it sets): the same solution, and one operator
/// pass fewer for PCG, which starts from the residual `b`.
pub fn linear_solve_from_zero<B: Backend>(
    be: &B,
    params: &Params,
    g: &B::Vector,
    p: OpParams,
    b: &B::Vector,
    x: &mut B::Vector,
    work: &mut LinearWork<B::Vector>,
) -> Result<SolveStats> {
    be.zero_vector(x);
    solve_from(be, params, g, p, b, x, true, work)
}

#[allow(clippy::too_many_arguments)]
fn solve_from<B: Backend>(
    be: &B,
    params: &Params,
    g: &B::Vector,
    p: OpParams,
    b: &B::Vector,
    x: &mut B::Vector,
    x_is_zero: bool,
    work: &mut LinearWork<B::Vector>,
) -> Result<SolveStats> {
    let stats = match params.solver {
        LinearSolver::Pcg => pcg::pcg(
            be,
            g,
            p,
            b,
            x,
            x_is_zero,
            work,
            params.tol as f64,
            params.max_linear_iters,
        )?,
        LinearSolver::Multigrid => {
            if work.mg.is_none() {
                work.mg = Some(mg::Hierarchy::new(be, work.dims)?);
            }
            // Take the hierarchy out for the solve (it and the vectors are disjoint).
            let mut h = work.mg.take().expect("made above");
            let s = mg::mg_pcg(
                be,
                g,
                p,
                b,
                x,
                work,
                &mut h,
                params.mg_sweeps,
                params.tol as f64,
                params.max_linear_iters,
            );
            work.mg = Some(h);
            s?
        }
        LinearSolver::Jacobi => jacobi::jacobi(
            be,
            g,
            p,
            params.jacobi_omega,
            b,
            x,
            work,
            params.tol as f64,
            params.max_linear_iters,
        )?,
    };
    if !stats.rel_residual.is_finite() {
        return Err(Error::Numerical(format!(
            "the linear solve diverged (residual {}) after {} iterations",
            stats.rel_residual, stats.iterations
        )));
    }
    Ok(stats)
}
