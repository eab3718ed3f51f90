//! The u-step: the matrix-free operator `A u = (g gᵀ + T) u + β L u` (docs/method.md §4.3), its
//! block-Jacobi (Sherman–Morrison) preconditioner, the residual, a damped Jacobi sweep,
//! and CG's fused update. Twin of `shaders/ustep.wgsl`; the update's `x += α d`,
//! `r −= α q` are `axpy` in `shaders/vecops.wgsl` on the GPU.
//!
//! The same operator serves both methods: L2 uses `β = β_S`, the L0 u-step `β = β_A`.
//! `T = diag(β_T, β_T, β_T, β_T + β_time)`: the Tikhonov weight of the flow, with the t
//! component's own extra share (a displacement in time costs more than one in space when
//! `β_time > 0`; with `β_time = 0` every kernel gives the bits it gave before the weight
//! existed).

use glam::Vec4;
use multiversion::multiversion;

use super::rows::{
    add_row_sums, neighbour_sum_run, par_runs, rows4, rows_per_run, run_degrees, x_degrees, Run,
};
use crate::field::{Dims, VecField4};

/// The scalars of one linear system.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OpParams {
    /// Tikhonov weight `β_T`.
    pub beta_t: f32,
    /// Smoothness weight `β` (`β_S` for L2, `β_A` in the L0 u-step).
    pub beta: f32,
    /// The t component's extra Tikhonov weight `β_time` (its weight is `β_T + β_time`).
    pub beta_time: f32,
}

impl OpParams {
    /// The Tikhonov weight of component `c`: `β_T`, and `β_T + β_time` for t.
    #[inline(always)]
    pub fn tikhonov(self, c: usize) -> f32 {
        if c == 3 {
            self.beta_t + self.beta_time
        } else {
            self.beta_t
        }
    }
}

/// `M_p⁻¹ y` with `M_p = g gᵀ + D`, `D = diag(a, a, a, a_t)` (Sherman–Morrison):
/// `z = D⁻¹ (y − g s)`, `s = (gᵀD⁻¹y)/(1 + gᵀD⁻¹g)`, written with `ρ = a/a_t` as
/// `s = (g·y − g_t y_t (1 − ρ))/(a + g·g − g_t² (1 − ρ))` summed lane by lane, so that
/// `a_t = a` (ρ = 1) gives `(y − g (g·y)/(a + g·g)) / a` to the bit.
#[inline(always)]
pub fn block_inverse(g: Vec4, a: f32, a_t: f32, y: Vec4) -> Vec4 {
    let rho = Vec4::new(1.0, 1.0, 1.0, a / a_t);
    let s = (g * rho).dot(y) / (a + (g * rho).dot(g));
    (y - g * s) / Vec4::new(a, a, a, a_t)
}

/// [`block_inverse`] on one cell of component rows: `z_c = (y_c − g_c s) / a_c`,
/// `s = (g·ρy)/(a + g·ρg)` (`ρ = (1, 1, 1, a/a_t)`); returns `(y·z, y·y)` in f32.
#[inline(always)]
fn block_inverse_at(g: [f32; 4], a: f32, a_t: f32, y: [f32; 4]) -> ([f32; 4], f32, f32) {
    let rho = a / a_t;
    let gy = g[0] * y[0] + g[1] * y[1] + g[2] * y[2] + g[3] * y[3] * rho;
    let gg = g[0] * g[0] + g[1] * g[1] + g[2] * g[2] + g[3] * g[3] * rho;
    let s = gy / (a + gg);
    let lane = |c: usize| (y[c] - g[c] * s) / if c == 3 { a_t } else { a };
    let z = [lane(0), lane(1), lane(2), lane(3)];
    let yz = y[0] * z[0] + y[1] * z[1] + y[2] * z[2] + y[3] * z[3];
    let yy = y[0] * y[0] + y[1] * y[1] + y[2] * y[2] + y[3] * y[3];
    (z, yz, yy)
}

/// The longest run on grid `d`, in cells: [`rows_per_run`] rows (one row, longer than
/// `RUN_CELLS` itself, on a grid whose rows are).
fn run_len(d: Dims) -> usize {
    rows_per_run(d) * d.nx
}

/// Scratch of the operator kernels: the neighbour sums of the four components of a run,
/// one run of per-cell values to reduce, and the run's degrees.
fn op_scratch(d: Dims) -> impl Fn() -> Vec<f32> + Sync + Send {
    let len = run_len(d);
    move || vec![0.0; 6 * len]
}

