//! The pipeline test suite, written once over [`Backend`] and instantiated for every
//! backend by [`backend_suite!`] (as cubecl's `testgen` does), so backends cannot drift.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use l0flow::core::io::{self, npy, LoadOptions};
use l0flow::core::kernels::ustep::OpParams;
use l0flow::core::pipeline::register;
use l0flow::core::report::{IterationReport, LevelReport};
use l0flow::core::solve::{self, LinearWork};
use l0flow::core::{
    interpolate::interpolate, Backend, Dims, Field4, LinearSolver, Method, Params, VecField4,
};

/// A 4D ball (hypersphere SDF in cells) of radius `r` centred at `c`, clamped like
/// mantaflow's output.
pub fn ball4(d: Dims, c: [f32; 4], r: f32) -> Field4 {
    Field4::from_fn(d, |p| {
        let s: f32 = (0..4).map(|a| (p[a] as f32 - c[a]).powi(2)).sum();
        (s.sqrt() - r).clamp(-7.0, 5.0)
    })
}

/// Mean of `u` over the target's surface cells whose normal is within ~18° of the shift
/// direction `dir` (unit): there the data term sees the whole shift (no aperture problem),
/// so `u` must equal it.
pub fn mean_u_along(u: &VecField4, target: &Field4, dir: [f32; 4]) -> [f64; 4] {
    let d = target.dims();
    let mut g = VecField4::zeros(d);
    l0flow::core::kernels::grad::gradient(target, &mut g);
    let dir = glam::Vec4::from_array(dir);
    let mut acc = [0.0f64; 4];
    let mut n = 0.0;
    for i in 0..d.len() {
        let gi = g.at(i);
        let len = gi.length();
        if target.data()[i].abs() < 1.0 && len > 0.5 && (gi.dot(dir) / len).abs() > 0.95 {
            for (a, x) in acc.iter_mut().zip(u.at(i).to_array()) {
                *a += x as f64;
            }
            n += 1.0;
        }
    }
    assert!(n > 10.0, "too few surface cells facing the shift");
    acc.map(|a| a / n)
}

/// A blob translated by a known shift is recovered with the right sign and size.
pub fn translation<B: Backend>(be: &B, method: Method, shift: [f32; 4]) {
    let d = Dims::cube(16);
    let c = [7.0, 7.5, 8.0, 7.5];
    let a = ball4(d, c, 5.0);
    let b = ball4(
        d,
        [
            c[0] + shift[0],
            c[1] + shift[1],
            c[2] + shift[2],
            c[3] + shift[3],
        ],
        5.0,
    );
    let params = Params {
        method,
        project: false,
        ..Params::default()
    };
    let r = register(be, &a, &b, &params, &mut |_| {}).unwrap();
    let norm = shift.iter().map(|s| s * s).sum::<f32>().sqrt();
    let m = mean_u_along(&r.u, &b, shift.map(|s| s / norm));
    for k in 0..4 {
        assert!(
            (m[k] - shift[k] as f64).abs() < 0.3,
            "{method:?}: mean u where the surface faces the shift {m:?}, expected {shift:?}"
        );
    }
    assert!(
        r.report.final_error < 0.2 * r.report.initial_error,
        "{}",
        r.report.table()
    );
}

/// A ball moving one cell a frame along x, and the same motion three cells ahead: a shift
/// of 3 cells in space or of −3 frames in time explain it alike. With the t component's
/// own Tikhonov weight (`beta_time`) the registration moves it in space at the same frame;
/// without, part of it is a shift in time (the smallest flow the data allow is half and
/// half). Mean of u where the surface faces x (in space-time: along (1, 0, 0, −1)).
pub fn time_weight_moves_in_space<B: Backend>(be: &B) {
    let d = Dims::new(24, 12, 12, 12);
    let ball = |x0: f32| {
        Field4::from_fn(d, |p| {
            let c = [x0 + p[3] as f32, 5.5, 5.5];
            let s: f32 = (0..3).map(|a| (p[a] as f32 - c[a]).powi(2)).sum();
            (s.sqrt() - 3.5).clamp(-7.0, 5.0)
        })
    };
    let (a, b) = (ball(4.0), ball(7.0));
    let mean_t = |beta_time: f32| {
        let params = Params {
            beta_time,
            project: false,
            ..Params::default()
        };
        let r = register(be, &a, &b, &params, &mut |_| {}).unwrap();
        assert!(
            r.report.final_error < 0.2 * r.report.initial_error,
            "beta_time {beta_time}: {}",
            r.report.table()
        );
        // The moving surface's 4D normal: (1, 0, 0, −1)/√2 where it faces x.
        let h = std::f32::consts::FRAC_1_SQRT_2;
        mean_u_along(&r.u, &b, [h, 0.0, 0.0, -h])
    };
    let (free, weighed) = (mean_t(0.0), mean_t(10.0));
    assert!(
        (weighed[0] - 3.0).abs() < 0.5 && weighed[3].abs() < 0.3,
        "with beta_time 10: mean u {weighed:?}, expected (3, 0, 0, 0)"
    );
    assert!(
        free[3].abs() > weighed[3].abs() + 0.3,
        "beta_time 0 should shift in time more than beta_time 10: {free:?} vs {weighed:?}"
    );
}

/// A small problem with a non-trivial solution: (grid, g, rhs = g (ψs − ψt), ψs, ψt).
#[allow(clippy::type_complexity)]
fn smooth_problem<B: Backend>(be: &B) -> (Dims, B::Vector, B::Vector, B::Scalar, B::Scalar) {
    let d = Dims::new(12, 10, 8, 6);
    let a = ball4(d, [5.0, 5.0, 4.0, 3.0], 3.5)
        .view()
        .mapv(|v| v.clamp(-3.0, 3.0));
    let a = Field4::from_owned_array(a);
    let b = ball4(d, [6.0, 4.5, 4.0, 3.0], 3.5)
        .view()
        .mapv(|v| v.clamp(-3.0, 3.0));
    let b = Field4::from_owned_array(b);
    let (ga, gb) = (be.upload_scalar(&a).unwrap(), be.upload_scalar(&b).unwrap());
    let mut g = be.vector(d).unwrap();
    be.gradient(&gb, &mut g);
    let mut rhs = be.vector(d).unwrap();
    be.data_rhs(&g, &ga, &gb, &mut rhs);
    (d, g, rhs, ga, gb)
}

/// One L0 increment from u = 0 between `source` and `target` (data-term gradient `g`), in
/// fresh buffers, measured against a current error of ∞ (every improving step counts), on
/// a level whose v-steps kept at most `level_kept` cells before it: what it did, its best
/// increment, the guard's last warp and the level's most kept cells after it.
#[allow(clippy::too_many_arguments)]
fn increment_on_level<B: Backend>(
    be: &B,
    d: Dims,
    p: &Params,
    g: &B::Vector,
    source: &B::Scalar,
    target: &B::Scalar,
    max_steps: usize,
    level_kept: usize,
) -> (solve::l0::L0Stats, B::Vector, B::Scalar, usize) {
    let (mut b, mut mask, mut du, mut best, mut warped) = (
        be.vector(d).unwrap(),
        be.mask(d).unwrap(),
        be.vector(d).unwrap(),
        be.vector(d).unwrap(),
        be.scalar(d).unwrap(),
    );
    let mut w = LinearWork::new(d);
    let data = solve::l0::DataTerm { g, source, target };
    let u0 = be.vector(d).unwrap();
    let guard = solve::l0::Guard { source, u: &u0 };
    let mut scratch = solve::l0::Scratch {
        b: &mut b,
        mask: &mut mask,
        du: &mut du,
        best: &mut best,
        warped: &mut warped,
        lin: &mut w,
    };
    let mut level_kept = level_kept;
    let s = solve::l0::increment(
        be,
        p,
        &data,
        &guard,
        f64::INFINITY,
        p.beta_a0,
        max_steps,
        &mut level_kept,
        &mut scratch,
    )
    .unwrap();
    (s, best, warped, level_kept)
}

