//! The L0 increment by half-quadratic splitting (SPEC §4.2):
//!
//! ```text
//! β_A ← β_A0
//! repeat:  v-step  v = D du where Σ (D du)² > β_S/β_A, else 0
//!          u-step  (g gᵀ + β_T I + β_A L) du = g r + β_A Dᵀv   (warm start)
//!          β_A ← κ β_A
//! until β_A > β_max or l0_iters steps
//! ```

use super::{linear_solve, LinearWork};
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::kernels::ustep::OpParams;
use crate::params::Params;

/// What one L0 increment solve did.
#[derive(Clone, Copy, Debug, Default)]
pub struct L0Stats {
    /// Half-quadratic (v/u) steps run.
    pub steps: usize,
    /// Linear-solver iterations, summed over the u-steps.
    pub linear_iters: usize,
    /// Kept cells of the last v-step.
    pub kept: usize,
}

/// One half-quadratic step at weight `beta_a`: the v-step on the current `du`, then the
/// u-step warm-started from it. Returns (kept cells, linear iterations).
#[allow(clippy::too_many_arguments)]
pub fn step<B: Backend>(
    be: &B,
    params: &Params,
    beta_a: f32,
    g: &B::Vector,
    data_b: &B::Vector,
    b: &mut B::Vector,
    mask: &mut B::Mask,
    du: &mut B::Vector,
    work: &mut LinearWork<B::Vector>,
) -> Result<(usize, usize)> {
    let kept = be.vstep_mask(du, params.beta_s() / beta_a, mask);
    be.copy_vector(data_b, b);
    be.add_dtv(du, mask, beta_a, b);
    let p = OpParams {
        beta_t: params.beta_t,
        beta: beta_a,
    };
    let s = linear_solve(be, params, g, p, b, du, work)?;
    Ok((kept, s.iterations))
}

/// Solves for `du` given `g` and the data right-hand side `data_b = g r`, running the
/// whole β_A schedule. `b` and `mask` are scratch. (The pipeline runs the same steps
/// with an error check after each one; see `pipeline`.)
#[allow(clippy::too_many_arguments)]
pub fn solve<B: Backend>(
    be: &B,
    params: &Params,
    g: &B::Vector,
    data_b: &B::Vector,
    b: &mut B::Vector,
    mask: &mut B::Mask,
    du: &mut B::Vector,
    work: &mut LinearWork<B::Vector>,
) -> Result<L0Stats> {
    be.zero_vector(du);
    let mut stats = L0Stats::default();
    let mut beta_a = params.beta_a0;
    while stats.steps < params.l0_iters && beta_a <= params.beta_max * (1.0 + 1e-6) {
        let (kept, iters) = step(be, params, beta_a, g, data_b, b, mask, du, work)?;
        stats.kept = kept;
        stats.linear_iters += iters;
        stats.steps += 1;
        beta_a *= params.kappa;
    }
    if !be.all_finite(du) {
        return Err(Error::Numerical(format!(
            "the L0 solve produced non-finite values after {} half-quadratic steps",
            stats.steps
        )));
    }
    Ok(stats)
}