/// Splits op scratch into the four neighbour-sum runs, the reduction run and the degrees,
/// each `len` long.
#[inline(always)]
#[allow(clippy::type_complexity)]
fn split_scratch(s: &mut [f32], len: usize) -> ([&mut [f32]; 4], &mut [f32], &mut [f32]) {
    let (sums, rest) = s.split_at_mut(4 * len);
    let (tmp, rest) = rest.split_at_mut(len);
    let mut it = sums.chunks_exact_mut(len);
    let sums = std::array::from_fn(|_| it.next().expect("4 runs"));
    (sums, tmp, &mut rest[..len])
}

/// The neighbour sums of the four components of `x` on run `r`.
#[inline(always)]
fn run_sums(x: &VecField4, r: Run, sums: &mut [&mut [f32]; 4]) {
    for (c, s) in sums.iter_mut().enumerate() {
        neighbour_sum_run(x.comp(c), x.dims(), r, s);
    }
}

/// `[v[c][..n]]`: the rows re-sliced to a length the compiler can see, so that the loops
/// over them carry no bounds checks and vectorise.
#[inline(always)]
fn cut(v: [&[f32]; 4], n: usize) -> [&[f32]; 4] {
    v.map(|r| &r[..n])
}

/// [`cut`] for the four output rows.
#[inline(always)]
fn cut_mut(v: [&mut [f32]; 4], n: usize) -> [&mut [f32]; 4] {
    v.map(|r| &mut r[..n])
}

/// `(A x)_j = g (g·x) + T x + β (deg x − Σ_n x_n)` at cell j of a row.
#[inline(always)]
fn op_cell(
    g: &[&[f32]; 4],
    p: OpParams,
    x: &[&[f32]; 4],
    deg: f32,
    s: &[&[f32]; 4],
    j: usize,
) -> [f32; 4] {
    let gx = g[0][j] * x[0][j] + g[1][j] * x[1][j] + g[2][j] * x[2][j] + g[3][j] * x[3][j];
    // Four explicit lanes, not `array::from_fn`: that one was left out of line once the
    // loops ran over runs, which made every cell a call.
    let lane =
        |c: usize| g[c][j] * gx + p.tikhonov(c) * x[c][j] + p.beta * (deg * x[c][j] - s[c][j]);
    [lane(0), lane(1), lane(2), lane(3)]
}

