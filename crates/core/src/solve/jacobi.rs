//! Damped block-Jacobi iteration (docs/method.md §4.3), over [`Backend`]: the simple smoother, and
//! the check that PCG solves the same system. The residual is measured every
//! [`CHECK_EVERY`] sweeps to keep reductions (and GPU read-backs) rare.

use super::{F32Work, SolveStats};
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::kernels::ustep::OpParams;

/// Sweeps between residual checks.
pub const CHECK_EVERY: usize = 8;

/// Sweeps `x ← (1 − ω) x + ω M⁻¹ (b + β Σ_n x_n)` until `|r| ≤ tol·|b|` or `max_iter`.
#[allow(clippy::too_many_arguments)]
pub fn jacobi<B: Backend>(
    be: &B,
    g: &B::Vector,
    p: OpParams,
    omega: f32,
    b: &B::Vector,
    x: &mut B::Vector,
    w: &mut F32Work<B::Vector>,
    tol: f64,
    max_iter: usize,
) -> Result<SolveStats> {
    let bb = match super::rhs_norm2(be, b, x)? {
        Some(bb) => bb,
        None => return Ok(SolveStats::solved()),
    };
    let target = tol * tol * bb;
    let mut rr = be.residual(g, p, b, x, &mut w.r);
    let mut k = 0;
    while k < max_iter && rr > target {
        if crate::cancel::requested() {
            return Err(Error::Interrupted);
        }
        let sweeps = CHECK_EVERY.min(max_iter - k);
        for _ in 0..sweeps {
            be.jacobi_sweep(g, p, omega, b, x, &mut w.z);
            std::mem::swap(x, &mut w.z);
        }
        k += sweeps;
        rr = be.residual(g, p, b, x, &mut w.r);
        if !rr.is_finite() {
            return Err(Error::Numerical(format!(
                "Jacobi diverged after {k} sweeps"
            )));
        }
    }
    Ok(SolveStats {
        iterations: k,
        rel_residual: (rr / bb).sqrt(),
        converged: rr <= target,
    })
}
