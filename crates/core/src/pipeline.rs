//! The registration driver, written once over [`Backend`] (docs/method.md §5): the pyramid, the
//! residual iterations with their acceptance and stop rules, composition, and projection.
//!
//! Data stays on the backend for the whole run: ψ1, ψ2 are uploaded once, `u` is
//! downloaded once; the only values read back in between are the reductions (errors and
//! the CG scalars).

use std::time::Instant;

use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::field::{Dims, Field4, VecField4};
use crate::params::{GradientChoice, LinearSolver, Method, Params};
use crate::report::{IterationReport, LevelReport, ProjectionReport, Report};
use crate::solve::{self, LinearWork};

/// Something the driver tells its caller while it runs (for progress display).
#[derive(Clone, Debug)]
pub enum Event<'a> {
    /// A level starts.
    Level {
        /// 0-based position in the pyramid, counted from the coarsest level.
        index: usize,
        /// Number of levels.
        count: usize,
        /// The level's grid.
        dims: Dims,
        /// Error (docs/method.md §6; percent, this level's grid) when the level starts.
        error: f64,
    },
    /// A residual iteration finished.
    Iteration {
        /// The level, numbered as in [`Event::Level`]'s `index`.
        level: usize,
        /// 1-based number of the iteration within its level.
        iteration: usize,
        /// What the iteration did.
        report: &'a IterationReport,
    },
    /// The projection step finished.
    Projection {
        /// What the projection did.
        report: &'a ProjectionReport,
    },
}

/// The result of [`register`]: the deformation on the input grid and the report.
#[derive(Clone, Debug)]
pub struct Registration {
    /// `u12`, backward convention: `W(source, u) ≈ target`.
    pub u: VecField4,
    /// What the registration did (the `a2b.json` report).
    pub report: Report,
}

impl Registration {
    /// `W(source, u)` on the host: the source as the deformation carries it onto the
    /// target (previews, figures).
    pub fn warped(&self, source: &Field4) -> Field4 {
        let mut w = Field4::zeros(source.dims());
        crate::kernels::warp::warp(source, &self.u, 1.0, &mut w);
        w
    }
}

/// The automatic pyramid halves while the shortest axis stays at least this long
/// (docs/method.md §5). Measured on the real pairs, a coarsest level of 8 (32⁴ → 8⁴) gives
/// the far-moving drops a capture range that 16 does not (docs/defaults.md §3).
pub const MIN_COARSEST: usize = 8;

/// The pyramid's grid sizes, finest first.
pub fn pyramid_dims(dims: Dims, levels: Option<usize>) -> Vec<Dims> {
    let mut out = vec![dims];
    loop {
        let last = *out.last().unwrap();
        let next = last.halved();
        // Axes of one cell (a single frame: a 3D registration) do not limit the depth.
        let shortest = next
            .as_array()
            .into_iter()
            .filter(|&n| n > 1)
            .min()
            .unwrap_or(1);
        let auto_ok = shortest >= MIN_COARSEST && next != last;
        let done = match levels {
            Some(n) => out.len() >= n || next == last,
            None => !auto_ok,
        };
        if done {
            return out;
        }
        out.push(next);
    }
}

/// Scalar and vector fields [`LevelWork`] allocates, with the mean gradient's extra vector,
/// and the linear solver's vectors: PCG's four in 16 bits, or four f32 ones for Jacobi
/// and multigrid (whose coarser grids add at most 1/15 more) (keep in step with them).
/// The vectors count the CPU composition's interleaved copy of `u` (kept through a level,
/// `kernels::compose`): a GPU needs one vector less, which the estimate does not split.
const LEVEL_SCALARS: u64 = 4;
const LEVEL_VECTORS: u64 = 7;
const SOLVER_VECTORS: u64 = 4;