/// What the operator kernels see of one run: the runs of `g`, `x` and of `x`'s neighbour
/// sums, each cut to the run's length, and every cell's degree.
struct OpRow<'a> {
    g: [&'a [f32]; 4],
    x: [&'a [f32]; 4],
    s: [&'a [f32]; 4],
    deg: &'a [f32],
    range: std::ops::Range<usize>,
}

impl OpRow<'_> {
    /// `(A x)` at cell `j` of the run.
    #[inline(always)]
    fn op(&self, p: OpParams, j: usize) -> [f32; 4] {
        op_cell(&self.g, p, &self.x, self.deg[j], &self.s, j)
    }

    /// The diagonal weights at cell `j`: `a = β_T + β·deg` of the space components and
    /// `a + β_time` of t.
    #[inline(always)]
    fn diag(&self, p: OpParams, j: usize) -> (f32, f32) {
        let a = p.beta_t + p.beta * self.deg[j];
        (a, a + p.beta_time)
    }
}

/// Runs `f(run, out, tmp)` on every run of the stencil kernels `apply`, `residual` and
/// `jacobi_sweep` — the neighbour sums of `x` made, the runs cut to a visible length —
/// and, when `reduce`, returns the sum of the per-cell values `f` leaves in `tmp`, reduced
/// row by row as the per-row kernels did.
fn op_rows(
    g: &VecField4,
    x: &VecField4,
    out: &mut VecField4,
    reduce: bool,
    f: impl Fn(&OpRow<'_>, [&mut [f32]; 4], &mut [f32]) + Sync + Send,
) -> f64 {
    let d = x.dims();
    let nx = d.nx;
    let dx = x_degrees(nx);
    let rows = rows_per_run(d);
    par_runs(
        d,
        rows,
        [out],
        op_scratch(d),
        |r, [o], scratch, acc: &mut [f64; 1]| {
            let len = r.rows() * nx;
            let (mut sums, tmp, deg) = split_scratch(scratch, len);
            run_sums(x, r, &mut sums);
            run_degrees(d, r, &dx, deg);
            let row = OpRow {
                g: cut(rows4(g, r.range(nx)), len),
                x: cut(rows4(x, r.range(nx)), len),
                s: cut(sums.each_ref().map(|v| &**v), len),
                deg: &deg[..len],
                range: r.range(nx),
            };
            let o = cut_mut(o, len);
            f(&row, o, &mut tmp[..len]);
            if reduce {
                add_row_sums(tmp, nx, r.rows(), &mut acc[0]);
            }
        },
    )[0]
}

/// `out = A x`; returns `x·out` (the fused dot product CG needs).
pub fn apply(g: &VecField4, p: OpParams, x: &VecField4, out: &mut VecField4) -> f64 {
    op_rows(g, x, out, true, |r, o, tmp| apply_run(r, p, o, tmp))
}

/// [`apply`] on one run: `o = A x` and each cell's `x·(A x)` in `tmp`. Compiled also for
/// the wider vector units (multiversion picks one at run time); the operations are the
/// same element-wise ones (no fused multiply-add), so every version gives the same bits.
#[multiversion(targets("x86_64+avx2+avx", "x86_64+sse4.1"))]
fn apply_run<'a>(r: &OpRow<'a>, p: OpParams, o: [&mut [f32]; 4], tmp: &mut [f32]) {
    let [o0, o1, o2, o3] = o;
    let xr = &r.x;
    for j in 0..r.deg.len() {
        let v = r.op(p, j);
        o0[j] = v[0];
        o1[j] = v[1];
        o2[j] = v[2];
        o3[j] = v[3];
        tmp[j] = xr[0][j] * v[0] + xr[1][j] * v[1] + xr[2][j] * v[2] + xr[3][j] * v[3];
    }
}

/// Scratch of the preconditioner kernels: each cell's `r·z` and `r·r` on a run, and the
/// run's degrees.
fn precondition_scratch(d: Dims) -> impl Fn() -> Vec<f32> + Sync + Send {
    let len = run_len(d);
    move || vec![0.0f32; 3 * len]
}

/// `z = M⁻¹ r` (block Jacobi); returns `[r·z, r·r]`.
pub fn precondition(g: &VecField4, p: OpParams, r: &VecField4, z: &mut VecField4) -> [f64; 2] {
    let d = r.dims();
    let nx = d.nx;
    let dx = x_degrees(nx);
    par_runs(
        d,
        rows_per_run(d),
        [z],
        precondition_scratch(d),
        |run, [o], tmp, acc| {
            let len = run.rows() * nx;
            let (gr, rr) = (
                cut(rows4(g, run.range(nx)), len),
                cut(rows4(r, run.range(nx)), len),
            );
            let o = cut_mut(o, len);
            precondition_run(d, run, &dx, &gr, p, &rr, o, tmp, acc);
        },
    )
}

/// `z = M⁻¹ r` on one run, with `[r·z, r·r]` added to `acc` row by row; `tmp` is scratch
/// of three runs.
#[allow(clippy::too_many_arguments)]
#[multiversion(targets("x86_64+avx2+avx", "x86_64+sse4.1"))]
fn precondition_run(
    d: Dims,
    run: Run,
    dx: &[f32],
    g: &[&[f32]; 4],
    p: OpParams,
    r: &[&[f32]; 4],
    z: [&mut [f32]; 4],
    tmp: &mut [f32],
    acc: &mut [f64; 2],
) {
    let len = run.rows() * d.nx;
    let (t_rz, rest) = tmp.split_at_mut(len);
    let (t_rr, rest) = rest.split_at_mut(len);
    let deg = &mut rest[..len];
    run_degrees(d, run, dx, deg);
    let [z0, z1, z2, z3] = z;
    for j in 0..len {
        let a = p.beta_t + p.beta * deg[j];
        let (zi, rz, r2) = block_inverse_at(
            [g[0][j], g[1][j], g[2][j], g[3][j]],
            a,
            a + p.beta_time,
            [r[0][j], r[1][j], r[2][j], r[3][j]],
        );
        z0[j] = zi[0];
        z1[j] = zi[1];
        z2[j] = zi[2];
        z3[j] = zi[3];
        t_rz[j] = rz;
        t_rr[j] = r2;
    }
    add_row_sums(t_rz, d.nx, run.rows(), &mut acc[0]);
    add_row_sums(t_rr, d.nx, run.rows(), &mut acc[1]);
}

/// One fused CG step after `q = A p`: `x += α p`, `r −= α q`, `z = M⁻¹ r`;
/// returns `[r·z, r·r]` of the new residual. One pass over the cells.
#[allow(clippy::too_many_arguments)]
pub fn cg_update(
    g: &VecField4,
    p: OpParams,
    alpha: f32,
    dir: &VecField4,
    q: &VecField4,
    x: &mut VecField4,
    r: &mut VecField4,
    z: &mut VecField4,
) -> [f64; 2] {
    let d = dir.dims();
    let nx = d.nx;
    let dx = x_degrees(nx);
    par_runs(
        d,
        rows_per_run(d),
        [x, r, z],
        precondition_scratch(d),
        |run, [mut xo, mut ro, zo], tmp, acc| {
            let len = run.rows() * nx;
            let (gr, dr, qr) = (
                cut(rows4(g, run.range(nx)), len),
                cut(rows4(dir, run.range(nx)), len),
                cut(rows4(q, run.range(nx)), len),
            );
            cg_step_run(alpha, dr, qr, &mut xo, &mut ro, len);
            let [r0, r1, r2, r3] = ro;
            let rr = [&r0[..len], &r1[..len], &r2[..len], &r3[..len]];
            let zz = cut_mut(zo, len);
            precondition_run(d, run, &dx, &gr, p, &rr, zz, tmp, acc);
        },
    )
}

/// `x += α d`, `r −= α q` on one run of `len` cells (multiversioned as [`apply_run`]).
#[multiversion(targets("x86_64+avx2+avx", "x86_64+sse4.1"))]
fn cg_step_run(
    alpha: f32,
    d: [&[f32]; 4],
    q: [&[f32]; 4],
    x: &mut [&mut [f32]; 4],
    r: &mut [&mut [f32]; 4],
    len: usize,
) {
    for c in 0..4 {
        let (xc, rc, dc, qc) = (&mut x[c][..len], &mut r[c][..len], d[c], q[c]);
        for j in 0..len {
            xc[j] += alpha * dc[j];
            rc[j] -= alpha * qc[j];
        }
    }
}

/// `r = b − A x`; returns `r·r`.
pub fn residual(
    g: &VecField4,
    p: OpParams,
    b: &VecField4,
    x: &VecField4,
    r: &mut VecField4,
) -> f64 {
    op_rows(g, x, r, true, |row, o, tmp| {
        let br = cut(rows4(b, row.range.clone()), row.deg.len());
        residual_run(row, p, br, o, tmp)
    })
}

/// [`residual`] on one run (multiversioned as [`apply_run`]).
#[multiversion(targets("x86_64+avx2+avx", "x86_64+sse4.1"))]
fn residual_run<'a>(
    row: &OpRow<'a>,
    p: OpParams,
    br: [&[f32]; 4],
    o: [&mut [f32]; 4],
    tmp: &mut [f32],
) {
    let [o0, o1, o2, o3] = o;
    for j in 0..row.deg.len() {
        let v = row.op(p, j);
        let rc = [
            br[0][j] - v[0],
            br[1][j] - v[1],
            br[2][j] - v[2],
            br[3][j] - v[3],
        ];
        o0[j] = rc[0];
        o1[j] = rc[1];
        o2[j] = rc[2];
        o3[j] = rc[3];
        tmp[j] = rc[0] * rc[0] + rc[1] * rc[1] + rc[2] * rc[2] + rc[3] * rc[3];
    }
}

