//! The u-step: the matrix-free operator `A u = (g gᵀ + β_T I) u + β L u` (SPEC §4.3), its
//! block-Jacobi (Sherman–Morrison) preconditioner, a damped Jacobi sweep, the data
//! right-hand side, and the fused vector operations of preconditioned CG. Twin of
//! `shaders/ustep.wgsl`.
//!
//! The same operator serves both methods: L2 uses `β = β_S`, the L0 u-step `β = β_A`.

use glam::Vec4;

use super::par_plane_sum;
use super::rows::{neighbour_sum_row, par_rows, rows4, sum_f64, x_degrees, Row, RowNeighbours};
use crate::field::{Field4, VecField4};

/// The scalars of one linear system.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OpParams {
    /// Tikhonov weight `β_T`.
    pub beta_t: f32,
    /// Smoothness weight `β` (`β_S` for L2, `β_A` in the L0 u-step).
    pub beta: f32,
}

/// `M_p⁻¹ y` with `M_p = g gᵀ + a I`: `(y − g (g·y)/(a + g·g)) / a` (Sherman–Morrison).
#[inline(always)]
pub fn block_inverse(g: Vec4, a: f32, y: Vec4) -> Vec4 {
    (y - g * (g.dot(y) / (a + g.dot(g)))) / a
}

/// [`block_inverse`] on one cell of component rows: `z_c = (y_c − g_c s) / a`,
/// `s = (g·y)/(a + g·g)`; returns `(y·z, y·y)` in f32.
#[inline(always)]
fn block_inverse_at(g: [f32; 4], a: f32, y: [f32; 4]) -> ([f32; 4], f32, f32) {
    let gy = g[0] * y[0] + g[1] * y[1] + g[2] * y[2] + g[3] * y[3];
    let gg = g[0] * g[0] + g[1] * g[1] + g[2] * g[2] + g[3] * g[3];
    let s = gy / (a + gg);
    let z = std::array::from_fn(|c| (y[c] - g[c] * s) / a);
    let yz = y[0] * z[0] + y[1] * z[1] + y[2] * z[2] + y[3] * z[3];
    let yy = y[0] * y[0] + y[1] * y[1] + y[2] * y[2] + y[3] * y[3];
    (z, yz, yy)
}

/// Scratch of the operator kernels: the neighbour sums of the four components of a row,
/// and one row of per-cell values to reduce.
fn op_scratch(nx: usize) -> impl Fn() -> Vec<f32> + Sync + Send {
    move || vec![0.0; 5 * nx]
}

/// Splits op scratch into the four neighbour-sum rows and the reduction row.
#[inline(always)]
fn split_scratch(s: &mut [f32], nx: usize) -> ([&mut [f32]; 4], &mut [f32]) {
    let (sums, tmp) = s.split_at_mut(4 * nx);
    let mut it = sums.chunks_exact_mut(nx);
    let sums = std::array::from_fn(|_| it.next().expect("4 rows"));
    (sums, &mut tmp[..nx])
}

/// The neighbour sums of the four components of `x` on row `r`.
#[inline(always)]
fn row_sums(x: &VecField4, nx: usize, r: Row, nb: &RowNeighbours, sums: &mut [&mut [f32]; 4]) {
    for (c, s) in sums.iter_mut().enumerate() {
        neighbour_sum_row(x.comp(c), nx, r, nb, s);
    }
}

/// `[v[c][..n]]`: the rows re-sliced to a length the compiler can see, so that the loops
/// over them carry no bounds checks and vectorise.
#[inline(always)]
fn cut(v: [&[f32]; 4], n: usize) -> [&[f32]; 4] {
    v.map(|r| &r[..n])
}

/// `(A x)_j = g (g·x) + β_T x + β (deg x − Σ_n x_n)` at cell j of a row.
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
    std::array::from_fn(|c| g[c][j] * gx + p.beta_t * x[c][j] + p.beta * (deg * x[c][j] - s[c][j]))
}