/// Refuses a grid of 2³² cells or more, or with an axis of more than 2²⁴ cells: the
/// gather kernels index cells in 32 bits and take coordinates in f32 (one field of such a
/// grid is 16 GiB, so no machine this runs on registers one whole).
fn check_indexable(dims: Dims) -> Result<()> {
    use crate::kernels::gather;
    if gather::samples(dims) {
        return Ok(());
    }
    let max_axis = gather::MAX_AXIS;
    Err(Error::invalid(format!(
        "cannot register a grid of {dims} ({} cells): at most 2³² − 1 cells and {max_axis} \
         along an axis; choose a coarser one with --grid",
        dims.len()
    )))
}

/// Peak backend memory of a registration of `dims`: the raw pyramids of both inputs
/// (≤ 16/15 of the finest grid each) plus the finest level's work buffers.
pub fn memory_estimate(dims: Dims, mask_bytes: u64, solver: LinearSolver) -> u64 {
    let n = dims.len() as u64;
    let pyramids = 2 * 4 * n * 16 / 15;
    let solver_bytes = match solver {
        LinearSolver::Pcg => 8 * SOLVER_VECTORS,
        LinearSolver::Jacobi => 16 * SOLVER_VECTORS,
        LinearSolver::Multigrid => 16 * SOLVER_VECTORS * 16 / 15,
    };
    pyramids + n * (4 * LEVEL_SCALARS + 16 * LEVEL_VECTORS + solver_bytes + mask_bytes)
}

/// Per-level buffers, allocated once per level and reused by every iteration.
struct LevelWork<B: Backend> {
    dims: Dims,
    /// Band-clamped source and target at this level.
    src: B::Scalar,
    tgt: B::Scalar,
    /// W(src, u) at the start of a residual iteration: the data term's source.
    base: B::Scalar,
    /// W(src, trial u): the error checks.
    warped: B::Scalar,
    /// `warped` is W(src, u) (for the current `u`): the next residual iteration or
    /// projection pass takes it instead of warping again (the same kernel on the same
    /// inputs, so the same values).
    warped_is_u: bool,
    /// The data term's gradient; with [`GradientChoice::Target`] made once a level.
    g: B::Vector,
    /// The target's gradient, for the mean gradient only (not allocated otherwise), made
    /// once a level: the target does not move.
    g_tgt: Option<B::Vector>,
    b: B::Vector,
    du: B::Vector,
    u: B::Vector,
    u_new: B::Vector,
    mask: B::Mask,
    lin: LinearWork<B>,
    /// The most cells an L0 v-step kept on this level so far ([`solve::l0::increment`]).
    l0_kept: usize,
}

impl<B: Backend> LevelWork<B> {
    fn new(
        be: &B,
        dims: Dims,
        raw_src: &B::Scalar,
        raw_tgt: &B::Scalar,
        band: f32,
        gradient: GradientChoice,
    ) -> Result<Self> {
        let mut src = be.scalar(dims)?;
        let mut tgt = be.scalar(dims)?;
        be.clamp_band(raw_src, band, &mut src);
        be.clamp_band(raw_tgt, band, &mut tgt);
        let mut g = be.vector(dims)?;
        let g_tgt = match gradient {
            GradientChoice::Mean => {
                let mut g_tgt = be.vector(dims)?;
                be.gradient(&tgt, &mut g_tgt);
                Some(g_tgt)
            }
            GradientChoice::Target => {
                be.gradient(&tgt, &mut g);
                None
            }
            GradientChoice::Source => None,
        };
        Ok(LevelWork {
            dims,
            src,
            tgt,
            base: be.scalar(dims)?,
            warped: be.scalar(dims)?,
            warped_is_u: false,
            g,
            g_tgt,
            b: be.vector(dims)?,
            du: be.vector(dims)?,
            u: be.vector(dims)?,
            u_new: be.vector(dims)?,
            mask: be.mask(dims)?,
            lin: LinearWork::new(dims),
            l0_kept: 0,
        })
    }

