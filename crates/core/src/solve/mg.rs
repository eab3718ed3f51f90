//! Conjugate gradients preconditioned by a geometric multigrid V-cycle on the u-step
//! operator (docs/method.md §4.3), over [`Backend`].
//!
//! The V-cycle: `ν` damped block-Jacobi sweeps (ω = [`OMEGA`]) before and after the
//! coarse correction; residuals restricted by averaging the 2⁴ children; corrections
//! prolonged quadrilinearly; on each coarser grid the re-discretised operator
//! `ḡḡᵀ + β_T I + (β/4) L` — ḡ the averaged gradient, and `β/4` because the Laplacian in
//! cell units loses a factor 4 per halving — down to a shortest axis of about 8, where
//! [`COARSEST_SWEEPS`] sweeps stand in for a solve. The restriction is not exactly the
//! prolongation's transpose, so the outer iteration is flexible CG (Polak–Ribière β),
//! which tolerates a slightly non-symmetric preconditioner.
//!
//! Measured on the 64⁴ droplets system (`examples/multigrid_preconditioner.rs`):
//! 4–10× fewer iterations than block-Jacobi PCG for the same residual.
//!
//! Scratch: the fine level uses the solve's [`F32Work`] (`z` and `q` take turns as the
//! smoother's iterate); the coarse levels own theirs ([`Hierarchy`], ≈ 1/15 of a fine
//! level's four vectors in all).

use super::{F32Work, SolveStats};
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::field::Dims;
use crate::kernels::ustep::OpParams;

/// Damping of the smoother's sweeps.
pub const OMEGA: f32 = 0.8;
/// Sweeps on the coarsest grid.
pub const COARSEST_SWEEPS: usize = 30;
/// The hierarchy stops once the shortest axis (of more than one cell) is at most this.
pub const COARSEST_AXIS: usize = 8;

/// One coarse grid: its averaged gradient and scratch.
pub struct CoarseLevel<V> {
    g: V,
    b: V,
    x: V,
    tmp: V,
}

/// The coarse grids below a fine grid, finest first. Allocated once per pyramid level.
pub struct Hierarchy<V> {
    levels: Vec<CoarseLevel<V>>,
}

/// The grids of the hierarchy below `fine` (may be empty for small grids). Empty, too,
/// when an axis has one cell (a single frame): `prolong` doubles only the components of
/// axes that halve, and the cycle's corrections rely on a uniform doubling — on such
/// grids the preconditioner is the smoother alone.
pub fn coarse_dims(fine: Dims) -> Vec<Dims> {
    if fine.as_array().contains(&1) {
        return Vec::new();
    }
    let shortest = |d: Dims| {
        d.as_array()
            .into_iter()
            .filter(|&n| n > 1)
            .min()
            .unwrap_or(1)
    };
    let mut out = Vec::new();
    let mut d = fine;
    while shortest(d) > COARSEST_AXIS && d.halved() != d {
        d = d.halved();
        out.push(d);
    }
    out
}