/// One damped block-Jacobi sweep: `out = (1 − ω) x + ω M⁻¹ (b + β Σ_n x_n)`.
pub fn jacobi_sweep(
    g: &VecField4,
    p: OpParams,
    omega: f32,
    b: &VecField4,
    x: &VecField4,
    out: &mut VecField4,
) {
    op_rows(g, x, out, false, |row, [o0, o1, o2, o3], _| {
        let (gr, xr, s) = (&row.g, &row.x, &row.s);
        let br = cut(rows4(b, row.range.clone()), row.deg.len());
        for j in 0..row.deg.len() {
            let y = |c: usize| br[c][j] + p.beta * s[c][j];
            let (a, a_t) = row.diag(p, j);
            let (xn, _, _) = block_inverse_at(
                [gr[0][j], gr[1][j], gr[2][j], gr[3][j]],
                a,
                a_t,
                [y(0), y(1), y(2), y(3)],
            );
            o0[j] = (1.0 - omega) * xr[0][j] + omega * xn[0];
            o1[j] = (1.0 - omega) * xr[1][j] + omega * xn[1];
            o2[j] = (1.0 - omega) * xr[2][j] + omega * xn[2];
            o3[j] = (1.0 - omega) * xr[3][j] + omega * xn[3];
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Dims;
    use crate::kernels::dot::dot;

    /// The per-cell formulas of the docstrings, one cell at a time: the reference the
    /// row kernels are checked against.
    mod reference {
        use super::super::*;
        use crate::field::Dims;
        use crate::kernels::diff::{degree, neighbour_sum};

        pub fn op(g: &VecField4, p: OpParams, x: &VecField4, i: usize) -> Vec4 {
            let d = x.dims();
            let (sum, deg) = neighbour_sum(x, d, i, d.coords(i));
            let (gi, xi) = (g.at(i), x.at(i));
            let tik = Vec4::new(p.tikhonov(0), p.tikhonov(1), p.tikhonov(2), p.tikhonov(3));
            gi * gi.dot(xi) + tik * xi + p.beta * (deg * xi - sum)
        }

        pub fn diag(d: Dims, p: OpParams, i: usize) -> (f32, f32) {
            let a = p.beta_t + p.beta * degree(d, d.coords(i));
            (a, a + p.beta_time)
        }

        pub fn jacobi(
            g: &VecField4,
            p: OpParams,
            w: f32,
            b: &VecField4,
            x: &VecField4,
            i: usize,
        ) -> Vec4 {
            let d = x.dims();
            let (sum, _) = neighbour_sum(x, d, i, d.coords(i));
            let (a, a_t) = diag(d, p, i);
            let xn = block_inverse(g.at(i), a, a_t, b.at(i) + p.beta * sum);
            (1.0 - w) * x.at(i) + w * xn
        }
    }

    fn random_vec(d: Dims, seed: u64) -> VecField4 {
        let mut s = seed;
        let mut rnd = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        };
        VecField4::from_fn(d, |_| Vec4::new(rnd(), rnd(), rnd(), rnd()))
    }

    fn close(a: Vec4, b: Vec4, what: &str, i: usize) {
        let tol = 1e-5 * (1.0 + b.abs().max_element());
        assert!(
            (a - b).abs().max_element() <= tol,
            "{what} at cell {i}: {a} vs {b}"
        );
    }

    #[test]
    fn row_kernels_match_the_per_cell_formulas() {
        for beta_time in [0.0, 0.9] {
            row_kernels_match_with(OpParams {
                beta_t: 0.03,
                beta: 0.7,
                beta_time,
            });
        }
    }

    fn row_kernels_match_with(p: OpParams) {
        // Odd sizes and axes of one cell: every border case of the row traversal.
        for d in [
            Dims::new(5, 4, 3, 2),
            Dims::new(1, 3, 2, 4),
            Dims::new(7, 1, 1, 3),
            Dims::new(2, 2, 2, 1),
            Dims::new(1, 1, 1, 1),
            // Rows longer than a run (one row a run), and runs that end inside a plane.
            Dims::new(1030, 2, 1, 2),
            Dims::new(300, 5, 2, 1),
        ] {
            let (g, x, b) = (random_vec(d, 1), random_vec(d, 2), random_vec(d, 3));
            let mut out = VecField4::zeros(d);
            let xax = apply(&g, p, &x, &mut out);
            let mut want = 0.0f64;
            for i in 0..d.len() {
                let v = reference::op(&g, p, &x, i);
                close(out.at(i), v, "apply", i);
                want += x.at(i).dot(v) as f64;
            }
            assert!((xax - want).abs() <= 1e-5 * (1.0 + want.abs()), "x·Ax");

            let rr = residual(&g, p, &b, &x, &mut out);
            let mut want = 0.0f64;
            for i in 0..d.len() {
                let v = b.at(i) - reference::op(&g, p, &x, i);
                close(out.at(i), v, "residual", i);
                want += v.dot(v) as f64;
            }
            assert!((rr - want).abs() <= 1e-5 * (1.0 + want), "r·r");

            jacobi_sweep(&g, p, 0.8, &b, &x, &mut out);
            for i in 0..d.len() {
                close(
                    out.at(i),
                    reference::jacobi(&g, p, 0.8, &b, &x, i),
                    "jacobi",
                    i,
                );
            }

            let [rz, r2] = precondition(&g, p, &b, &mut out);
            let (mut wz, mut w2) = (0.0f64, 0.0f64);
            for i in 0..d.len() {
                let z = {
                    let (a, a_t) = reference::diag(d, p, i);
                    block_inverse(g.at(i), a, a_t, b.at(i))
                };
                close(out.at(i), z, "precondition", i);
                wz += b.at(i).dot(z) as f64;
                w2 += b.at(i).dot(b.at(i)) as f64;
            }
            assert!(
                (rz - wz).abs() <= 1e-5 * (1.0 + wz.abs()) && (r2 - w2).abs() <= 1e-5 * (1.0 + w2)
            );

            // cg_update: x += α d, r −= α q, z = M⁻¹ r.
            let (dir, q) = (random_vec(d, 4), random_vec(d, 5));
            let (mut x2, mut r2f, mut z) = (x.clone(), b.clone(), VecField4::zeros(d));
            let [rz, _] = cg_update(&g, p, 0.3, &dir, &q, &mut x2, &mut r2f, &mut z);
            let mut wz = 0.0f64;
            for i in 0..d.len() {
                close(x2.at(i), x.at(i) + 0.3 * dir.at(i), "cg x", i);
                let ri = b.at(i) - 0.3 * q.at(i);
                close(r2f.at(i), ri, "cg r", i);
                let zi = {
                    let (a, a_t) = reference::diag(d, p, i);
                    block_inverse(g.at(i), a, a_t, ri)
                };
                close(z.at(i), zi, "cg z", i);
                wz += ri.dot(zi) as f64;
            }
            assert!((rz - wz).abs() <= 1e-5 * (1.0 + wz.abs()), "cg r·z");
        }
    }

    #[test]
    fn block_inverse_inverts() {
        let g = Vec4::new(0.3, -1.2, 0.7, 0.1);
        let y = Vec4::new(1.0, 2.0, -3.0, 0.5);
        for (a, a_t) in [(1.7, 1.7), (1.7, 4.2), (0.05, 3.0)] {
            let z = block_inverse(g, a, a_t, y);
            let back = g * g.dot(z) + Vec4::new(a, a, a, a_t) * z;
            assert!((back - y).abs().max_element() < 1e-5, "{a} {a_t}: {back}");
            // The per-lane form used by the row kernels.
            let (zl, _, _) = block_inverse_at(g.to_array(), a, a_t, y.to_array());
            let tol = 1e-6 * (1.0 + z.abs().max_element());
            assert!(
                (Vec4::from_array(zl) - z).abs().max_element() < tol,
                "{zl:?} {z}"
            );
        }
        // ρ = 1: the isotropic formula, to the bit.
        let (a, gy) = (1.7f32, g.to_array());
        let (zl, _, _) = block_inverse_at(gy, a, a, y.to_array());
        let s = (gy[0] * y.x + gy[1] * y.y + gy[2] * y.z + gy[3] * y.w)
            / (a + (gy[0] * gy[0] + gy[1] * gy[1] + gy[2] * gy[2] + gy[3] * gy[3]));
        for c in 0..4 {
            assert_eq!(
                zl[c].to_bits(),
                ((y.to_array()[c] - gy[c] * s) / a).to_bits()
            );
        }
    }

    #[test]
    fn operator_is_symmetric_positive() {
        let d = Dims::new(4, 3, 3, 2);
        let mut s = 3u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        };
        let g = VecField4::from_fn(d, |_| Vec4::new(rnd(), rnd(), rnd(), rnd()));
        let x = VecField4::from_fn(d, |_| Vec4::new(rnd(), rnd(), rnd(), rnd()));
        let y = VecField4::from_fn(d, |_| Vec4::new(rnd(), rnd(), rnd(), rnd()));
        let p = OpParams {
            beta_t: 0.01,
            beta: 0.5,
            beta_time: 0.7,
        };
        let (mut ax, mut ay) = (VecField4::zeros(d), VecField4::zeros(d));
        let xax = apply(&g, p, &x, &mut ax);
        apply(&g, p, &y, &mut ay);
        assert!(xax > 0.0);
        assert!((dot(&ax, &y) - dot(&x, &ay)).abs() < 1e-5);
    }
}