    /// Error of W(src, u) (`which_new`: of W(src, u_new)) against the target; leaves
    /// that warp in `warped`.
    fn error_of(&mut self, be: &B, which_new: bool) -> f64 {
        let u = if which_new { &self.u_new } else { &self.u };
        be.warp(&self.src, u, 1.0, &mut self.warped);
        self.warped_is_u = !which_new;
        be.error(&self.warped, &self.tgt)
    }

    /// Keeps `u_new` as `u` (an accepted step), whose warp is in `warped` when
    /// `warped_is_new`.
    fn accept_new(&mut self, warped_is_new: bool) {
        std::mem::swap(&mut self.u, &mut self.u_new);
        self.warped_is_u = warped_is_new;
    }

    /// W(src, u) in `warped`: the warp an error check left there when there is one, else
    /// a fresh one.
    fn warp_u(&mut self, be: &B) {
        if self.warped_is_u {
            #[cfg(test)]
            tests::check_reused_warp(be, &self.src, &self.u, &self.warped);
        } else {
            be.warp(&self.src, &self.u, 1.0, &mut self.warped);
            self.warped_is_u = true;
        }
    }

    /// W(src, u) into `base`, the data term's source ([`Self::warp_u`], then the buffers
    /// swap).
    fn warp_base(&mut self, be: &B) {
        self.warp_u(be);
        std::mem::swap(&mut self.base, &mut self.warped);
        self.warped_is_u = false;
    }
}