impl<V> Hierarchy<V> {
    /// Allocates the coarse grids below `fine`.
    pub fn new<B: Backend<Vector = V>>(be: &B, fine: Dims) -> Result<Self> {
        let levels = coarse_dims(fine)
            .into_iter()
            .map(|d| {
                Ok(CoarseLevel {
                    g: be.vector(d)?,
                    b: be.vector(d)?,
                    x: be.vector(d)?,
                    tmp: be.vector(d)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Hierarchy { levels })
    }

    /// Number of coarse grids.
    pub fn depth(&self) -> usize {
        self.levels.len()
    }
}

fn coarser(p: OpParams) -> OpParams {
    OpParams {
        beta_t: p.beta_t,
        beta: p.beta / 4.0,
        beta_time: p.beta_time,
    }
}

/// `ν` smoothing sweeps on `A x = b`, `x` and `tmp` taking turns (the result in `x`).
fn smooth<B: Backend>(
    be: &B,
    g: &B::Vector,
    p: OpParams,
    b: &B::Vector,
    x: &mut B::Vector,
    tmp: &mut B::Vector,
    sweeps: usize,
) {
    for _ in 0..sweeps {
        be.jacobi_sweep(g, p, OMEGA, b, x, tmp);
        std::mem::swap(x, tmp);
    }
}

/// The V-cycle on the coarse levels: approximately solves `A_k x = b_k` from zero.
fn coarse_cycle<B: Backend>(be: &B, levels: &mut [CoarseLevel<B::Vector>], p: OpParams, nu: usize) {
    let Some((head, tail)) = levels.split_first_mut() else {
        return;
    };
    be.zero_vector(&mut head.x);
    if tail.is_empty() {
        smooth(
            be,
            &head.g,
            p,
            &head.b,
            &mut head.x,
            &mut head.tmp,
            COARSEST_SWEEPS,
        );
        return;
    }
    smooth(be, &head.g, p, &head.b, &mut head.x, &mut head.tmp, nu);
    be.residual(&head.g, p, &head.b, &head.x, &mut head.tmp);
    // Half the residual: the coarse solution is then half the correction, and `prolong`
    // (made for deformations) doubles what it interpolates.
    be.restrict_vector(&head.tmp, 0.5, &mut tail[0].b);
    coarse_cycle(be, tail, coarser(p), nu);
    be.prolong(&tail[0].x, &mut head.tmp);
    be.xpay(&head.tmp, 1.0, &mut head.x);
    smooth(be, &head.g, p, &head.b, &mut head.x, &mut head.tmp, nu);
}

/// `z ≈ A⁻¹ r` by one V-cycle from zero; `q` is scratch.
#[allow(clippy::too_many_arguments)]
fn vcycle<B: Backend>(
    be: &B,
    g: &B::Vector,
    p: OpParams,
    r: &B::Vector,
    z: &mut B::Vector,
    q: &mut B::Vector,
    h: &mut Hierarchy<B::Vector>,
    nu: usize,
) {
    be.zero_vector(z);
    if h.levels.is_empty() {
        smooth(be, g, p, r, z, q, COARSEST_SWEEPS);
        return;
    }
    smooth(be, g, p, r, z, q, nu);
    be.residual(g, p, r, z, q);
    be.restrict_vector(q, 0.5, &mut h.levels[0].b);
    coarse_cycle(be, &mut h.levels, coarser(p), nu);
    be.prolong(&h.levels[0].x, q);
    be.xpay(q, 1.0, z);
    smooth(be, g, p, r, z, q, nu);
}

/// Solves `A x = b` to `|r| ≤ tol·|b|` or `max_iter` iterations from `x`, with flexible
/// CG preconditioned by `vcycle` (`nu` sweeps before and after each correction).
#[allow(clippy::too_many_arguments)]
pub fn mg_pcg<B: Backend>(
    be: &B,
    g: &B::Vector,
    p: OpParams,
    b: &B::Vector,
    x: &mut B::Vector,
    w: &mut F32Work<B::Vector>,
    h: &mut Hierarchy<B::Vector>,
    nu: usize,
    tol: f64,
    max_iter: usize,
) -> Result<SolveStats> {
    let bb = match super::rhs_norm2(be, b, x)? {
        Some(bb) => bb,
        None => return Ok(SolveStats::solved()),
    };
    // The coarse operators' gradients, averaged down from this solve's g.
    for k in 0..h.levels.len() {
        let (done, rest) = h.levels.split_at_mut(k);
        match done.last() {
            None => be.restrict_vector(g, 1.0, &mut rest[0].g),
            Some(prev) => be.restrict_vector(&prev.g, 1.0, &mut rest[0].g),
        }
    }
    let target = tol * tol * bb;
    let mut rr = be.residual(g, p, b, x, &mut w.r);
    let mut k = 0;
    if rr > target {
        vcycle(be, g, p, &w.r, &mut w.z, &mut w.q, h, nu);
        be.copy_vector(&w.z, &mut w.d);
    }
    let mut rz = be.dot(&w.r, &w.z);
    while k < max_iter && rr > target {
        if crate::cancel::requested() {
            return Err(Error::Interrupted);
        }
        let dq = be.apply(g, p, &w.d, &mut w.q);
        if dq.is_nan() || dq <= 0.0 || rz == 0.0 {
            if dq.is_finite() {
                break;
            }
            return Err(Error::Numerical(format!(
                "CG breakdown at iteration {k} (d·Ad = {dq})"
            )));
        }
        let alpha = (rz / dq) as f32;
        // r_new·z_old = r·z − α q·z, taken before the update reuses z.
        let qz = be.dot(&w.q, &w.z);
        let [_, rr_new] = be.cg_update(g, p, alpha, &w.d, &w.q, x, &mut w.r, &mut w.z);
        rr = rr_new;
        k += 1;
        if !rr.is_finite() {
            return Err(Error::Numerical(format!(
                "the multigrid-preconditioned CG diverged at iteration {k}"
            )));
        }
        if rr <= target {
            break;
        }
        let r_zold = rz - alpha as f64 * qz;
        vcycle(be, g, p, &w.r, &mut w.z, &mut w.q, h, nu);
        let rz_new = be.dot(&w.r, &w.z);
        let beta = ((rz_new - r_zold) / rz) as f32;
        rz = rz_new;
        be.xpay(&w.z, beta, &mut w.d);
    }
    Ok(SolveStats {
        iterations: k,
        rel_residual: (rr / bb).sqrt(),
        converged: rr <= target,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hierarchy_halves_to_about_8_and_not_through_single_cell_axes() {
        assert_eq!(
            coarse_dims(Dims::cube(64)),
            vec![Dims::cube(32), Dims::cube(16), Dims::cube(8)]
        );
        assert_eq!(coarse_dims(Dims::cube(8)), vec![]);
        assert_eq!(
            coarse_dims(Dims::new(33, 40, 20, 17)),
            vec![Dims::new(17, 20, 10, 9), Dims::new(9, 10, 5, 5)]
        );
        // A single frame: the smoother alone (see `coarse_dims`).
        assert_eq!(coarse_dims(Dims::new(64, 64, 64, 1)), vec![]);
    }
}
