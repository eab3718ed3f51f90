//! The L0 increment by half-quadratic splitting (docs/method.md §4.2):
//!
//! ```text
//! β_A ← β_A0
//! repeat:  v-step  v = D du where Σ (D du)² > β_S/β_A, else 0
//!          u-step  (g gᵀ + β_T I + β_A L) du = g r + β_A Dᵀv   (warm start)
//!          β_A ← κ β_A
//! until β_A > β_max or l0_iters steps   (κ = 1: β_A held, l0_iters steps)
//!       or the error rises, or a step gains less than l0_step_factor,
//!       or a v-step keeps under l0_min_kept of the level's most kept cells
//! ```
//!
//! [`increment`] runs that schedule with the paper's error guard; it is the one the
//! pipeline runs and the one the tests run.

use super::{linear_solve, linear_solve_from_zero, LinearWork};
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::kernels::ustep::OpParams;
use crate::params::Params;

/// What one L0 increment did.
#[derive(Clone, Copy, Debug, Default)]
pub struct L0Stats {
    /// Half-quadratic (v/u) steps run.
    pub steps: usize,
    /// Linear-solver iterations, summed over the u-steps.
    pub linear_iters: usize,
    /// Kept cells of the v-step of the best step.
    pub kept: usize,
    /// Error (docs/method.md §6) of the best step (∞ before any step).
    pub error: f64,
    /// The last step was the best: [`Scratch::warped`] is then `W(source, best)`, the
    /// data term's source of the next residual iteration when the step is kept.
    pub warped_is_best: bool,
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
/// u-step warm-started from it. Returns (kept cells, linear iterations), or `None` when
/// the v-step kept fewer than `params.l0_min_kept` of `level_kept` (the most cells a
/// v-step kept on the level, which this one updates): then nothing but the mask was
/// written.
///
/// `from_zero` starts the step from `du = 0` (the step sets it; the first step of an
/// increment): then `v = 0` without a v-step pass, and the u-step starts from the
/// residual `b`. With no kept cell `Dᵀv = 0` is not added either. These shortcuts leave
/// every value as the full step from `du = 0` would (`b + β_A·0 = b`, `b − A·0 = b`).
#[allow(clippy::too_many_arguments)]
fn step<B: Backend>(
    be: &B,
    params: &Params,
    beta_a: f32,
    data: &DataTerm<'_, B>,
    b: &mut B::Vector,
    mask: &mut B::Mask,
    du: &mut B::Vector,
    from_zero: bool,
    level_kept: &mut usize,
    work: &mut LinearWork<B>,
) -> Result<Option<(usize, usize)>> {
    let kept = if from_zero {
        0
    } else {
        let kept = be.vstep_mask(du, params.beta_s() / beta_a, mask);
        *level_kept = (*level_kept).max(kept);
        if (kept as f64) < f64::from(params.l0_min_kept) * *level_kept as f64 {
            return Ok(None);
        }
        kept
    };
    be.data_rhs(data.g, data.source, data.target, b);
    if kept > 0 {
        be.add_dtv(du, mask, beta_a, b);
    }
    let p = OpParams {
        beta_t: params.beta_t,
        beta: beta_a,
        beta_time: params.beta_time,
    };
    let s = if from_zero {
        linear_solve_from_zero(be, params, data.g, p, b, du, work)?
    } else {
        linear_solve(be, params, data.g, p, b, du, work)?
    };
    Ok(Some((kept, s.iterations)))
}

/// Where each step is measured (the paper's error guard): `W(source, compose(u, du))`
/// against the data term's target.
pub struct Guard<'a, B: Backend> {
    /// The level's source (band-clamped), not yet warped.
    pub source: &'a B::Scalar,
    /// The deformation the increment is composed with.
    pub u: &'a B::Vector,
}

/// The buffers an increment works in: `b` and `mask` are scratch, `du` the current step,
/// `best` the deformation composed with the best step so far and `warped` the guard's
/// warped source.
pub struct Scratch<'a, B: Backend> {
    /// The right-hand side, then the step's composed deformation (scratch).
    pub b: &'a mut B::Vector,
    /// The v-step's kept cells (scratch).
    pub mask: &'a mut B::Mask,
    /// The increment of the current step.
    pub du: &'a mut B::Vector,
    /// `compose(u, du)` of the best step, when [`L0Stats::error`] improves on the
    /// current error.
    pub best: &'a mut B::Vector,
    /// `W(source, compose(u, du))` of the last step.
    pub warped: &'a mut B::Scalar,
    /// The linear solver's scratch.
    pub lin: &'a mut LinearWork<B>,
}