/// `beta_coarse` is the weight of the levels coarser than `l0_levels` and of nothing else:
/// with L0 on every level it changes no bit; on a two-level pyramid with L0 on the finest
/// it changes the result; and a coarse weight above `beta_max` (which caps the growth of
/// β_A only) still runs each coarse increment's one step.
pub fn beta_coarse_acts_on_the_coarse_levels_only<B: Backend>(be: &B) {
    let d = Dims::cube(16);
    let a = ball4(d, [7.0, 7.5, 8.0, 7.5], 4.5);
    let b = ball4(d, [9.0, 7.0, 8.0, 8.5], 4.5);
    let run = |l0_levels: usize, beta_coarse: f32| {
        let p = Params {
            levels: Some(2),
            l0_levels,
            beta_coarse,
            beta_max: Params::default().beta_a0,
            project: false,
            ..Params::default()
        };
        register(be, &a, &b, &p, &mut |_| {}).unwrap()
    };
    let (every_1, every_3) = (run(2, 1.0), run(2, 3.0));
    assert_eq!(
        every_1.u, every_3.u,
        "L0 on every level: no level is coarse"
    );
    let (finest_1, finest_3) = (run(1, 1.0), run(1, 3.0));
    assert_ne!(
        finest_1.u, finest_3.u,
        "the coarse level's weight must matter"
    );
    for r in [&finest_1, &finest_3] {
        let coarse = &r.report.levels[0];
        assert!(!coarse.iterations.is_empty());
        for it in &coarse.iterations {
            assert_eq!(it.l0_steps, 1, "one step a coarse increment");
            assert!(it.linear_iters > 0, "the step above beta_max ran: {it:?}");
        }
        assert!(r.report.final_error < 0.5 * r.report.initial_error);
    }
}

/// The finest level's solves loosen as its residual iterations slow (`tol_finest_max`):
/// the coarse level and the finest level's iterations up to the first one after a slow
/// iteration (factor > 1/2) run as with the schedule off, bit for bit; that one solves to
/// `tol·ρ/(1 − ρ)` and takes fewer CG iterations; the registration ends as close.
pub fn tol_finest_max_loosens_the_finest_level_only<B: Backend>(be: &B) {
    let d = Dims::cube(16);
    let a = ball4(d, [7.0, 7.5, 8.0, 7.5], 4.5);
    let b = ball4(d, [9.0, 7.0, 8.0, 8.5], 4.5);
    let run = |tol_finest_max: f32| {
        let p = Params {
            levels: Some(2),
            tol_finest_max,
            project: false,
            ..Params::default()
        };
        register(be, &a, &b, &p, &mut |_| {}).unwrap()
    };
    let off = run(Params::default().tol);
    let on = run(Params::default().tol_finest_max);
    let (lo, ln) = (&off.report.levels, &on.report.levels);
    assert_eq!(lo.len(), 2);
    let key = |it: &IterationReport| (it.error.to_bits(), it.linear_iters, it.l0_steps);
    let keys = |l: &LevelReport| l.iterations.iter().map(key).collect::<Vec<_>>();
    assert_eq!(keys(&lo[0]), keys(&ln[0]), "the coarse level keeps tol");
    let (fo, fnew) = (&lo[1].iterations, &ln[1].iterations);
    let k = (1..fo.len())
        .find(|&k| fo[k - 1].factor > 0.5)
        .expect("the finest level slows down (a factor above 1/2) before its last iteration");
    assert_eq!(
        fo[..k].iter().map(key).collect::<Vec<_>>(),
        fnew[..k].iter().map(key).collect::<Vec<_>>(),
        "before a slow iteration the finest level solves at tol"
    );
    assert!(
        fnew[k].linear_iters < fo[k].linear_iters,
        "after a slow iteration (factor {}) the solve is looser: {} CG iterations, {} at tol",
        fo[k - 1].factor,
        fnew[k].linear_iters,
        fo[k].linear_iters
    );
    let (eo, en) = (off.report.final_error, on.report.final_error);
    assert!(
        en < 1.2 * eo,
        "the looser late solves end as close: {en} against {eo}"
    );
}

/// L2 is the L0 u-step with v ≡ 0 and β_A = β_S.
pub fn l2_is_l0_with_v_zero<B: Backend>(be: &B) {
    let (d, g, rhs, ga, gb) = smooth_problem(be);
    let p = Params {
        tol: 1e-6,
        max_linear_iters: 500,
        ..Params::default()
    };
    let mut w = LinearWork::new(d);
    let mut du_l2 = be.vector(d).unwrap();
    solve::l2::solve(be, &p, &g, &rhs, &mut du_l2, &mut w).unwrap();
    // One half-quadratic step from du = 0 has v = 0 everywhere.
    let p0 = Params {
        beta_a0: p.beta_s(),
        l0_iters: 1,
        beta_max: p.beta_s(),
        ..p.clone()
    };
    // The pipeline's schedule, measured from u = 0; any finite error improves on ∞, so
    // the one step is kept as the best increment.
    let (s, du_l0, _, _) = increment_on_level(be, d, &p0, &g, &ga, &gb, p0.l0_iters, 0);
    assert_eq!(s.steps, 1);
    assert!(s.error.is_finite());
    assert_eq!(s.kept, 0);
    // The step from du = 0 skips the v-step and Dᵀv; run them to show that they would keep
    // no cell and leave the right-hand side as it is.
    let zero = be.vector(d).unwrap();
    let mut mask = be.mask(d).unwrap();
    assert_eq!(be.vstep_mask(&zero, p0.beta_s() / p0.beta_a0, &mut mask), 0);
    let mut b_dtv = be.vector(d).unwrap();
    be.copy_vector(&rhs, &mut b_dtv);
    be.add_dtv(&zero, &mask, p0.beta_a0, &mut b_dtv);
    let (want, got) = (
        be.download_vector(&rhs).unwrap(),
        be.download_vector(&b_dtv).unwrap(),
    );
    assert_eq!(want, got, "Dᵀv of v = 0 must leave b as it is");
    let (x, y) = (
        be.download_vector(&du_l2).unwrap(),
        be.download_vector(&du_l0).unwrap(),
    );
    assert_eq!(x, y, "L2 and the v = 0 L0 u-step must be the same solve");
    assert!(
        x.max_abs().iter().any(|&m| m > 0.05),
        "the test problem has a non-trivial solution"
    );
}

/// The problem of the bundled droplets' first increment at 16⁴: (grid, the source's
/// gradient, the band-clamped source and target).
fn droplets_first_increment<B: Backend>(be: &B) -> (Dims, B::Vector, B::Scalar, B::Scalar) {
    let (a, b) = real_fields("droplets", 16);
    let clamp = |f: &Field4| Field4::from_owned_array(f.view().mapv(|v| v.clamp(-5.0, 5.0)));
    let (ga, gb) = (
        be.upload_scalar(&clamp(&a)).unwrap(),
        be.upload_scalar(&clamp(&b)).unwrap(),
    );
    let d = a.dims();
    let mut g = be.vector(d).unwrap();
    be.gradient(&ga, &mut g);
    (d, g, ga, gb)
}

