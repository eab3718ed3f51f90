//! Preconditioned conjugate gradients with the block-Jacobi (Sherman–Morrison)
//! preconditioner (SPEC §4.3), over [`Backend`]. Three kernel passes per iteration:
//! `q = A d` (+ `d·q`), the fused update (`x`, `r`, `z = M⁻¹ r`, + `r·z`, `r·r`), and
//! `d = z + β d`. The iterations run in batches ([`LinearOps::cg_iterations`]) so that a
//! device backend reads its scalars back once per batch.

use super::{LinearWork, SolveStats};
use crate::backend::{Backend, CgBatch, CgState, LinearOps};
use crate::error::{Error, Result};
use crate::kernels::ustep::OpParams;

/// Iterations before the first convergence check.
const FIRST_BATCH: usize = 4;
/// The most iterations between two convergence checks.
const MAX_BATCH: usize = 16;

/// Iterations to run before the next check: as many as the residual's mean rate of decay
/// so far predicts are still needed (CG's decay is close to geometric), at least one.
/// This only schedules read-backs: every backend stops after the same iteration.
fn next_batch(rr0: f64, rr: f64, target: f64, k: usize) -> usize {
    if k == 0 || rr.is_nan() || rr <= 0.0 || rr >= rr0 {
        return MAX_BATCH;
    }
    let rate = (rr / rr0).ln() / k as f64; // < 0
    let left = (target / rr).ln() / rate;
    if left.is_finite() {
        (left.ceil() as usize).clamp(1, MAX_BATCH)
    } else {
        MAX_BATCH
    }
}

/// Solves `A x = b` to `|r| ≤ tol·|b|` or `max_iter` iterations, starting from `x`.
/// `x_is_zero` says the caller knows `x = 0`: the first residual is then `b` itself, and
/// the operator pass that would compute `b − A·0` is skipped (the same values, up to the
/// sign of zeros, which no iterate inherits; the first `r·r` is `b·b` as [`LinearOps::dot`]
/// sums it, which only schedules the first convergence check).
#[allow(clippy::too_many_arguments)]
pub fn pcg<B: Backend>(
    be: &B,
    g: &B::Vector,
    p: OpParams,
    b: &B::Vector,
    x: &mut B::Vector,
    x_is_zero: bool,
    w: &mut LinearWork<B::Vector>,
    tol: f64,
    max_iter: usize,
) -> Result<SolveStats> {
    let bb = match super::rhs_norm2(be, b, x)? {
        Some(bb) => bb,
        None => return Ok(SolveStats::solved()),
    };
    let mut rr = if x_is_zero {
        be.copy_vector(b, &mut w.r);
        bb
    } else {
        be.residual(g, p, b, x, &mut w.r)
    };
    let [mut rz, _] = be.precondition(g, p, &w.r, &mut w.z);
    // d = z: a swap instead of a copy (the first update writes z before anything reads it).
    std::mem::swap(&mut w.z, &mut w.d);
    let target = tol * tol * bb;
    let rr0 = rr;
    let mut k = 0;
    let mut batch = FIRST_BATCH;
    while k < max_iter && rr > target {
        if crate::cancel::requested() {
            return Err(Error::Interrupted);
        }
        let n = batch.min(max_iter - k);
        let done = be.cg_iterations(g, p, CgState { rz, rr }, target, n, x, w);
        k += done.iterations;
        (rz, rr) = (done.state.rz, done.state.rr);
        if let Some(dq) = done.breakdown {
            // A is SPD, so d·Ad ≤ 0 means d vanished or the numbers broke down.
            if dq.is_finite() {
                break;
            }
            return Err(Error::Numerical(format!(
                "CG breakdown at iteration {k} (d·Ad = {dq})"
            )));
        }
        batch = next_batch(rr0, rr, target, k);
    }
    let rel = (rr / bb).sqrt();
    Ok(SolveStats {
        iterations: k,
        rel_residual: rel,
        converged: rr <= target,
    })
}

/// [`LinearOps::cg_iterations`] with the scalars on the host: [`LinearOps::apply`],
/// [`LinearOps::cg_update`] and [`LinearOps::xpay`] per iteration (the CPU backend's, and
/// the CPU twin of `shaders/cg.wgsl`, which stops after the same iteration).
#[allow(clippy::too_many_arguments)]
pub fn cg_iterations_on_host<B: LinearOps>(
    be: &B,
    g: &B::Vector,
    p: OpParams,
    s: CgState,
    target: f64,
    n: usize,
    x: &mut B::Vector,
    w: &mut LinearWork<B::Vector>,
) -> CgBatch {
    let mut s = s;
    for k in 0..n {
        let dq = be.apply(g, p, &w.d, &mut w.q);
        if dq.is_nan() || dq <= 0.0 {
            return CgBatch {
                iterations: k,
                state: s,
                breakdown: Some(dq),
            };
        }
        let alpha = (s.rz / dq) as f32;
        let [rz_new, rr_new] = be.cg_update(g, p, alpha, &w.d, &w.q, x, &mut w.r, &mut w.z);
        let beta = (rz_new / s.rz) as f32;
        s = CgState {
            rz: rz_new,
            rr: rr_new,
        };
        be.xpay(&w.z, beta, &mut w.d);
        if s.rr <= target {
            return CgBatch {
                iterations: k + 1,
                state: s,
                breakdown: None,
            };
        }
    }
    CgBatch {
        iterations: n,
        state: s,
        breakdown: None,
    }
}