/// The L0 increment with the paper's error guard: at most `max_steps` half-quadratic steps
/// with β_A from `beta_a0` growing by κ (or held, κ = 1), each composed with `u` and
/// measured; the steps go on only while the error falls ("increase β_A … after each
/// iteration when error was reduced") and, after the first, only while a step gains at
/// least `l0_step_factor` on the best so far (a step gaining less is kept, when best, and
/// is the last: the level's next residual iteration, re-linearised, gains more for its
/// time). While no step has improved on the `current` error yet, with κ > 1 the increment
/// restarts from zero at the next, stiffer weight (a fresh solve rather than one anchored,
/// v = D du, to the overshoot: a trust-region step); with κ = 1 it ends there. A step
/// whose v-step keeps fewer than `l0_min_kept` of `level_kept` cells (the most a v-step
/// kept on this level so far, updated here) is not solved and ends the increment: once
/// the motion boundaries of a level's increments have shrunk to a few cells, such a step
/// solves the first step's system again but for them.
/// When the returned error is below `current`, `u` composed with the best step is in
/// `s.best`.
#[allow(clippy::too_many_arguments)]
pub fn increment<B: Backend>(
    be: &B,
    params: &Params,
    data: &DataTerm<'_, B>,
    guard: &Guard<'_, B>,
    current: f64,
    beta_a0: f32,
    max_steps: usize,
    level_kept: &mut usize,
    s: &mut Scratch<'_, B>,
) -> Result<L0Stats> {
    let mut beta_a = beta_a0;
    let mut stats = L0Stats {
        error: f64::INFINITY,
        ..L0Stats::default()
    };
    // The first step starts from du = 0 (and sets it), as does a restart.
    let mut from_zero = true;
    // β_max caps the growth only: the first step runs at `beta_a0` whatever it is (a
    // coarse level's weight may exceed it).
    while stats.steps < max_steps && (stats.steps == 0 || beta_a <= params.beta_max * (1.0 + 1e-6))
    {
        let Some((kept, it)) = step(
            be, params, beta_a, data, s.b, s.mask, s.du, from_zero, level_kept, s.lin,
        )?
        else {
            // Nothing was solved or measured: `best`, `warped` and the stats stay as the
            // last measured step left them (`warped_is_best` says whose warp it is).
            break;
        };
        from_zero = false;
        stats.linear_iters += it;
        stats.steps += 1;
        if !be.all_finite(s.du) {
            return Err(Error::Numerical(format!(
                "the L0 u-step produced non-finite values (β_A = {beta_a})"
            )));
        }
        // Measure the step through the composition, made in `b` (free until the next
        // step's right-hand side); the best composition is kept by swapping buffers, so a
        // kept step costs neither a copy nor a second composition.
        be.compose(guard.u, s.du, s.b);
        be.warp(guard.source, s.b, 1.0, s.warped);
        let e = be.error(s.warped, data.target);
        // A step that gains less than `l0_step_factor` on the best so far is the last.
        let small_gain =
            stats.steps > 1 && e < current && e >= f64::from(params.l0_step_factor) * stats.error;
        stats.warped_is_best = e < stats.error;
        if e < stats.error {
            stats.error = e;
            stats.kept = kept;
            std::mem::swap(s.b, s.best);
            if small_gain {
                break;
            }
        } else if stats.error < current {
            // The error rose after an improving step: no more steps.
            break;
        }
        if stats.error >= current {
            if params.kappa <= 1.0 {
                // Held β_A: a restart from du = 0 would solve this same system again.
                break;
            }
            // Nothing improved yet: the increment overshot. Restart from du = 0 so that
            // the next, stiffer step is a fresh (more conservative) solve rather than
            // one anchored (v = D du) to the overshoot.
            from_zero = true;
        }
        beta_a *= params.kappa;
    }
    Ok(stats)
}