/// `l0_step_factor`: an increment ends at its first step (after the first) that gains less
/// than the factor on the best so far. Checked against the same increment run every step
/// (factor 1) with a growing step cap, whose best errors give each step's gain.
pub fn l0_step_factor_ends_increment<B: Backend>(be: &B) {
    // Several steps that each lower the error, by different amounts.
    let (d, g, ga, gb) = droplets_first_increment(be);
    let run = |p: &Params, max_steps: usize| {
        let (s, _, _, _) = increment_on_level(be, d, p, &g, &ga, &gb, max_steps, 0);
        (s.steps, s.error)
    };
    let every = Params {
        l0_step_factor: 1.0,
        l0_min_kept: 0.0,
        ..Params::default()
    };
    // best[k] = the best error after k + 1 steps, every step run.
    let cap = 6;
    let best: Vec<f64> = (1..=cap).map(|k| run(&every, k).1).collect();
    let (steps_all, _) = run(&every, cap);
    // Each step's gain on the best before it; a factor between the smallest and the
    // largest of them must end the increment early.
    let ratios: Vec<f64> = (1..steps_all).map(|k| best[k] / best[k - 1]).collect();
    assert!(
        ratios.len() >= 2,
        "the problem must run several improving steps (ran {steps_all})"
    );
    let lo = ratios.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = ratios.iter().cloned().fold(0.0, f64::max);
    assert!(
        lo < hi,
        "step gains {ratios:?} must differ to test a threshold"
    );
    let factor = ((lo + hi) / 2.0) as f32;
    let want = 2 + ratios
        .iter()
        .position(|&r| r >= f64::from(factor))
        .expect("some step gains less than the factor");
    let (steps, err) = run(
        &Params {
            l0_step_factor: factor,
            ..every.clone()
        },
        cap,
    );
    assert!(want < steps_all, "the factor must end the increment early");
    assert_eq!(steps, want, "gains {ratios:?}, factor {factor}");
    assert_eq!(
        err,
        best[want - 1],
        "the small-gain step is kept when it is the best"
    );
}

/// `l0_min_kept`: a step after an increment's first whose v-step keeps fewer cells than
/// that share of the level's most is not solved, and the increment is then exactly its
/// steps before (the best step, its warp and its stats); on a level whose v-steps kept no
/// more than this increment's own, every step runs as with the rule off, and the level's
/// most kept cells come back raised to this increment's.
pub fn l0_min_kept_ends_increment<B: Backend>(be: &B) {
    // Several improving steps, each keeping cells.
    let (d, g, ga, gb) = droplets_first_increment(be);
    let cap = 6;
    let off = Params {
        l0_step_factor: 1.0,
        l0_min_kept: 0.0,
        ..Params::default()
    };
    let on = Params {
        l0_min_kept: 0.01,
        ..off.clone()
    };
    let run = |p: &Params, max_steps: usize, level_kept: usize| {
        let (s, best, warped, kept) =
            increment_on_level(be, d, p, &g, &ga, &gb, max_steps, level_kept);
        let best = be.download_vector(&best).unwrap();
        let warped = be.download_scalar(&warped).unwrap();
        (s, best, warped, kept)
    };
    let (all, all_best, all_warped, all_kept) = run(&off, cap, 0);
    assert!(
        all.steps >= 3,
        "the problem must run several steps ({})",
        all.steps
    );
    assert!(
        all.kept > 0 && all_kept >= all.kept,
        "{all:?}, level {all_kept}"
    );
    // A level whose v-steps kept no more than this increment's: nothing is skipped.
    let (s, best, warped, kept) = run(&on, cap, 0);
    assert_eq!((s.steps, s.error, s.kept), (all.steps, all.error, all.kept));
    assert_eq!((best, warped, kept), (all_best, all_warped, all_kept));
    // A level that kept 200 times more cells before: the second step keeps under 1 % of
    // them and is not solved, leaving the first step exactly.
    let many = 200 * all_kept;
    let (first, first_best, first_warped, _) = run(&off, 1, 0);
    let (s, best, warped, kept) = run(&on, cap, many);
    assert_eq!(
        (s.steps, s.error, s.kept, s.warped_is_best),
        (1, first.error, 0, first.warped_is_best)
    );
    assert_eq!(best, first_best, "the increment is its first step");
    assert_eq!(warped, first_warped, "the guard's warp is the first step's");
    assert_eq!(kept, many, "the level's most kept cells stay");
    assert!(
        first.error > all.error,
        "the later steps gained: the skip mattered"
    );
}

/// PCG reaches its tolerance, and Jacobi converges to the same solution.
pub fn pcg_and_jacobi_agree<B: Backend>(be: &B) {
    let (d, g, rhs, _, _) = smooth_problem(be);
    let op = OpParams {
        beta_t: 0.05,
        beta: 0.3,
        beta_time: 0.0,
    };
    let mut w = LinearWork::new(d);
    let mut x_cg = be.vector(d).unwrap();
    let pc = Params {
        solver: LinearSolver::Pcg,
        tol: 1e-6,
        max_linear_iters: 1000,
        ..Params::default()
    };
    let s = solve::linear_solve(be, &pc, &g, op, &rhs, &mut x_cg, &mut w).unwrap();
    assert!(s.converged && s.rel_residual <= 1e-6, "{s:?}");
    let mut x_j = be.vector(d).unwrap();
    let pj = Params {
        solver: LinearSolver::Jacobi,
        tol: 1e-5,
        max_linear_iters: 20000,
        jacobi_omega: 0.9,
        ..pc
    };
    let s = solve::linear_solve(be, &pj, &g, op, &rhs, &mut x_j, &mut w).unwrap();
    assert!(s.converged, "{s:?}");
    let (a, b) = (
        be.download_vector(&x_cg).unwrap(),
        be.download_vector(&x_j).unwrap(),
    );
    let scale = a.max_abs().iter().fold(0.0f32, |m, v| m.max(*v));
    for c in 0..4 {
        for (p, q) in a.comp(c).iter().zip(b.comp(c)) {
            assert!(
                (p - q).abs() < 2e-3 * scale.max(1.0),
                "PCG {p} vs Jacobi {q}"
            );
        }
    }
}

