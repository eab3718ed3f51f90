//! The L2 increment (docs/method.md §4.1): one linear solve `(g gᵀ + β_T I + β_S L) du = g r`.

use super::{linear_solve_from_zero, LinearWork, SolveStats};
use crate::backend::Backend;
use crate::error::Result;
use crate::kernels::ustep::OpParams;
use crate::params::Params;

/// Solves for `du` given `g` and the data right-hand side `b = g r` (already in `b`).
pub fn solve<B: Backend>(
    be: &B,
    params: &Params,
    g: &B::Vector,
    b: &B::Vector,
    du: &mut B::Vector,
    work: &mut LinearWork<B>,
) -> Result<SolveStats> {
    let p = OpParams {
        beta_t: params.beta_t,
        beta: params.beta_s(),
        beta_time: params.beta_time,
    };
    linear_solve_from_zero(be, params, g, p, b, du, work)
}