/// What the operator kernels see of one row: the rows of `g`, `x` and of `x`'s neighbour
/// sums, each cut to the row's length, and every cell's degree (`base + dx[j]`).
struct OpRow<'a> {
    g: [&'a [f32]; 4],
    x: [&'a [f32]; 4],
    s: [&'a [f32]; 4],
    dx: &'a [f32],
    base: f32,
    range: std::ops::Range<usize>,
}

impl OpRow<'_> {
    /// `(A x)` at cell `j` of the row.
    #[inline(always)]
    fn op(&self, p: OpParams, j: usize) -> [f32; 4] {
        op_cell(&self.g, p, &self.x, self.base + self.dx[j], &self.s, j)
    }

    /// The diagonal weight `β_T + β·deg` at cell `j`.
    #[inline(always)]
    fn diag(&self, p: OpParams, j: usize) -> f32 {
        p.beta_t + p.beta * (self.base + self.dx[j])
    }
}

/// Runs `f(row, out, tmp)` on every row of the stencil kernels `apply`, `residual` and
/// `jacobi_sweep` — the neighbour sums of `x` made, the rows cut to a visible length — and
/// returns the sum of its results (each a row's f64 reduction of `tmp`, or 0).
fn op_rows(
    g: &VecField4,
    x: &VecField4,
    out: &mut VecField4,
    f: impl Fn(&OpRow<'_>, [&mut [f32]; 4], &mut [f32]) -> f64 + Sync + Send,
) -> f64 {
    let d = x.dims();
    let nx = d.nx;
    let dx = x_degrees(nx);
    par_rows(d, [out], op_scratch(nx), |r, [o], scratch| {
        let nb = RowNeighbours::new(d, r);
        let (mut sums, tmp) = split_scratch(scratch, nx);
        row_sums(x, nx, r, &nb, &mut sums);
        let row = OpRow {
            g: cut(rows4(g, r.range(nx)), nx),
            x: cut(rows4(x, r.range(nx)), nx),
            s: cut(sums.each_ref().map(|v| &**v), nx),
            dx: &dx[..nx],
            base: nb.count as f32,
            range: r.range(nx),
        };
        let [o0, o1, o2, o3] = o;
        let o = [&mut o0[..nx], &mut o1[..nx], &mut o2[..nx], &mut o3[..nx]];
        [f(&row, o, &mut tmp[..nx])]
    })[0]
}

/// `out = A x`; returns `x·out` (the fused dot product CG needs).
pub fn apply(g: &VecField4, p: OpParams, x: &VecField4, out: &mut VecField4) -> f64 {
    op_rows(g, x, out, |r, [o0, o1, o2, o3], tmp| {
        let xr = &r.x;
        for j in 0..r.dx.len() {
            let v = r.op(p, j);
            o0[j] = v[0];
            o1[j] = v[1];
            o2[j] = v[2];
            o3[j] = v[3];
            tmp[j] = xr[0][j] * v[0] + xr[1][j] * v[1] + xr[2][j] * v[2] + xr[3][j] * v[3];
        }
        sum_f64(tmp)
    })
}

/// `Σ_p a_p·b_p` over all four components, in f64, plane order.
pub fn dot(a: &VecField4, b: &VecField4) -> f64 {
    let d = a.dims();
    let n = d.nx * d.ny;
    par_plane_sum(d, |pl| {
        let (ar, br) = (
            rows4(a, pl * n..(pl + 1) * n),
            rows4(b, pl * n..(pl + 1) * n),
        );
        let mut s = 0.0;
        for j in 0..n {
            s += (ar[0][j] * br[0][j]
                + ar[1][j] * br[1][j]
                + ar[2][j] * br[2][j]
                + ar[3][j] * br[3][j]) as f64;
        }
        [s]
    })[0]
}

/// `z = M⁻¹ r` (block Jacobi); returns `[r·z, r·r]`.
pub fn precondition(g: &VecField4, p: OpParams, r: &VecField4, z: &mut VecField4) -> [f64; 2] {
    let d = r.dims();
    let nx = d.nx;
    let dx = x_degrees(nx);
    par_rows(
        d,
        [z],
        move || vec![0.0f32; 2 * nx],
        |row, [o], tmp| {
            let nb = RowNeighbours::new(d, row);
            let (gr, rr) = (
                cut(rows4(g, row.range(nx)), nx),
                cut(rows4(r, row.range(nx)), nx),
            );
            let [o0, o1, o2, o3] = o;
            let o = [&mut o0[..nx], &mut o1[..nx], &mut o2[..nx], &mut o3[..nx]];
            let (t_rz, t_rr) = tmp.split_at_mut(nx);
            precondition_row(
                &gr,
                p,
                nb.count as f32,
                &dx[..nx],
                &rr,
                o,
                &mut t_rz[..nx],
                &mut t_rr[..nx],
            );
            [sum_f64(t_rz), sum_f64(t_rr)]
        },
    )
}

/// `z = M⁻¹ r` on one row, with each cell's `r·z` and `r·r` in `t_rz`, `t_rr`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn precondition_row(
    g: &[&[f32]; 4],
    p: OpParams,
    base: f32,
    dx: &[f32],
    r: &[&[f32]; 4],
    z: [&mut [f32]; 4],
    t_rz: &mut [f32],
    t_rr: &mut [f32],
) {
    let [z0, z1, z2, z3] = z;
    for j in 0..dx.len() {
        let a = p.beta_t + p.beta * (base + dx[j]);
        let (zi, rz, r2) = block_inverse_at(
            [g[0][j], g[1][j], g[2][j], g[3][j]],
            a,
            [r[0][j], r[1][j], r[2][j], r[3][j]],
        );
        z0[j] = zi[0];
        z1[j] = zi[1];
        z2[j] = zi[2];
        z3[j] = zi[3];
        t_rz[j] = rz;
        t_rr[j] = r2;
    }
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
    par_rows(
        d,
        [x, r, z],
        move || vec![0.0f32; 2 * nx],
        |row, [xo, ro, zo], tmp| {
            let nb = RowNeighbours::new(d, row);
            let (gr, dr, qr) = (
                cut(rows4(g, row.range(nx)), nx),
                cut(rows4(dir, row.range(nx)), nx),
                cut(rows4(q, row.range(nx)), nx),
            );
            for c in 0..4 {
                let (xc, rc, dc, qc) = (&mut xo[c][..nx], &mut ro[c][..nx], dr[c], qr[c]);
                for j in 0..nx {
                    xc[j] += alpha * dc[j];
                    rc[j] -= alpha * qc[j];
                }
            }
            let [r0, r1, r2, r3] = ro;
            let rr = [&r0[..nx], &r1[..nx], &r2[..nx], &r3[..nx]];
            let [z0, z1, z2, z3] = zo;
            let zz = [&mut z0[..nx], &mut z1[..nx], &mut z2[..nx], &mut z3[..nx]];
            let (t_rz, t_rr) = tmp.split_at_mut(nx);
            precondition_row(
                &gr,
                p,
                nb.count as f32,
                &dx[..nx],
                &rr,
                zz,
                &mut t_rz[..nx],
                &mut t_rr[..nx],
            );
            [sum_f64(t_rz), sum_f64(t_rr)]
        },
    )
}

/// `p = z + β p` (the CG direction update).
pub fn xpay(z: &VecField4, beta: f32, p: &mut VecField4) {
    use rayon::prelude::*;
    for c in 0..4 {
        p.comp_mut(c)
            .par_chunks_mut(1 << 14)
            .zip(z.comp(c).par_chunks(1 << 14))
            .for_each(|(p, z)| p.iter_mut().zip(z).for_each(|(p, z)| *p = z + beta * *p));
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
    let nx = x.dims().nx;
    op_rows(g, x, r, |row, [o0, o1, o2, o3], tmp| {
        let br = cut(rows4(b, row.range.clone()), nx);
        for j in 0..row.dx.len() {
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
        sum_f64(tmp)
    })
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
    let nx = x.dims().nx;
    op_rows(g, x, out, |row, [o0, o1, o2, o3], _| {
        let (gr, xr, s) = (&row.g, &row.x, &row.s);
        let br = cut(rows4(b, row.range.clone()), nx);
        for j in 0..row.dx.len() {
            let (xn, _, _) = block_inverse_at(
                [gr[0][j], gr[1][j], gr[2][j], gr[3][j]],
                row.diag(p, j),
                std::array::from_fn(|c| br[c][j] + p.beta * s[c][j]),
            );
            o0[j] = (1.0 - omega) * xr[0][j] + omega * xn[0];
            o1[j] = (1.0 - omega) * xr[1][j] + omega * xn[1];
            o2[j] = (1.0 - omega) * xr[2][j] + omega * xn[2];
            o3[j] = (1.0 - omega) * xr[3][j] + omega * xn[3];
        }
        0.0
    });
}

/// The data right-hand side `b = g (ψs − ψt)` (the normal equation of `(r − g·u)²`).
pub fn data_rhs(g: &VecField4, psi_s: &Field4, psi_t: &Field4, b: &mut VecField4) {
    let d = g.dims();
    let nx = d.nx;
    par_rows(
        d,
        [b],
        || (),
        |row, [o], _| {
            let gr = rows4(g, row.range(nx));
            let (s, t) = (&psi_s.data()[row.range(nx)], &psi_t.data()[row.range(nx)]);
            for c in 0..4 {
                for j in 0..nx {
                    o[c][j] = gr[c][j] * (s[j] - t[j]);
                }
            }
            []
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Dims;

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
            gi * gi.dot(xi) + p.beta_t * xi + p.beta * (deg * xi - sum)
        }

        pub fn diag(d: Dims, p: OpParams, i: usize) -> f32 {
            p.beta_t + p.beta * degree(d, d.coords(i))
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
            let xn = block_inverse(g.at(i), diag(d, p, i), b.at(i) + p.beta * sum);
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
        let p = OpParams {
            beta_t: 0.03,
            beta: 0.7,
        };
        // Odd sizes and axes of one cell: every border case of the row traversal.
        for d in [
            Dims::new(5, 4, 3, 2),
            Dims::new(1, 3, 2, 4),
            Dims::new(7, 1, 1, 3),
            Dims::new(2, 2, 2, 1),
            Dims::new(1, 1, 1, 1),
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
                let z = block_inverse(g.at(i), reference::diag(d, p, i), b.at(i));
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
                let zi = block_inverse(g.at(i), reference::diag(d, p, i), ri);
                close(z.at(i), zi, "cg z", i);
                wz += ri.dot(zi) as f64;
            }
            assert!((rz - wz).abs() <= 1e-5 * (1.0 + wz.abs()), "cg r·z");
        }
    }

    #[test]
    fn block_inverse_inverts() {
        let g = Vec4::new(0.3, -1.2, 0.7, 0.1);
        let a = 1.7;
        let y = Vec4::new(1.0, 2.0, -3.0, 0.5);
        let z = block_inverse(g, a, y);
        let back = g * g.dot(z) + a * z;
        assert!((back - y).abs().max_element() < 1e-5);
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
        };
        let (mut ax, mut ay) = (VecField4::zeros(d), VecField4::zeros(d));
        let xax = apply(&g, p, &x, &mut ax);
        apply(&g, p, &y, &mut ay);
        assert!(xax > 0.0);
        assert!((dot(&ax, &y) - dot(&x, &ay)).abs() < 1e-5);
    }
}