/// PCG keeps its vectors in 16 bits, yet meets a tight tolerance on the true residual
/// `|b − A x| / |b|` (not only on its updated one), for a right-hand side in any units:
/// 10⁻⁶ would be below f16's normal range unscaled and 10⁵ above its largest value.
pub fn pcg_meets_tight_tolerances_in_any_units<B: Backend>(be: &B) {
    let (d, g, rhs, _, _) = smooth_problem(be);
    let op = OpParams {
        beta_t: 0.05,
        beta: 0.3,
        beta_time: 0.0,
    };
    let host = be.download_vector(&rhs).unwrap();
    let p = Params {
        solver: LinearSolver::Pcg,
        tol: 1e-6,
        max_linear_iters: 2000,
        ..Params::default()
    };
    let mut w = LinearWork::new(d);
    let mut solutions = vec![];
    for units in [1e-6f32, 1.0, 1e5] {
        let mut b = host.clone();
        for c in 0..4 {
            b.comp_mut(c).iter_mut().for_each(|v| *v *= units);
        }
        let b = be.upload_vector(&b).unwrap();
        let mut x = be.vector(d).unwrap();
        let s = solve::linear_solve_from_zero(be, &p, &g, op, &b, &mut x, &mut w).unwrap();
        assert!(s.converged, "units {units}: {s:?}");
        let mut r = be.vector(d).unwrap();
        let rr = be.residual(&g, op, &b, &x, &mut r);
        let rel = (rr / be.dot(&b, &b)).sqrt();
        assert!(rel <= 2e-6, "units {units}: true residual {rel:e} ({s:?})");
        let mut x = be.download_vector(&x).unwrap();
        for c in 0..4 {
            x.comp_mut(c).iter_mut().for_each(|v| *v /= units);
        }
        solutions.push(x);
    }
    let scale = solutions[1].max_abs().iter().fold(0.0f32, |m, v| m.max(*v));
    assert!(scale > 0.01, "the test problem has a non-trivial solution");
    for x in &solutions {
        for c in 0..4 {
            for (p, q) in x.comp(c).iter().zip(solutions[1].comp(c)) {
                assert!((p - q).abs() < 1e-4 * scale, "{p} vs {q}");
            }
        }
    }
}

/// Multigrid-preconditioned CG solves the same system as block-Jacobi PCG, to its
/// tolerance, in fewer iterations (16⁴: one coarse grid of 8⁴ below).
pub fn multigrid_agrees_with_pcg<B: Backend>(be: &B) {
    let d = Dims::cube(16);
    let a = ball4(d, [7.0, 7.5, 8.0, 7.5], 5.0)
        .view()
        .mapv(|v| v.clamp(-5.0, 5.0));
    let b = ball4(d, [8.5, 7.0, 8.0, 8.0], 5.0)
        .view()
        .mapv(|v| v.clamp(-5.0, 5.0));
    let (a, b) = (Field4::from_owned_array(a), Field4::from_owned_array(b));
    let (ga, gb) = (be.upload_scalar(&a).unwrap(), be.upload_scalar(&b).unwrap());
    let mut g = be.vector(d).unwrap();
    be.gradient(&ga, &mut g);
    let mut rhs = be.vector(d).unwrap();
    be.data_rhs(&g, &ga, &gb, &mut rhs);
    let op = OpParams {
        beta_t: 0.01,
        beta: 0.5,
        beta_time: 0.0,
    };
    assert_eq!(solve::mg::coarse_dims(d), vec![Dims::cube(8)]);
    let mut w = LinearWork::new(d);
    let solve_with = |solver, w: &mut LinearWork<B>| {
        let p = Params {
            solver,
            tol: 1e-6,
            max_linear_iters: 2000,
            ..Params::default()
        };
        let mut x = be.vector(d).unwrap();
        let s = solve::linear_solve(be, &p, &g, op, &rhs, &mut x, w).unwrap();
        assert!(s.converged && s.rel_residual <= 1e-6, "{solver:?}: {s:?}");
        (s.iterations, be.download_vector(&x).unwrap())
    };
    let (k_cg, x_cg) = solve_with(LinearSolver::Pcg, &mut w);
    let (k_mg, x_mg) = solve_with(LinearSolver::Multigrid, &mut w);
    assert!(w
        .f32
        .as_ref()
        .and_then(|f| f.mg.as_ref())
        .is_some_and(|h| h.depth() == 1));
    assert!(
        2 * k_mg < k_cg,
        "multigrid {k_mg} iterations, block-Jacobi {k_cg}"
    );
    let scale = x_cg.max_abs().iter().fold(0.0f32, |m, v| m.max(*v));
    assert!(scale > 0.05, "the test problem has a non-trivial solution");
    for c in 0..4 {
        for (p, q) in x_cg.comp(c).iter().zip(x_mg.comp(c)) {
            assert!((p - q).abs() < 1e-3 * scale, "PCG {p} vs multigrid {q}");
        }
    }
}

/// The half-quadratic surrogate `E(u, v) = Σ (r − g·u)² + β_T|u|² + β_S #{v ≠ 0}
/// + β_A |Du − v|²` does not increase over v/u steps at fixed β_A.
pub fn l0_energy_decreases<B: Backend>(be: &B) {
    let (d, g, rhs, _, _) = smooth_problem(be);
    let beta_a = 0.4f32;
    let params = Params {
        tol: 1e-7,
        max_linear_iters: 2000,
        beta_s: Some(0.05),
        ..Params::default()
    };
    let op = OpParams {
        beta_t: params.beta_t,
        beta: beta_a,
        beta_time: params.beta_time,
    };
    let mut w = LinearWork::new(d);
    let (mut u, mut b, mut mask) = (
        be.vector(d).unwrap(),
        be.vector(d).unwrap(),
        be.mask(d).unwrap(),
    );
    // Start from the L2 solution with a weak weight so that some gradients are large.
    let weak = OpParams {
        beta_t: params.beta_t,
        beta: 0.02,
        beta_time: params.beta_time,
    };
    solve::linear_solve(be, &params, &g, weak, &rhs, &mut u, &mut w).unwrap();
    let gh = be.download_vector(&g).unwrap();
    let rh = be.download_vector(&rhs).unwrap();
    let mut last = f64::INFINITY;
    for step in 0..4 {
        let thr = params.beta_s() / beta_a;
        let kept = be.vstep_mask(&u, thr, &mut mask);
        let uh = be.download_vector(&u).unwrap();
        let e_after_v =
            surrogate_energy(&gh, &rh, &uh, thr, params.beta_t, params.beta_s(), beta_a);
        assert!(
            e_after_v <= last * (1.0 + 1e-6),
            "step {step}: v-step raised E {last} -> {e_after_v}"
        );
        be.copy_vector(&rhs, &mut b);
        be.add_dtv(&u, &mask, beta_a, &mut b);
        let v_of = uh.clone();
        solve::linear_solve(be, &params, &g, op, &b, &mut u, &mut w).unwrap();
        let uh = be.download_vector(&u).unwrap();
        let e_after_u = surrogate_energy_fixed_v(
            &gh,
            &rh,
            &uh,
            &v_of,
            thr,
            params.beta_t,
            params.beta_s(),
            beta_a,
        );
        assert!(
            e_after_u <= e_after_v * (1.0 + 1e-5) + 1e-9,
            "step {step}: u-step raised E {e_after_v} -> {e_after_u} (kept {kept})"
        );
        last = e_after_u;
    }
}

/// Data term with the residual recovered from `b = g r`: since `g gᵀ u` and `b` only see
/// `r` through `g`, the energy `Σ (r − g·u)²` equals `Σ (g·u)² − 2 b·u + const`.
fn data_energy(g: &VecField4, b: &VecField4, u: &VecField4, beta_t: f32) -> f64 {
    let mut e = 0.0f64;
    for i in 0..u.dims().len() {
        let (gi, ui, bi) = (g.at(i), u.at(i), b.at(i));
        e += (gi.dot(ui) as f64).powi(2) - 2.0 * bi.dot(ui) as f64
            + beta_t as f64 * ui.dot(ui) as f64;
    }
    e
}

fn jac(u: &VecField4, i: usize) -> [glam::Vec4; 4] {
    let d = u.dims();
    l0flow::core::kernels::diff::jacobian(u, d, i, d.coords(i))
}

