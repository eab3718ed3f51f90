//! The u-step: the matrix-free operator `A u = (g gᵀ + β_T I) u + β L u` (SPEC §4.3), its
//! block-Jacobi (Sherman–Morrison) preconditioner, a damped Jacobi sweep, the data
//! right-hand side, and the fused vector operations of preconditioned CG. Twin of
//! `shaders/ustep.wgsl`.
//!
//! The same operator serves both methods: L2 uses `β = β_S`, the L0 u-step `β = β_A`.

use glam::Vec4;

use super::par_plane_sum;
use super::rows::{neighbour_sum_row, par_rows, rows4, x_degrees, Row, RowNeighbours};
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

/// Scratch of the operator kernels: the neighbour sums of the four components of a row.
fn sums_scratch(nx: usize) -> impl Fn() -> Vec<f32> + Sync + Send {
    move || vec![0.0; 4 * nx]
}

/// The neighbour sums of the four components of `x` on row `r`, into `sums` (4 rows).
#[inline(always)]
fn row_sums(x: &VecField4, nx: usize, r: Row, nb: &RowNeighbours, sums: &mut [f32]) {
    for (c, s) in sums.chunks_exact_mut(nx).enumerate() {
        neighbour_sum_row(x.comp(c), nx, r, nb, s);
    }
}

/// `(A x)` on the cells of row `r`, component by component, into `out`:
/// `g (g·x) + β_T x + β (deg x − Σ_n x_n)`. `sums` holds the row's neighbour sums.
#[inline(always)]
fn op_row(
    g: [&[f32]; 4],
    p: OpParams,
    x: [&[f32]; 4],
    deg: impl Fn(usize) -> f32,
    sums: &[f32],
    j: usize,
) -> [f32; 4] {
    let nx = g[0].len();
    let gx = g[0][j] * x[0][j] + g[1][j] * x[1][j] + g[2][j] * x[2][j] + g[3][j] * x[3][j];
    let dg = deg(j);
    std::array::from_fn(|c| {
        g[c][j] * gx + p.beta_t * x[c][j] + p.beta * (dg * x[c][j] - sums[c * nx + j])
    })
}

/// `out = A x`; returns `x·out` (the fused dot product CG needs).
pub fn apply(g: &VecField4, p: OpParams, x: &VecField4, out: &mut VecField4) -> f64 {
    let d = x.dims();
    let nx = d.nx;
    let dx = x_degrees(nx);
    par_rows(d, [out], sums_scratch(nx), |r, [o], sums| {
        let nb = RowNeighbours::new(d, r);
        row_sums(x, nx, r, &nb, sums);
        let (gr, xr) = (rows4(g, r.range(nx)), rows4(x, r.range(nx)));
        let base = nb.count as f32;
        let mut acc = 0.0f64;
        for j in 0..nx {
            let v = op_row(gr, p, xr, |j| base + dx[j], sums, j);
            let mut xa = 0.0f32;
            for c in 0..4 {
                o[c][j] = v[c];
                xa += xr[c][j] * v[c];
            }
            acc += xa as f64;
        }
        [acc]
    })[0]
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
        || (),
        |row, [o], _| {
            let nb = RowNeighbours::new(d, row);
            let (gr, rr) = (rows4(g, row.range(nx)), rows4(r, row.range(nx)));
            let mut acc = [0.0f64; 2];
            for j in 0..nx {
                let a = p.beta_t + p.beta * (nb.count as f32 + dx[j]);
                let (zi, rz, r2) = block_inverse_at(
                    std::array::from_fn(|c| gr[c][j]),
                    a,
                    std::array::from_fn(|c| rr[c][j]),
                );
                for c in 0..4 {
                    o[c][j] = zi[c];
                }
                acc[0] += rz as f64;
                acc[1] += r2 as f64;
            }
            acc
        },
    )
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
        || (),
        |row, [xo, ro, zo], _| {
            let nb = RowNeighbours::new(d, row);
            let (gr, dr, qr) = (
                rows4(g, row.range(nx)),
                rows4(dir, row.range(nx)),
                rows4(q, row.range(nx)),
            );
            for c in 0..4 {
                for j in 0..nx {
                    xo[c][j] += alpha * dr[c][j];
                    ro[c][j] -= alpha * qr[c][j];
                }
            }
            let mut acc = [0.0f64; 2];
            for j in 0..nx {
                let a = p.beta_t + p.beta * (nb.count as f32 + dx[j]);
                let (zi, rz, r2) = block_inverse_at(
                    std::array::from_fn(|c| gr[c][j]),
                    a,
                    std::array::from_fn(|c| ro[c][j]),
                );
                for c in 0..4 {
                    zo[c][j] = zi[c];
                }
                acc[0] += rz as f64;
                acc[1] += r2 as f64;
            }
            acc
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
    let d = x.dims();
    let nx = d.nx;
    let dx = x_degrees(nx);
    par_rows(d, [r], sums_scratch(nx), |row, [o], sums| {
        let nb = RowNeighbours::new(d, row);
        row_sums(x, nx, row, &nb, sums);
        let (gr, xr, br) = (
            rows4(g, row.range(nx)),
            rows4(x, row.range(nx)),
            rows4(b, row.range(nx)),
        );
        let base = nb.count as f32;
        let mut acc = 0.0f64;
        for j in 0..nx {
            let v = op_row(gr, p, xr, |j| base + dx[j], sums, j);
            let mut rr = 0.0f32;
            for c in 0..4 {
                let rc = br[c][j] - v[c];
                o[c][j] = rc;
                rr += rc * rc;
            }
            acc += rr as f64;
        }
        [acc]
    })[0]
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
    let d = x.dims();
    let nx = d.nx;
    let dx = x_degrees(nx);
    par_rows(d, [out], sums_scratch(nx), |row, [o], sums| {
        let nb = RowNeighbours::new(d, row);
        row_sums(x, nx, row, &nb, sums);
        let (gr, xr, br) = (
            rows4(g, row.range(nx)),
            rows4(x, row.range(nx)),
            rows4(b, row.range(nx)),
        );
        for j in 0..nx {
            let a = p.beta_t + p.beta * (nb.count as f32 + dx[j]);
            let (xn, _, _) = block_inverse_at(
                std::array::from_fn(|c| gr[c][j]),
                a,
                std::array::from_fn(|c| br[c][j] + p.beta * sums[c * nx + j]),
            );
            for c in 0..4 {
                o[c][j] = (1.0 - omega) * xr[c][j] + omega * xn[c];
            }
        }
        []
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
