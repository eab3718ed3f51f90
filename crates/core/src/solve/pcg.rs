//! Preconditioned conjugate gradients with the block-Jacobi (Sherman–Morrison)
//! preconditioner (SPEC §4.3), over [`Backend`]. Three kernel passes per iteration:
//! `q = A d` (+ `d·q`), the fused update (`x`, `r`, `z = M⁻¹ r`, + `r·z`, `r·r`), and
//! `d = z + β d`. Only those scalars are read back.

use super::{LinearWork, SolveStats};
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::kernels::ustep::OpParams;

/// Solves `A x = b` to `|r| ≤ tol·|b|` or `max_iter` iterations, starting from `x`.
pub fn pcg<B: Backend>(
    be: &B,
    g: &B::Vector,
    p: OpParams,
    b: &B::Vector,
    x: &mut B::Vector,
    w: &mut LinearWork<B>,
    tol: f64,
    max_iter: usize,
) -> Result<SolveStats> {
    let bb = be.dot(b, b);
    if bb == 0.0 {
        be.zero_vector(x);
        return Ok(SolveStats {
            iterations: 0,
            rel_residual: 0.0,
            converged: true,
        });
    }
    if !bb.is_finite() {
        return Err(Error::Numerical("the right-hand side is not finite".into()));
    }
    let mut rr = be.residual(g, p, b, x, &mut w.r);
    let [mut rz, _] = be.precondition(g, p, &w.r, &mut w.z);
    be.copy_vector(&w.z, &mut w.d);
    let target = tol * tol * bb;
    let mut k = 0;
    while k < max_iter && rr > target {
        if crate::cancel::requested() {
            return Err(Error::Interrupted);
        }
        let dq = be.apply(g, p, &w.d, &mut w.q);
        if !(dq > 0.0) {
            // A is SPD, so d·Ad ≤ 0 means d vanished or the numbers broke down.
            if dq.is_finite() {
                break;
            }
            return Err(Error::Numerical(format!(
                "CG breakdown at iteration {k} (d·Ad = {dq})"
            )));
        }
        let alpha = (rz / dq) as f32;
        let [rz_new, rr_new] = be.cg_update(g, p, alpha, &w.d, &w.q, x, &mut w.r, &mut w.z);
        rr = rr_new;
        let beta = (rz_new / rz) as f32;
        rz = rz_new;
        be.xpay(&w.z, beta, &mut w.d);
        k += 1;
    }
    let rel = (rr / bb).sqrt();
    Ok(SolveStats {
        iterations: k,
        rel_residual: rel,
        converged: rr <= target,
    })
}