fn surrogate_energy(
    g: &VecField4,
    b: &VecField4,
    u: &VecField4,
    thr: f32,
    bt: f32,
    bs: f32,
    ba: f32,
) -> f64 {
    // With v from the v-step on u itself.
    surrogate_energy_fixed_v(g, b, u, u, thr, bt, bs, ba)
}

#[allow(clippy::too_many_arguments)]
fn surrogate_energy_fixed_v(
    g: &VecField4,
    b: &VecField4,
    u: &VecField4,
    v_of: &VecField4,
    thr: f32,
    bt: f32,
    bs: f32,
    ba: f32,
) -> f64 {
    let mut e = data_energy(g, b, u, bt);
    for i in 0..u.dims().len() {
        let jv = jac(v_of, i);
        let kept = jv.iter().map(|v| v.dot(*v)).sum::<f32>() > thr;
        let ju = jac(u, i);
        let mut pen = 0.0f64;
        for a in 0..4 {
            let diff = if kept { ju[a] - jv[a] } else { ju[a] };
            pen += diff.dot(diff) as f64;
        }
        e += ba as f64 * pen + if kept { bs as f64 } else { 0.0 };
    }
    e
}

/// `W(W(ψ, u1), du) ≈ W(ψ, compose(u1, du))` on smooth fields.
pub fn composition_law<B: Backend>(be: &B) {
    let d = Dims::new(16, 14, 12, 10);
    let psi = Field4::from_fn(d, |[x, y, z, t]| {
        (0.3 * x as f32).sin() + (0.25 * y as f32).cos() + 0.1 * z as f32 * (0.2 * t as f32).sin()
    });
    let u1 = VecField4::from_fn(d, |[x, y, _, t]| {
        glam::Vec4::new(
            0.8 * (0.2 * y as f32).sin(),
            0.5,
            -0.4 * (0.1 * x as f32).cos(),
            0.3 * (0.3 * t as f32).sin(),
        )
    });
    let du = VecField4::from_fn(d, |[x, _, z, _]| {
        glam::Vec4::new(
            0.3,
            -0.2 * (0.2 * z as f32).cos(),
            0.25,
            0.1 * (0.1 * x as f32).sin(),
        )
    });
    let (gp, gu1, gdu) = (
        be.upload_scalar(&psi).unwrap(),
        be.upload_vector(&u1).unwrap(),
        be.upload_vector(&du).unwrap(),
    );
    let (mut w1, mut w2, mut w3) = (
        be.scalar(d).unwrap(),
        be.scalar(d).unwrap(),
        be.scalar(d).unwrap(),
    );
    be.warp(&gp, &gu1, 1.0, &mut w1);
    be.warp(&w1, &gdu, 1.0, &mut w2);
    let mut u = be.vector(d).unwrap();
    be.compose(&gu1, &gdu, &mut u);
    be.warp(&gp, &u, 1.0, &mut w3);
    let (a, b) = (
        be.download_scalar(&w2).unwrap(),
        be.download_scalar(&w3).unwrap(),
    );
    // Compare away from the clamped borders (the maps reach up to ~2 cells).
    let mut worst = 0.0f32;
    for t in 3..d.nt - 3 {
        for z in 3..d.nz - 3 {
            for y in 3..d.ny - 3 {
                for x in 3..d.nx - 3 {
                    worst = worst.max((a.get(x, y, z, t) - b.get(x, y, z, t)).abs());
                }
            }
        }
    }
    assert!(worst < 0.05, "composition law violated by {worst}");
}

/// The repository's bundled small real pairs (32³ × 32 frames), at full size or
/// restricted to `size`⁴ (16 keeps the software-GPU suite fast).
pub fn real_fields(pair: &str, size: usize) -> (Field4, Field4) {
    let (pa, pb) = bundled(pair);
    let (mut a, mut b) = (load(&pa), load(&pb));
    while a.dims().nx > size {
        let d = a.dims().halved();
        let (mut ca, mut cb) = (Field4::zeros(d), Field4::zeros(d));
        l0flow::core::kernels::resample::restrict(&a, 0.5, &mut ca);
        l0flow::core::kernels::resample::restrict(&b, 0.5, &mut cb);
        (a, b) = (ca, cb);
    }
    (a, b)
}

/// The repository's bundled small real pairs (32³ × 32 frames).
pub fn bundled(pair: &str) -> (PathBuf, PathBuf) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data")
        .join(pair);
    (root.join("A"), root.join("B"))
}

pub fn load(p: &Path) -> Field4 {
    io::load(p, LoadOptions::default()).unwrap().field
}

/// End to end on a real pair in both directions: final < initial, L0 < L2 (at 32⁴, inputs as
/// stored), the defaults below both with the pieces carried, the flow file round-trips,
/// and interpolation reproduces A at α = 0 and ≈ B at α = 1.
pub fn real_pair<B: Backend>(be: &B, pair: &str, size: usize) {
    let (a, b) = real_fields(pair, size);
    let tmp = std::env::temp_dir().join(format!(
        "l0flow-suite-{}-{pair}-{}",
        std::process::id(),
        be.describe()
            .replace(|c: char| !c.is_ascii_alphanumeric(), "")
    ));
    std::fs::create_dir_all(&tmp).unwrap();
    for (name, s, t) in [("a2b", &a, &b), ("b2a", &b, &a)] {
        let l2 = register(
            be,
            s,
            t,
            &Params {
                method: Method::L2,
                project: false,
                redistance: false,
                ..Params::default()
            },
            &mut |_| {},
        )
        .unwrap();
        let l0 = register(
            be,
            s,
            t,
            &Params {
                project: false,
                redistance: false,
                ..Params::default()
            },
            &mut |_| {},
        )
        .unwrap();
        // The defaults (re-distanced coarse levels, projection): below L0 as stored (and
        // at 32⁴ below L2 too; at 16⁴ the pair is two pyramid levels and the two meet),
        // and the target's drops carried.
        let def = register(be, s, t, &Params::default(), &mut |_| {}).unwrap();
        let ed = def.report.final_error;
        let bar = if size == 32 {
            l2.report.final_error.min(l0.report.final_error)
        } else {
            l0.report.final_error
        };
        assert!(
            ed < bar,
            "{pair} {name}: default {ed} not below L2 {} / L0 {} as stored",
            l2.report.final_error,
            l0.report.final_error
        );
        if let Some(r) = def.report.pieces.as_ref().and_then(|p| p.class(8)?.recall) {
            // At 16⁴ a drop is a dozen cells, and a cell of its rim is a tenth of it.
            let want = if size == 32 { 0.95 } else { 0.85 };
            assert!(
                r >= want,
                "{pair} {name}: {:.1} % of the pieces carried",
                100.0 * r
            );
        }
        let (i, e2, e0) = (
            l0.report.initial_error,
            l2.report.final_error,
            l0.report.final_error,
        );
        eprintln!("{pair} {name} at {size}^4: initial {i:.4} L2 {e2:.4} L0 {e0:.4}");
        assert!(
            e2 < 0.25 * i && e0 < 0.25 * i,
            "{pair} {name}: too little improvement"
        );
        if size == 32 {
            // Measured on the bundled 32⁴ pairs as stored (docs/defaults.md §5): L0 ends
            // below L2 in all four cases, by 15 % to 51 %. (Re-distanced, both end within
            // a few cells of zero error at 32⁴ and the comparison is noise: §10; at 64⁴ L0
            // wins all four there too.)
            assert!(e0 < e2, "{pair} {name}: L0 {e0} is not below L2 {e2}");
        }
        let f = tmp.join(format!("{name}.npz"));
        npy::write_flow(&f, &l0.u).unwrap();
        let back = npy::read_flow(&f).unwrap();
        assert_eq!(back, l0.u);
        let at0 = interpolate(be, s, t, &l0.u, Some(&l2.u), 0.0).unwrap();
        assert_eq!(l0flow::core::kernels::metric::error(&at0, s), 0.0);
        let at1 = interpolate(be, s, t, &l0.u, None, 1.0).unwrap();
        let e1 = l0flow::core::kernels::metric::error(&at1, t);
        // At α = 1 the material lands where it started, so the one-way in-between is
        // W(s, u) but where the splat's collisions (liquid first) or hole filling pick
        // another source. Measured close to it and at most 0.1 % above: within 2·10⁻⁵
        // relative on the 32⁴ pairs with every solve at `tol`, 1.04·10⁻³ above on the 32⁴
        // dam break A→B with the finest level's late solves loosened (`tol_finest_max`),
        // 1.1–4.8 % lower on the 16⁴ dam break A→B (40 000 of its 65 536 cells differ
        // slightly), whose whole error there is under one misaligned cell's (100/N %):
        // closeness is 2 % or a tenth of a cell, and never more than 0.2 % above.
        let cell = 100.0 / s.dims().len() as f64;
        assert!(
            e1 <= e0 * (1.0 + 2e-3) && (e1 - e0).abs() < (0.02 * e0).max(0.1 * cell),
            "one-way α = 1 error {e1} vs registration {e0}"
        );
    }
    let _ = std::fs::remove_dir_all(&tmp);
}

