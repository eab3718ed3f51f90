//! The L0 increment by half-quadratic splitting (SPEC §4.2):
//!
//! ```text
//! β_A ← β_A0
//! repeat:  v-step  v = D du where Σ (D du)² > β_S/β_A, else 0
//!          u-step  (g gᵀ + β_T I + β_A L) du = g r + β_A Dᵀv   (warm start)
//!          β_A ← κ β_A
//! until β_A > β_max or l0_iters steps   (κ = 1: β_A held, l0_iters steps)
//! ```

use super::{linear_solve, linear_solve_from_zero, LinearWork};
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

/// The data term of a linearised problem: `g` and the residual `ψs − ψt`, whose normal
/// equation gives the right-hand side `g (ψs − ψt)`. Kept as two scalar fields rather than
/// that vector: 8 bytes a cell instead of 16, which is what keeps a 64⁴ CPU run under
/// 3 GiB; the right-hand side is rebuilt by one cheap pass per half-quadratic step.
pub struct DataTerm<'a, B: Backend> {
    /// The linearisation's gradient.
    pub g: &'a B::Vector,
    /// `ψs`, the (warped) source.
    pub source: &'a B::Scalar,
    /// `ψt`, the target.
    pub target: &'a B::Scalar,
}

/// One half-quadratic step at weight `beta_a`: the v-step on the current `du`, then the
/// u-step warm-started from it. Returns (kept cells, linear iterations).
///
/// `from_zero` starts the step from `du = 0` (the step sets it; the first step of an
/// increment): then `v = 0` without a v-step pass, and the u-step starts from the
/// residual `b`. With no kept cell `Dᵀv = 0` is not added either. These shortcuts leave
/// every value as the full step from `du = 0` would (`b + β_A·0 = b`, `b − A·0 = b`).
#[allow(clippy::too_many_arguments)]
pub fn step<B: Backend>(
    be: &B,
    params: &Params,
    beta_a: f32,
    data: &DataTerm<'_, B>,
    b: &mut B::Vector,
    mask: &mut B::Mask,
    du: &mut B::Vector,
    from_zero: bool,
    work: &mut LinearWork<B::Vector>,
) -> Result<(usize, usize)> {
    let kept = if from_zero {
        0
    } else {
        be.vstep_mask(du, params.beta_s() / beta_a, mask)
    };
    be.data_rhs(data.g, data.source, data.target, b);
    if kept > 0 {
        be.add_dtv(du, mask, beta_a, b);
    }
    let p = OpParams {
        beta_t: params.beta_t,
        beta: beta_a,
    };
    let s = if from_zero {
        linear_solve_from_zero(be, params, data.g, p, b, du, work)?
    } else {
        linear_solve(be, params, data.g, p, b, du, work)?
    };
    Ok((kept, s.iterations))
}

/// Solves for `du` given the data term, running the whole β_A schedule. `b` and `mask`
/// are scratch. (The pipeline runs the same steps with an error check after each one;
/// see `pipeline`.)
pub fn solve<B: Backend>(
    be: &B,
    params: &Params,
    data: &DataTerm<'_, B>,
    b: &mut B::Vector,
    mask: &mut B::Mask,
    du: &mut B::Vector,
    work: &mut LinearWork<B::Vector>,
) -> Result<L0Stats> {
    // The first step starts from du = 0 and sets it; this covers a schedule of no step.
    be.zero_vector(du);
    let mut stats = L0Stats::default();
    let mut beta_a = params.beta_a0;
    while stats.steps < params.l0_iters && beta_a <= params.beta_max * (1.0 + 1e-6) {
        let first = stats.steps == 0;
        let (kept, iters) = step(be, params, beta_a, data, b, mask, du, first, work)?;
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
