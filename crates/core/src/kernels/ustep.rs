//! The u-step: the matrix-free operator `A u = (g gᵀ + β_T I) u + β L u` (SPEC §4.3), its
//! block-Jacobi (Sherman–Morrison) preconditioner, a damped Jacobi sweep, the data
//! right-hand side, and the fused vector operations of preconditioned CG. Twin of
//! `shaders/ustep.wgsl`.
//!
//! The same operator serves both methods: L2 uses `β = β_S`, the L0 u-step `β = β_A`.

use glam::Vec4;

use super::diff::neighbour_sum;
use super::{par_plane_sum, par_planes4};
use crate::field::{Dims, Field4, VecField4};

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

#[inline(always)]
fn coords(d: Dims, t: usize, z: usize, j: usize) -> [usize; 4] {
    [j % d.nx, j / d.nx, z, t]
}

fn dot4(a: Vec4, b: Vec4) -> f64 {
    a.dot(b) as f64
}

/// `(A x)_i = g (g·x_i) + β_T x_i + β (deg_i x_i − Σ_n x_n)` at cell `i` of plane (t, z).
#[inline(always)]
fn op_at(g: &VecField4, p: OpParams, x: &VecField4, d: Dims, i: usize, c: [usize; 4]) -> Vec4 {
    let (sum, deg) = neighbour_sum(x, d, i, c);
    let (gi, xi) = (g.at(i), x.at(i));
    gi * gi.dot(xi) + p.beta_t * xi + p.beta * (deg * xi - sum)
}

/// `out = A x`; returns `x·out` (the fused dot product CG needs).
pub fn apply(g: &VecField4, p: OpParams, x: &VecField4, out: &mut VecField4) -> f64 {
    let d = x.dims();
    let n = d.nx * d.ny;
    par_planes4(d, out, |t, z, base, o| {
        for j in 0..n {
            let i = base + j;
            let v = op_at(g, p, x, d, i, coords(d, t, z, j)).to_array();
            for c in 0..4 {
                o[c][j] = v[c];
            }
        }
    });
    dot(x, out)
}

/// `Σ_p a_p·b_p` over all four components, in f64, plane order.
pub fn dot(a: &VecField4, b: &VecField4) -> f64 {
    let d = a.dims();
    let n = d.nx * d.ny;
    par_plane_sum(d, |pl| {
        let mut s = 0.0;
        for i in pl * n..(pl + 1) * n {
            s += dot4(a.at(i), b.at(i));
        }
        [s]
    })[0]
}

/// `z = M⁻¹ r` (block Jacobi); returns `[r·z, r·r]`.
pub fn precondition(g: &VecField4, p: OpParams, r: &VecField4, z: &mut VecField4) -> [f64; 2] {
    let d = r.dims();
    let n = d.nx * d.ny;
    par_planes4(d, z, |t, zz, base, o| {
        for j in 0..n {
            let i = base + j;
            let a = p.beta_t + p.beta * super::diff::degree(d, coords(d, t, zz, j));
            let v = block_inverse(g.at(i), a, r.at(i)).to_array();
            for c in 0..4 {
                o[c][j] = v[c];
            }
        }
    });
    [dot(r, z), dot(r, r)]
}

/// One fused CG step after `q = A p`: `x += α p`, `r −= α q`, `z = M⁻¹ r`;
/// returns `[r·z, r·r]` of the new residual.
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
    let d = x.dims();
    let n = d.nx * d.ny;
    for c in 0..4 {
        axpy_slice(alpha, dir.comp(c), x.comp_mut(c));
        axpy_slice(-alpha, q.comp(c), r.comp_mut(c));
    }
    let r: &VecField4 = r;
    let parts = std::sync::Mutex::new(vec![[0.0f64; 2]; d.nt * d.nz]);
    par_planes4(d, z, |t, zz, base, o| {
        let mut acc = [0.0f64; 2];
        for j in 0..n {
            let i = base + j;
            let a = p.beta_t + p.beta * super::diff::degree(d, coords(d, t, zz, j));
            let ri = r.at(i);
            let zi = block_inverse(g.at(i), a, ri);
            acc[0] += dot4(ri, zi);
            acc[1] += dot4(ri, ri);
            let v = zi.to_array();
            for c in 0..4 {
                o[c][j] = v[c];
            }
        }
        parts.lock().unwrap()[t * d.nz + zz] = acc;
    });
    parts
        .into_inner()
        .unwrap()
        .iter()
        .fold([0.0; 2], |s, a| [s[0] + a[0], s[1] + a[1]])
}

fn axpy_slice(alpha: f32, x: &[f32], y: &mut [f32]) {
    use rayon::prelude::*;
    y.par_chunks_mut(1 << 14)
        .zip(x.par_chunks(1 << 14))
        .for_each(|(y, x)| y.iter_mut().zip(x).for_each(|(y, x)| *y += alpha * x));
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
    let n = d.nx * d.ny;
    par_planes4(d, r, |t, z, base, o| {
        for j in 0..n {
            let i = base + j;
            let v = (b.at(i) - op_at(g, p, x, d, i, coords(d, t, z, j))).to_array();
            for c in 0..4 {
                o[c][j] = v[c];
            }
        }
    });
    dot(r, r)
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
    let n = d.nx * d.ny;
    par_planes4(d, out, |t, z, base, o| {
        for j in 0..n {
            let i = base + j;
            let (sum, deg) = neighbour_sum(x, d, i, coords(d, t, z, j));
            let a = p.beta_t + p.beta * deg;
            let xn = block_inverse(g.at(i), a, b.at(i) + p.beta * sum);
            let v = ((1.0 - omega) * x.at(i) + omega * xn).to_array();
            for c in 0..4 {
                o[c][j] = v[c];
            }
        }
    });
}

/// The data right-hand side `b = g (ψs − ψt)` (the normal equation of `(r − g·u)²`).
pub fn data_rhs(g: &VecField4, psi_s: &Field4, psi_t: &Field4, b: &mut VecField4) {
    let d = g.dims();
    let n = d.nx * d.ny;
    par_planes4(d, b, |_t, _z, base, o| {
        for j in 0..n {
            let i = base + j;
            let r = psi_s.data()[i] - psi_t.data()[i];
            let v = (g.at(i) * r).to_array();
            for c in 0..4 {
                o[c][j] = v[c];
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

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