/// A drop that moves further than 4× the stored band, beside a large still body (a pool),
/// is carried by the registration because the inputs are re-distanced (docs/method.md §1) — and is
/// lost without it, which the test checks too, so it cannot pass for another reason.
pub fn far_drop_is_carried<B: Backend>(be: &B) {
    let d = Dims::new(24, 24, 24, 16);
    let band = 1.5; // the cache's narrow band: 8 cells of motion is more than 4× it
    let take = |x0: f32| {
        Field4::from_fn(d, |[x, y, z, t]| {
            let pool = z as f32 - 5.5;
            let c = [x0 + 0.25 * t as f32, 12.0, 16.0 - 0.25 * t as f32];
            let drop =
                ((x as f32 - c[0]).powi(2) + (y as f32 - c[1]).powi(2) + (z as f32 - c[2]).powi(2))
                    .sqrt()
                    - 3.0;
            pool.min(drop).clamp(-band, band)
        })
    };
    let (a, b) = (take(5.0), take(13.0));
    let run = |redistance: bool| {
        let p = Params {
            redistance,
            ..Params::default()
        };
        let r = register(be, &a, &b, &p, &mut |_| {}).unwrap();
        let pieces = r.report.pieces.clone().unwrap();
        let c = pieces.class(32).unwrap().clone();
        assert_eq!(c.pieces, d.nt, "one drop a frame");
        eprintln!(
            "far drop, redistance {redistance}: error {:.4} %, {}",
            r.report.final_error,
            pieces.summary()
        );
        c.recall.unwrap()
    };
    let carried = run(true);
    assert!(
        carried >= 0.95,
        "re-distanced: {:.1} % of the drop carried",
        100.0 * carried
    );
    let stored = run(false);
    assert!(
        stored < 0.5,
        "as stored: {:.1} % carried — the test no longer needs re-distancing",
        100.0 * stored
    );
}

/// docs/method.md §7: a blob translated 12 cells, with a piecewise-constant flow (the shift on the
/// blob, zero elsewhere), gives the blob whole at α = 0.5, exactly half-way, with the
/// material-following scheme — and the scaled warp does not (it reads the flow of the air
/// half-way). α = 0 gives A, α = 1 gives B (two-way) and W(A, u) (one-way).
pub fn material_in_between<B: Backend>(be: &B) {
    use l0flow::core::interpolate::{interpolate_with, Scheme};
    let d = Dims::new(32, 16, 16, 8);
    let (r, shift) = (3.5f32, 12.0f32);
    let centre = |x0: f32, t: usize| [x0 + 0.25 * t as f32, 7.5, 7.5];
    let ball = |x0: f32| {
        Field4::from_fn(d, |[x, y, z, t]| {
            let c = centre(x0, t);
            (((x as f32 - c[0]).powi(2) + (y as f32 - c[1]).powi(2) + (z as f32 - c[2]).powi(2))
                .sqrt()
                - r)
                .clamp(-5.0, 5.0)
        })
    };
    let (a, b) = (ball(6.0), ball(6.0 + shift));
    let on = |psi: &Field4, s: f32| {
        VecField4::from_fn(d, |[x, y, z, t]| {
            let v = psi.get(x, y, z, t);
            glam::Vec4::new(if v < 1.5 { s } else { 0.0 }, 0.0, 0.0, 0.0)
        })
    };
    let (u12, u21) = (on(&b, shift), on(&a, -shift));
    // Liquid share of the cells within r − 0.5 of a centre, over all frames.
    let inside = |f: &Field4, x0: f32| {
        let (mut n, mut wet) = (0, 0);
        for t in 0..d.nt {
            let c = centre(x0, t);
            for z in 0..d.nz {
                for y in 0..d.ny {
                    for x in 0..d.nx {
                        let q = ((x as f32 - c[0]).powi(2)
                            + (y as f32 - c[1]).powi(2)
                            + (z as f32 - c[2]).powi(2))
                        .sqrt();
                        if q < r - 0.5 {
                            n += 1;
                            wet += (f.get(x, y, z, t) < 0.0) as usize;
                        }
                    }
                }
            }
        }
        wet as f64 / n as f64
    };
    let half = 6.0 + 0.5 * shift;
    let material = interpolate_with(be, &a, &b, &u12, Some(&u21), 0.5, Scheme::Material).unwrap();
    assert_eq!(
        inside(&material, half),
        1.0,
        "material: the blob is not whole half-way"
    );
    // (A cell or two at the rim, where the blob's flow and the air's meet.)
    assert!(
        inside(&material, 6.0) < 0.05,
        "material: liquid left where A's blob was"
    );
    assert!(
        inside(&material, 6.0 + shift) < 0.05,
        "material: liquid already where B's is"
    );
    let one_way = interpolate_with(be, &a, &b, &u12, None, 0.5, Scheme::Material).unwrap();
    assert_eq!(
        inside(&one_way, half),
        1.0,
        "material one-way: the blob is not whole"
    );
    let scaled = interpolate_with(be, &a, &b, &u12, Some(&u21), 0.5, Scheme::Scaled).unwrap();
    let kept = inside(&scaled, half);
    assert!(kept < 0.5, "the scaled warp kept {:.0} % of the blob half-way: the test no longer tells the schemes apart", 100.0 * kept);
    // The ends.
    let e = l0flow::core::kernels::metric::error;
    let at0 = interpolate_with(be, &a, &b, &u12, Some(&u21), 0.0, Scheme::Material).unwrap();
    assert_eq!(at0, a, "α = 0 is not A");
    let at1 = interpolate_with(be, &a, &b, &u12, Some(&u21), 1.0, Scheme::Material).unwrap();
    assert_eq!(at1, b, "α = 1 is not B");
    let w = interpolate_with(be, &a, &b, &u12, None, 1.0, Scheme::Scaled).unwrap();
    let w1 = interpolate_with(be, &a, &b, &u12, None, 1.0, Scheme::Material).unwrap();
    let worst = w
        .data()
        .iter()
        .zip(w1.data())
        .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
    assert!(worst < 1e-3, "one-way α = 1 is {worst} from W(A, u)");
    assert!(e(&w1, &w) < 1e-9);
}

