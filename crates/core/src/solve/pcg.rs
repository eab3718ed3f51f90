//! Preconditioned conjugate gradients with the block-Jacobi (Sherman–Morrison)
//! preconditioner (docs/method.md §4.3), over [`Backend`]. Three kernel passes per iteration:
//! `q = A d` (+ `d·q`), the fused update (`x`, `r`, `z = M⁻¹ r`, + `r·z`, `r·r`), and
//! `d = z + β d`. The iterations run in batches ([`LinearOps::cg_iterations`]) so that a
//! device backend reads its scalars back once per batch.
//!
//! `r`, `z`, `d` and `q` are stored in 16-bit floats, `x` and `b` in f32, every operation
//! in f32 ([`crate::kernels::half_cg`]): an iteration moves 144 bytes a cell instead of
//! 224, and these kernels are bound by memory traffic. The 16-bit vectors hold their
//! values divided by a power of two near `b`'s RMS (exact scaling), so the precision
//! does not depend on the units of the inputs. On the u-step's systems this converges in
//! the same number of iterations as f32 storage (measured 2026-12-20).

use super::{PcgWork, SolveStats};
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

/// How far one cycle of iterations lowers the residual at most: the updated 16-bit
/// residual tracks `b − A x` to about 4·10⁻⁴ of where the cycle started (f16 keeps 11
/// bits; measured 1.06·10⁻³ true against 10⁻³ updated on the 64⁴ u-step), so below this
/// the true residual is made again, at a new scale, and CG restarts from it. The default
/// tolerance (2·10⁻²) never gets here.
const CYCLE_GAIN: f64 = 2e-3;

/// Solves `A x = b` to `|r| ≤ tol·|b|` or `max_iter` iterations, starting from `x`.
/// `x_is_zero` says the caller knows `x = 0`: the first residual is then `b` itself
/// (scaled to 16 bits), and the operator pass that would compute `b − A·0` is skipped
/// (the same values, up to the sign of zeros, which no iterate inherits).
///
/// A tolerance tighter than one cycle reaches (`CYCLE_GAIN`) takes several cycles, each
/// starting from the true residual `b − A x` at its own scale (residual replacement), so
/// the tolerance is met by the true residual, not only by the updated one.
#[allow(clippy::too_many_arguments)]
pub fn pcg<B: Backend>(
    be: &B,
    g: &B::Vector,
    p: OpParams,
    b: &B::Vector,
    x: &mut B::Vector,
    x_is_zero: bool,
    w: &mut PcgWork<B::HalfVector>,
    tol: f64,
    max_iter: usize,
) -> Result<SolveStats> {
    let bb = match super::rhs_norm2(be, b, x)? {
        Some(bb) => bb,
        None => return Ok(SolveStats::solved()),
    };
    let cells = be.vector_dims(b).len();
    // Residual norms below are of the f32 (unscaled) vectors unless said.
    let target = tol * tol * bb;
    let mut rr_est = bb;
    let mut k = 0;
    let mut first = true;
    loop {
        w.scale = scale_for(rr_est, cells);
        let s2 = (w.scale as f64) * (w.scale as f64);
        let inv = 1.0 / w.scale;
        // Of the scaled vectors, as every scalar CG carries.
        let rr_start = if first && x_is_zero {
            be.to_half(b, inv, &mut w.r)
        } else {
            be.residual_half(g, p, b, x, inv, &mut w.r)
        };
        if !first && rr_start * s2 <= target {
            return Ok(stats(k, rr_start * s2, bb, target));
        }
        first = false;
        let [mut rz, _] = be.precondition_half(g, p, &w.r, &mut w.z);
        // d = z: a swap instead of a copy (the first update writes z before anything reads
        // it).
        std::mem::swap(&mut w.z, &mut w.d);
        let floor = CYCLE_GAIN * CYCLE_GAIN * rr_start;
        let cycle_target = (target / s2).max(floor);
        let mut rr = rr_start;
        let (k0, mut batch) = (k, FIRST_BATCH);
        while k < max_iter && rr > cycle_target {
            if crate::cancel::requested() {
                return Err(Error::Interrupted);
            }
            let n = batch.min(max_iter - k);
            let done = be.cg_iterations(g, p, CgState { rz, rr }, cycle_target, n, x, w);
            k += done.iterations;
            (rz, rr) = (done.state.rz, done.state.rr);
            if let Some(dq) = done.breakdown {
                // A is SPD, so d·Ad ≤ 0 means d vanished or the numbers broke down.
                if dq.is_finite() {
                    return Ok(stats(k, rr * s2, bb, target));
                }
                return Err(Error::Numerical(format!(
                    "CG breakdown at iteration {k} (d·Ad = {dq})"
                )));
            }
            batch = next_batch(rr_start, rr, cycle_target, k - k0);
        }
        // Done when the tolerance bound the cycle (not its floor) and was met, or out of
        // iterations.
        if rr > cycle_target || floor < target / s2 || k >= max_iter {
            return Ok(stats(k, rr * s2, bb, target));
        }
        rr_est = rr * s2;
    }
}

/// A solve's statistics from its last `r·r` (unscaled).
fn stats(k: usize, rr: f64, bb: f64, target: f64) -> SolveStats {
    SolveStats {
        iterations: k,
        rel_residual: (rr / bb).sqrt(),
        converged: rr <= target,
    }
}

/// The power of two nearest the RMS of a right-hand side with `b·b = bb` over `cells`
/// cells: the scale of PCG's 16-bit vectors (a power of two, so scaling is exact).
pub fn scale_for(bb: f64, cells: usize) -> f32 {
    let rms = (bb / cells.max(1) as f64).sqrt();
    let e = rms.log2().round();
    if e.is_finite() {
        2f32.powi(e.clamp(-100.0, 100.0) as i32)
    } else {
        1.0
    }
}

/// [`LinearOps::cg_iterations`] with the scalars on the host: [`LinearOps::apply_half`],
/// [`LinearOps::cg_update_half`] and [`LinearOps::xpay_half`] per iteration (the CPU
/// backend's, and the CPU twin of `shaders/cg.wgsl`, which stops after the same
/// iteration).
#[allow(clippy::too_many_arguments)]
pub fn cg_iterations_on_host<B: LinearOps>(
    be: &B,
    g: &B::Vector,
    p: OpParams,
    s: CgState,
    target: f64,
    n: usize,
    x: &mut B::Vector,
    w: &mut PcgWork<B::HalfVector>,
) -> CgBatch {
    let mut s = s;
    for k in 0..n {
        let dq = be.apply_half(g, p, &w.d, &mut w.q);
        if dq.is_nan() || dq <= 0.0 {
            return CgBatch {
                iterations: k,
                state: s,
                breakdown: Some(dq),
            };
        }
        let alpha = (s.rz / dq) as f32;
        // x is not scaled: x += α·scale·d (a power of two: exact).
        let alpha_x = alpha * w.scale;
        let [rz_new, rr_new] =
            be.cg_update_half(g, p, alpha, alpha_x, &w.d, &w.q, x, &mut w.r, &mut w.z);
        let beta = (rz_new / s.rz) as f32;
        s = CgState {
            rz: rz_new,
            rr: rr_new,
        };
        if s.rr <= target {
            // Converged: no next direction. Nothing reads `d` again before a new cycle
            // makes it from its own `z` (`cg.wgsl`'s direction pass is a no-op here too).
            return CgBatch {
                iterations: k + 1,
                state: s,
                breakdown: None,
            };
        }
        be.xpay_half(&w.z, beta, &mut w.d);
    }
    CgBatch {
        iterations: n,
        state: s,
        breakdown: None,
    }
}