/// Registers `source` onto `target`: returns `u` with `W(source, u) ≈ target`.
///
/// ```
/// use l0flow_core::{cpu::CpuBackend, pipeline::register, Dims, Field4, Params};
/// // Two spheres in a 16⁴ box, the second one 1.5 cells further along x.
/// let d = Dims::cube(16);
/// let ball = |cx: f32| Field4::from_fn(d, |[x, y, z, _]| {
///     ((x as f32 - cx).powi(2) + (y as f32 - 8.0).powi(2) + (z as f32 - 8.0).powi(2)).sqrt() - 4.0
/// });
/// let (a, b) = (ball(7.0), ball(8.5));
/// let r = register(&CpuBackend, &a, &b, &Params::default(), &mut |_| {}).unwrap();
/// assert!(r.report.final_error < 0.3 * r.report.initial_error);
/// ```
pub fn register<B: Backend>(
    be: &B,
    source: &Field4,
    target: &Field4,
    params: &Params,
    on_event: &mut dyn FnMut(Event<'_>),
) -> Result<Registration> {
    if target.dims() != source.dims() {
        return Err(mismatch(source.dims(), target.dims()));
    }
    register_owned(be, source.clone(), target.clone(), params, on_event)
}

fn mismatch(s: Dims, t: Dims) -> Error {
    Error::invalid(format!(
        "source is {s} but target is {t}: register animations of the same size"
    ))
}

/// [`register`], taking the inputs by value so that a backend that works in host memory
/// (the CPU's) keeps them instead of copying them: the caller's copies are the solve's.
pub fn register_owned<B: Backend>(
    be: &B,
    source: Field4,
    target: Field4,
    params: &Params,
    on_event: &mut dyn FnMut(Event<'_>),
) -> Result<Registration> {
    params.validate()?;
    let dims = source.dims();
    if target.dims() != dims {
        return Err(mismatch(dims, target.dims()));
    }
    if dims.is_empty() {
        return Err(Error::invalid("cannot register an empty grid"));
    }
    check_indexable(dims)?;
    be.check_memory(memory_estimate(dims, be.mask_bytes(), params.solver))?;
    let t0 = Instant::now();
    let (mut source, mut target) = (source, target);
    if params.redistance && params.redistance_finest {
        // A host pass on either backend, linear in the cells. Signs are kept, so the
        // errors and pieces below are those of the inputs as stored.
        crate::levelset::redistance(&mut source, params.redistance_keep);
        crate::levelset::redistance(&mut target, params.redistance_keep);
    }
    let mut redistance_seconds = t0.elapsed().as_secs_f64();
    let grid = pyramid_dims(dims, params.levels);
    // Raw (unclamped) pyramids; each level is clamped to the band in its own cells.
    let mut raw_src = vec![be.upload_scalar_owned(source)?];
    let mut raw_tgt = vec![be.upload_scalar_owned(target)?];
    for l in 1..grid.len() {
        let (mut s, mut t) = (be.scalar(grid[l])?, be.scalar(grid[l])?);
        be.restrict(&raw_src[l - 1], 0.5, &mut s);
        be.restrict(&raw_tgt[l - 1], 0.5, &mut t);
        if params.redistance {
            // Each coarse level rebuilt from its own zero level set (a sixteenth of the
            // cells of the level above: a host round trip is cheap).
            let t1 = Instant::now();
            let redo = |x: B::Scalar| -> Result<B::Scalar> {
                let mut f = be.download_scalar(&x)?;
                drop(x);
                crate::levelset::redistance(&mut f, params.redistance_keep);
                be.upload_scalar_owned(f)
            };
            s = redo(s)?;
            t = redo(t)?;
            redistance_seconds += t1.elapsed().as_secs_f64();
        }
        raw_src.push(s);
        raw_tgt.push(t);
    }
    let initial_error = be.error(&raw_src[0], &raw_tgt[0]);

    let mut levels = Vec::new();
    let mut prev_u: Option<B::Vector> = None;
    let nlev = grid.len();
    let mut finest: Option<LevelWork<B>> = None;
    for (k, l) in (0..nlev).rev().enumerate() {
        let mut w = LevelWork::new(
            be,
            grid[l],
            &raw_src[l],
            &raw_tgt[l],
            params.band,
            params.gradient,
        )?;
        match prev_u.take() {
            Some(coarse) => be.prolong(&coarse, &mut w.u),
            None => be.zero_vector(&mut w.u),
        }
        let start_error = w.error_of(be, false);
        on_event(Event::Level {
            index: k,
            count: nlev,
            dims: w.dims,
            error: start_error,
        });
        let coarsest = k == 0;
        let threshold = if coarsest {
            params.stop_factor_coarsest
        } else if l == 0 {
            params.stop_factor_finest
        } else {
            params.stop_factor
        } as f64;
        let mut iterations: Vec<IterationReport> = Vec::new();
        let mut err = start_error;
        let mut slow = 0;
        while iterations.len() < params.max_residual_iters && err > 0.0 {
            // A backend error (GPU) explains a numerical failure better than the NaN it left.
            // The finest level's solves loosen as its iterations slow (`tol_finest_max`).
            let loosened;
            let level_params = if l == 0 {
                let tol = params.finest_tol(iterations.last().map(|i| i.factor));
                loosened = Params {
                    tol,
                    ..params.clone()
                };
                &loosened
            } else {
                params
            };
            let it = residual_iteration(be, level_params, &mut w, err, l)
                .map_err(|e| be.check().err().unwrap_or(e))?;
            let (accepted, factor) = (it.accepted, it.factor);
            if accepted {
                err = it.error;
            }
            iterations.push(it);
            on_event(Event::Iteration {
                level: k,
                iteration: iterations.len(),
                report: iterations.last().unwrap(),
            });
            let forced = coarsest && iterations.len() < params.min_iters_coarsest;
            slow = if factor > threshold && !forced {
                slow + 1
            } else {
                0
            };
            if !accepted || slow >= params.stop_patience {
                break;
            }
        }
        levels.push(LevelReport {
            dims: w.dims,
            start_error,
            iterations,
        });
        be.check()?;
        if l == 0 {
            finest = Some(w);
        } else {
            prev_u = Some(w.u);
            be.end_level();
        }
    }
    let mut w = finest.expect("the pyramid has a finest level");

    // Errors are reported on the raw finest grids (the levels work on band-clamped ones).
    let raw_error = |w: &mut LevelWork<B>| {
        be.warp(&raw_src[0], &w.u, 1.0, &mut w.warped);
        w.warped_is_u = false;
        be.error(&w.warped, &raw_tgt[0])
    };
    let projection = if params.project {
        let before = raw_error(&mut w);
        let mut report = project(be, params, &mut w)?;
        report.error_before = before;
        report.error_after = raw_error(&mut w);
        on_event(Event::Projection { report: &report });
        Some(report)
    } else {
        None
    };
    // After a projection its last error is of this same warp: `warped` holds it.
    let final_error = match &projection {
        Some(r) => r.error_after,
        None => raw_error(&mut w),
    };
    // The finest level's solve is over: what the backend keeps for a level goes before
    // the host copies below.
    be.end_level();
    // The separate pieces (docs/method.md §6), on the host: the target's, covered by the source and
    // by W(source, u) (left in `warped` by the last error). One host field at a time
    // beside the target's.
    let (initial_pieces, pieces) = {
        let tgt = be.download_scalar(&raw_tgt[0])?;
        let initial = crate::levelset::pieces(&be.download_scalar(&raw_src[0])?, &tgt);
        let after = crate::levelset::pieces(&be.download_scalar(&w.warped)?, &tgt);
        (initial, after)
    };
    // Free every device buffer but `u` before the host copy of it exists (at 64⁴ on the
    // CPU backend that copy would otherwise come on top of the solve's peak).
    // (A block, so the rest of `w` is dropped here; a `let LevelWork { u, .. } = w`
    // would keep the other fields alive to the end of the function.)
    let u_dev = {
        let w = w;
        w.u
    };
    drop(raw_src);
    drop(raw_tgt);
    let u = be.download_vector(&u_dev)?;
    drop(u_dev);
    be.check()?;
    if let Some((c, i)) = u.first_non_finite() {
        return Err(Error::Numerical(format!(
            "the deformation has a non-finite value (component {c}, cell {:?})",
            dims.coords(i)
        )));
    }
    let report = Report {
        l0flow_version: env!("CARGO_PKG_VERSION").to_string(),
        method: match params.method {
            Method::L0 => "l0".into(),
            Method::L2 => "l2".into(),
        },
        backend: be.describe(),
        params: params.resolved(),
        dims,
        full_dims: None,
        initial_error,
        final_error,
        initial_pieces: Some(initial_pieces),
        pieces: Some(pieces),
        redistance_seconds,
        seconds: t0.elapsed().as_secs_f64(),
        levels,
        projection,
        source: None,
        target: None,
    };
    Ok(Registration { u, report })
}

/// One residual iteration on pyramid level `level` (0 = finest): solve an increment
/// between W(src, u) and the target, compose, measure, keep it only if the error fell.
fn residual_iteration<B: Backend>(
    be: &B,
    params: &Params,
    w: &mut LevelWork<B>,
    err: f64,
    level: usize,
) -> Result<IterationReport> {
    if crate::cancel::requested() {
        return Err(Error::Interrupted);
    }
    let t0 = Instant::now();
    w.warp_base(be);
    // The target's gradient was made with the level's buffers.
    match (params.gradient, &w.g_tgt) {
        (GradientChoice::Mean, Some(g_tgt)) => {
            be.gradient(&w.base, &mut w.b);
            be.mean_vector(g_tgt, &w.b, &mut w.g);
        }
        (GradientChoice::Target, _) => {}
        _ => be.gradient(&w.base, &mut w.g),
    }
    let (linear_iters, l0_steps, kept, new_err, warped_is_new) = match params.method {
        Method::L2 => {
            be.data_rhs(&w.g, &w.base, &w.tgt, &mut w.b);
            let s = solve::l2::solve(be, params, &w.g, &w.b, &mut w.du, &mut w.lin)?;
            be.compose(&w.u, &w.du, &mut w.u_new);
            (s.iterations, 1, 0, w.error_of(be, true), true)
        }
        Method::L0 => {
            // Levels coarser than `l0_levels` take the first (v = 0) step only, at the
            // coarse levels' weight.
            let (beta_a0, steps) = if level < params.l0_levels {
                (params.beta_a0, params.l0_iters)
            } else {
                (params.beta_coarse, 1)
            };
            l0_increment(be, params, w, err, beta_a0, steps)?
        }
    };
    let accepted = new_err < err;
    if accepted {
        w.accept_new(warped_is_new);
    }
    Ok(IterationReport {
        error: new_err,
        factor: new_err / err,
        seconds: t0.elapsed().as_secs_f64(),
        accepted,
        linear_iters,
        l0_steps,
        kept_fraction: kept as f64 / w.dims.len() as f64,
    })
}

/// The L0 increment ([`solve::l0::increment`]) of one residual iteration, composed with
/// `u` into `u_new` when it improves on the `current` error. Returns (linear iterations,
/// steps, kept cells, error, whether `warped` is the warp by `u_new`).
fn l0_increment<B: Backend>(
    be: &B,
    params: &Params,
    w: &mut LevelWork<B>,
    current: f64,
    beta_a0: f32,
    max_steps: usize,
) -> Result<(usize, usize, usize, f64, bool)> {
    let data = solve::l0::DataTerm {
        g: &w.g,
        source: &w.base,
        target: &w.tgt,
    };
    let guard = solve::l0::Guard {
        source: &w.src,
        u: &w.u,
    };
    let mut scratch = solve::l0::Scratch {
        b: &mut w.b,
        mask: &mut w.mask,
        du: &mut w.du,
        best: &mut w.u_new,
        warped: &mut w.warped,
        lin: &mut w.lin,
    };
    let s = solve::l0::increment(
        be,
        params,
        &data,
        &guard,
        current,
        beta_a0,
        max_steps,
        &mut w.l0_kept,
        &mut scratch,
    )?;
    Ok((s.linear_iters, s.steps, s.kept, s.error, s.warped_is_best))
}

/// The band (in cells) of the projection's per-cell correction (docs/method.md §5), on the finest
/// level and in the full-resolution apply alike.
pub const PROJECT_BAND: f32 = 1.5;

/// The projection step on the finest level (docs/method.md §5): bounded per-cell corrections,
/// composed with `u`, each pass kept only if the error fell.
fn project<B: Backend>(be: &B, params: &Params, w: &mut LevelWork<B>) -> Result<ProjectionReport> {
    let t0 = Instant::now();
    let before = w.error_of(be, false);
    let mut err = before;
    let mut kept = 0;
    for _ in 0..params.project_iters {
        if crate::cancel::requested() {
            return Err(Error::Interrupted);
        }
        w.warp_u(be);
        be.project_step(
            &w.warped,
            &w.tgt,
            PROJECT_BAND,
            params.project_max_step,
            &mut w.du,
        );
        be.compose(&w.u, &w.du, &mut w.u_new);
        let e = w.error_of(be, true);
        if e < err {
            w.accept_new(true);
            err = e;
            kept += 1;
        } else {
            break;
        }
    }
    let report = ProjectionReport {
        error_before: before,
        error_after: err,
        passes_accepted: kept,
        seconds: t0.elapsed().as_secs_f64(),
    };
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// Warps taken from an error check instead of made again, in this test process.
    static REUSED: AtomicUsize = AtomicUsize::new(0);

    /// A reused warp must be the warp a fresh call makes, bit for bit.
    pub(super) fn check_reused_warp<B: Backend>(
        be: &B,
        src: &B::Scalar,
        u: &B::Vector,
        warped: &B::Scalar,
    ) {
        let mut fresh = be.scalar(be.scalar_dims(src)).unwrap();
        be.warp(src, u, 1.0, &mut fresh);
        let (a, b) = (
            be.download_scalar(&fresh).unwrap(),
            be.download_scalar(warped).unwrap(),
        );
        assert!(
            a.data()
                .iter()
                .zip(b.data())
                .all(|(x, y)| x.to_bits() == y.to_bits()),
            "a reused warp differs from W(src, u)"
        );
        REUSED.fetch_add(1, Ordering::Relaxed);
    }

    #[test]
    fn the_warps_an_error_check_left_are_reused_and_are_the_warp_of_u() {
        // A ball moving 1.5 cells along x and growing: several residual iterations on
        // each level, L0 steps and the projection on the finest.
        let d = Dims::cube(16);
        let ball = |cx: f32, r: f32| {
            Field4::from_fn(d, |[x, y, z, t]| {
                let c = cx + 0.05 * t as f32;
                ((x as f32 - c).powi(2) + (y as f32 - 8.0).powi(2) + (z as f32 - 7.5).powi(2))
                    .sqrt()
                    - r
            })
        };
        let (a, b) = (ball(7.0, 4.0), ball(8.5, 4.5));
        let before = REUSED.load(Ordering::Relaxed);
        for method in [Method::L0, Method::L2] {
            let params = Params {
                method,
                project: true,
                ..Params::default()
            };
            let r = register(&crate::cpu::CpuBackend, &a, &b, &params, &mut |_| {}).unwrap();
            assert!(r.report.final_error < 0.5 * r.report.initial_error);
        }
        assert!(
            REUSED.load(Ordering::Relaxed) > before + 4,
            "no warp was reused"
        );
    }

    #[test]
    fn pyramid_halves_to_a_coarsest_of_about_8() {
        let p = pyramid_dims(Dims::cube(64), None);
        assert_eq!(
            p.iter().map(|d| d.nx).collect::<Vec<_>>(),
            vec![64, 32, 16, 8]
        );
        assert_eq!(pyramid_dims(Dims::cube(32), None).len(), 3);
        assert_eq!(pyramid_dims(Dims::cube(32), Some(1)), vec![Dims::cube(32)]);
        assert_eq!(
            pyramid_dims(Dims::new(33, 40, 20, 17), None)
                .last()
                .unwrap(),
            &Dims::new(17, 20, 10, 9)
        );
        // A single frame (a 3D registration): time stays one frame, space still halves.
        assert_eq!(pyramid_dims(Dims::new(32, 32, 32, 1), None).len(), 3);
        assert_eq!(
            pyramid_dims(Dims::new(32, 32, 32, 1), Some(3))
                .last()
                .unwrap(),
            &Dims::new(8, 8, 8, 1)
        );
    }

    #[test]
    fn a_grid_of_2_32_cells_is_refused_with_its_size() {
        assert!(check_indexable(Dims::new(65535, 65537, 1, 1)).is_ok());
        let e = check_indexable(Dims::new(65536, 65536, 1, 1)).unwrap_err();
        assert!(e.to_string().contains("4294967296 cells"), "{e}");
        assert!(check_indexable(Dims::new(1 << 24, 2, 1, 1)).is_ok());
        assert!(check_indexable(Dims::new(2, (1 << 24) + 1, 1, 1)).is_err());
    }

    #[test]
    fn memory_estimate_of_64_cubed() {
        // About 2.6 GiB at 64⁴ on the CPU (1-byte mask) with PCG, 3.1 GiB with Jacobi;
        // the measured peak RSS of a 64⁴ `l0flow register` is 2.49 GiB with PCG's 16-bit
        // vectors and compose's interleaved copy (measured 2026-12-22), 2.28–2.35 GiB
        // without the copy, 2.85 GiB with f32 PCG vectors.
        let gib = |s| memory_estimate(Dims::cube(64), 1, s) as f64 / (1u64 << 30) as f64;
        assert!(
            (2.45..2.8).contains(&gib(LinearSolver::Pcg)),
            "{}",
            gib(LinearSolver::Pcg)
        );
        assert!((2.9..3.2).contains(&gib(LinearSolver::Jacobi)));
    }
}