/// Instantiates the suite for one backend: `backend_suite!(cpu, || Some(CpuBackend), 32);`
/// (the last argument: the size the real pairs are run at).
/// The constructor returns `None` when the backend is unavailable (the test then passes
/// with a loud message, unless the backend is required).
#[macro_export]
macro_rules! backend_suite {
    ($name:ident, $make:expr, $size:expr) => {
        mod $name {
            #[allow(unused_imports)]
            use super::*;
            use l0flow::core::Method;

            macro_rules! t {
                ($test:ident, $body:expr) => {
                    #[test]
                    fn $test() {
                        if let Some(be) = ($make)() {
                            ($body)(&be);
                        }
                    }
                };
            }

            t!(translation_x_l2, |be| suite::translation(
                be,
                Method::L2,
                [2.0, 0.0, 0.0, 0.0]
            ));
            t!(translation_x_l0, |be| suite::translation(
                be,
                Method::L0,
                [2.0, 0.0, 0.0, 0.0]
            ));
            t!(translation_4d_l2, |be| suite::translation(
                be,
                Method::L2,
                [1.0, -1.5, 0.5, 1.0]
            ));
            t!(translation_4d_l0, |be| suite::translation(
                be,
                Method::L0,
                [1.0, -1.5, 0.5, 1.0]
            ));
            t!(time_weight_moves_in_space, |be| {
                suite::time_weight_moves_in_space(be)
            });
            t!(l2_is_l0_with_v_zero, |be| suite::l2_is_l0_with_v_zero(be));
            t!(tol_finest_max_loosens_the_finest_level_only, |be| {
                suite::tol_finest_max_loosens_the_finest_level_only(be)
            });
            t!(beta_coarse_acts_on_the_coarse_levels_only, |be| {
                suite::beta_coarse_acts_on_the_coarse_levels_only(be)
            });
            t!(pcg_and_jacobi_agree, |be| suite::pcg_and_jacobi_agree(be));
            t!(pcg_meets_tight_tolerances_in_any_units, |be| {
                suite::pcg_meets_tight_tolerances_in_any_units(be)
            });
            t!(multigrid_agrees_with_pcg, |be| {
                suite::multigrid_agrees_with_pcg(be)
            });
            t!(l0_energy_decreases, |be| suite::l0_energy_decreases(be));
            t!(l0_step_factor_ends_increment, |be| {
                suite::l0_step_factor_ends_increment(be)
            });
            t!(l0_min_kept_ends_increment, |be| {
                suite::l0_min_kept_ends_increment(be)
            });
            t!(composition_law, |be| suite::composition_law(be));
            t!(far_drop_is_carried, |be| suite::far_drop_is_carried(be));
            t!(material_in_between, |be| suite::material_in_between(be));
            t!(space_points, |be| suite::space_points(be));
            t!(stop_rule, |be| suite::stop_rule(be, $size));
            t!(real_pair_droplets, |be| suite::real_pair(
                be, "droplets", $size
            ));
            t!(real_pair_dambreak, |be| suite::real_pair(
                be, "dambreak", $size
            ));
        }
    };
}

/// The stop rule, read back from the report: a level ends when an iteration is
/// rejected, at the cap, or at its `stop_patience`-th consecutive slow iteration (the
/// coarsest level's forced ones not counted) — and never earlier.
pub fn stop_rule<B: Backend>(be: &B, size: usize) {
    let (a, b) = real_fields("droplets", size);
    let mut continued_after_slow = 0;
    for method in [Method::L2, Method::L0] {
        for patience in [1, 2] {
            let p = Params {
                method,
                stop_patience: patience,
                project: false,
                ..Params::default()
            };
            let r = register(be, &a, &b, &p, &mut |_| {}).unwrap();
            let n = r.report.levels.len();
            for (k, level) in r.report.levels.iter().enumerate() {
                let coarsest = k == 0;
                let threshold = if coarsest {
                    p.stop_factor_coarsest
                } else if k + 1 == n {
                    p.stop_factor_finest
                } else {
                    p.stop_factor
                } as f64;
                let its = &level.iterations;
                let mut slow = 0;
                for (i, it) in its.iter().enumerate() {
                    let last = i + 1 == its.len();
                    let forced = coarsest && i + 1 < p.min_iters_coarsest;
                    slow = if it.factor > threshold && !forced {
                        slow + 1
                    } else {
                        0
                    };
                    if slow > 0 && !last {
                        continued_after_slow += 1;
                    }
                    let ends = !it.accepted
                        || slow >= patience
                        || i + 1 == p.max_residual_iters
                        || it.error == 0.0;
                    assert_eq!(
                        ends,
                        last,
                        "{method:?}, patience {patience}, level {k}/{n}, iteration {}: \
                         accepted {}, factor {:.3}, {slow} slow in a row",
                        i + 1,
                        it.accepted,
                        it.factor
                    );
                }
            }
        }
    }
    assert!(
        continued_after_slow > 0,
        "no level went on after a slow iteration: the test says nothing about patience"
    );
}

/// Two backends give the same registration: final error to 1e-3 relative, and the
/// deformations within 0.1 cells (float summation order differs; the accept/stop
/// decisions must not). With PCG's 16-bit vectors the two backends' u-steps differ by an
/// f16 rounding here and there, and the L0 v-step's threshold then keeps a slightly
/// different set of cells: at 16⁴ dam break B→A the first 16⁴ step keeps 5.1 % of the
/// cells on one and 5.2 % on the other, every step is accepted alike with the same
/// iteration counts, the final errors agree to five digits, and the flows differ by up to
/// 0.069 cells there (0.0005–0.0083 in the seven other runs; the bound was 0.05 with
/// f32 vectors).
pub fn backends_agree<A: Backend, B: Backend>(a_be: &A, b_be: &B) {
    let size: usize = std::env::var("L0FLOW_AGREE_SIZE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(16);
    for pair in ["droplets", "dambreak"] {
        let (a, b) = real_fields(pair, size);
        for (name, s, t) in [("a2b", &a, &b), ("b2a", &b, &a)] {
            for method in [Method::L2, Method::L0] {
                let p = Params {
                    method,
                    ..Params::default()
                };
                let ra = register(a_be, s, t, &p, &mut |_| {}).unwrap();
                let rb = register(b_be, s, t, &p, &mut |_| {}).unwrap();
                let (ea, eb) = (ra.report.final_error, rb.report.final_error);
                let mut worst = 0.0f32;
                for c in 0..4 {
                    for (x, y) in ra.u.comp(c).iter().zip(rb.u.comp(c)) {
                        worst = worst.max((x - y).abs());
                    }
                }
                eprintln!(
                    "{pair} {name} {method:?} at {size}^4: {} {ea:.5} vs {} {eb:.5}, \
                     deformations within {worst:.4} cells",
                    a_be.describe(),
                    b_be.describe()
                );
                assert!(
                    (ea - eb).abs() <= 1e-3 * ea.max(1e-4),
                    "{pair} {name} {method:?}: final error {ea} vs {eb}"
                );
                assert!(
                    worst < 0.1,
                    "{pair} {name} {method:?}: deformations differ by {worst} cells"
                );
            }
        }
    }
}

/// The `--grid` path on two backends: flows solved on a 16⁴ grid of the bundled droplets
/// pair, applied at its full 32⁴ block by block (refined per frame), give the same
/// in-betweens (both schemes) and the same error on both.
pub fn grid_path_agrees<A: Backend, B: Backend>(a_be: &A, b_be: &B) {
    use l0flow::core::interpolate::Scheme;
    use l0flow::core::io::FrameReader;
    use l0flow::core::resolution::{self, Apply, Blocks, Refine};
    let (a, b) = real_fields("droplets", 32);
    let coarse = Dims::cube(16);
    let down =
        |f: &Field4| resolution::downsample(&mut FrameReader::from_field(f, "x"), coarse).unwrap();
    let (ca, cb) = (down(&a), down(&b));
    let p = Params::default();
    let u12 = register(a_be, &ca, &cb, &p, &mut |_| {}).unwrap().u;
    let u21 = register(a_be, &cb, &ca, &p, &mut |_| {}).unwrap().u;
    let refine = Some(Refine {
        passes: 2,
        max_step: 0.5,
    });
    let (ab, ba) = (Apply { u: &u12, refine }, Apply { u: &u21, refine });
    fn stream<X: Backend>(
        be: &X,
        a: &Field4,
        b: &Field4,
        ab: Apply<'_>,
        ba: Apply<'_>,
        scheme: Scheme,
    ) -> Field4 {
        let d = a.dims();
        let mut out = Field4::zeros(d);
        let n = d.frame_len();
        resolution::interpolate_stream(
            be,
            &mut FrameReader::from_field(a, "a"),
            &mut FrameReader::from_field(b, "b"),
            ab,
            Some(ba),
            0.5,
            scheme,
            d,
            Blocks::Frames(5),
            |t, f| {
                out.data_mut()[t * n..(t + 1) * n].copy_from_slice(&f);
                Ok(())
            },
        )
        .unwrap();
        out
    }
    for scheme in [Scheme::Material, Scheme::Scaled] {
        let (x, y) = (
            stream(a_be, &a, &b, ab, ba, scheme),
            stream(b_be, &a, &b, ab, ba, scheme),
        );
        let worst = x
            .data()
            .iter()
            .zip(y.data())
            .fold(0.0f32, |m, (p, q)| m.max((p - q).abs()));
        let e = l0flow::core::kernels::metric::error(&x, &y);
        assert!(
            e < 1e-3,
            "{scheme}: the backends' in-betweens differ on {e} % of the domain (largest difference {worst})"
        );
        assert!(x.data().iter().any(|&v| v < 0.0), "{scheme}: no liquid");
    }
    let measure = |be: &dyn Fn(&mut FrameReader, &mut FrameReader) -> f64| {
        be(
            &mut FrameReader::from_field(&a, "a"),
            &mut FrameReader::from_field(&b, "b"),
        )
    };
    let ea = measure(&|ra, rb| {
        resolution::measure_stream(a_be, ra, rb, ab, Blocks::Frames(7))
            .unwrap()
            .error
    });
    let eb = measure(&|ra, rb| {
        resolution::measure_stream(b_be, ra, rb, ab, Blocks::Frames(7))
            .unwrap()
            .error
    });
    assert!(
        (ea - eb).abs() <= 1e-3 * ea.max(1e-3),
        "W(A, u) vs B: {ea} % on one backend, {eb} % on the other"
    );
}

/// Takes of the bundled 2D droplets space (`data/droplets2d`) at `size`: `(0, 1)` as the
/// third take of a small space.
pub fn space_take(name: &str, size: usize) -> Field4 {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/droplets2d");
    let mut f = load(&root.join(name));
    while f.dims().nx > size {
        let mut c = Field4::zeros(f.dims().halved());
        l0flow::core::kernels::resample::restrict(&f, 0.5, &mut c);
        f = c;
    }
    f
}

/// A parameter space over the backend (`l0flow::core::space`): three real takes at 16⁴
/// (the droplets pair at (0, 0) and (1, 0), the 2D space's (0, 1)), a triangle. A point
/// on the pair's edge is the pair's two-way in-between bit for bit, a take's point is the
/// take, a point outside says so, and an interior point by every scheme lies between the
/// takes (its liquid volume in their range) and nearer the simulated centre than the
/// cross-fade.
pub fn space_points<B: Backend>(be: &B) {
    use l0flow::core::interpolate::{interpolate_with, Scheme as Pair};
    use l0flow::core::space::{cross_fade, Point, Scheme, Space};
    let (a, b) = real_fields("droplets", 16);
    let c = space_take("s0_h1", 16);
    let pts = vec![
        Point(vec![0.0, 0.0]),
        Point(vec![1.0, 0.0]),
        Point(vec![0.0, 1.0]),
    ];
    let takes = vec![a.clone(), b.clone(), c.clone()];
    let mut sp =
        Space::build_in_memory(be, pts, takes, &Params::default(), Scheme::Nearest).unwrap();
    assert_eq!(sp.store.flows.len(), 6, "every ordered pair registered");
    let (u12, u21) = (&sp.store.flows[&(0, 1)], &sp.store.flows[&(1, 0)]);
    let edge = sp.at(be, &Point(vec![0.3, 0.0])).unwrap();
    let pair = interpolate_with(be, &a, &b, u12, Some(u21), 0.3, Pair::Material).unwrap();
    let bits = |f: &Field4| f.data().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert!(
        bits(&edge) == bits(&pair),
        "an edge point is the pair's in-between"
    );
    assert!(bits(&sp.at(be, &Point(vec![1.0, 0.0])).unwrap()) == bits(&b));
    assert!(bits(&sp.at(be, &Point(vec![0.0, 1.0])).unwrap()) == bits(&c));
    let e = sp.at(be, &Point(vec![0.8, 0.8])).unwrap_err().to_string();
    assert!(e.contains("(0.8, 0.8)") && e.contains("polygon"), "{e}");
    let truth = space_take("s0.5_h0.5", 16);
    let at = Point(vec![0.25, 0.25]);
    let w = sp.weights(&at).unwrap();
    let fade = cross_fade(&[&a, &b, &c], &w);
    let liquid = |f: &Field4| f.data().iter().filter(|&&x| x < 0.0).count();
    let vols = [liquid(&a), liquid(&b), liquid(&c)];
    let (lo, hi) = (*vols.iter().min().unwrap(), *vols.iter().max().unwrap());
    for scheme in [Scheme::Nearest, Scheme::Merged, Scheme::Shared] {
        sp.scheme = scheme;
        let f = sp.at(be, &at).unwrap();
        assert!(f.first_non_finite().is_none(), "{scheme}: finite");
        let v = liquid(&f);
        assert!(
            (v as f64) > 0.9 * lo as f64 && (v as f64) < 1.1 * hi as f64,
            "{scheme}: volume {v} outside the takes' {vols:?}"
        );
        let (ef, ec) = (
            l0flow::core::kernels::metric::error(&f, &truth),
            l0flow::core::kernels::metric::error(&fade, &truth),
        );
        assert!(
            ef < ec,
            "{scheme}: error {ef} against the centre, cross-fade {ec}"
        );
    }
}
