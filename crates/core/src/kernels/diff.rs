//! Forward differences `D_a`, their adjoint `D_aᵀ` and the graph Laplacian
//! `L = Σ_a D_aᵀ D_a` with Neumann borders (docs/method.md §3), cell by cell: the formulas the
//! u-step's and v-step's row kernels ([`super::ustep`], [`super::vstep`]) are tested
//! against. No kernel of its own: `ustep.wgsl` and `vstep.wgsl` inline them per cell.
//!
//! - `(D_a u)_p = u_{p+e_a} − u_p`, and 0 in the last cell along `a`.
//! - `(D_aᵀ w)_p = [p_a > 0]·w_{p−e_a} − [p_a < n_a − 1]·w_p`.
//! - `(L u)_p = Σ_{n ∈ N(p)} (u_p − u_n) = deg_p·u_p − Σ_n u_n`, N(p) the (≤ 8) grid
//!   neighbours of p.

use glam::Vec4;

use super::par_planes;
use crate::field::{Dims, Field4, VecField4};

/// Number of grid neighbours of cell `c` (≤ 8 in 4D).
#[inline(always)]
pub fn degree(d: Dims, c: [usize; 4]) -> f32 {
    let n = d.as_array();
    let mut k = 0;
    for a in 0..4 {
        k += (c[a] > 0) as u32 + (c[a] + 1 < n[a]) as u32;
    }
    k as f32
}

/// `(Σ_n u_n, deg_p)` over the grid neighbours of cell `i` at coordinates `c`.
#[inline(always)]
pub fn neighbour_sum(u: &VecField4, d: Dims, i: usize, c: [usize; 4]) -> (Vec4, f32) {
    let n = d.as_array();
    let s = d.strides();
    let mut sum = Vec4::ZERO;
    let mut deg = 0.0;
    for a in 0..4 {
        if c[a] > 0 {
            sum += u.at(i - s[a]);
            deg += 1.0;
        }
        if c[a] + 1 < n[a] {
            sum += u.at(i + s[a]);
            deg += 1.0;
        }
    }
    (sum, deg)
}

/// The 4×4 Jacobian `J_p = (D_x u, D_y u, D_z u, D_t u)` at cell `i` (coordinates `c`).
#[inline(always)]
pub fn jacobian(u: &VecField4, d: Dims, i: usize, c: [usize; 4]) -> [Vec4; 4] {
    let n = d.as_array();
    let s = d.strides();
    let here = u.at(i);
    std::array::from_fn(|a| {
        if c[a] + 1 < n[a] {
            u.at(i + s[a]) - here
        } else {
            Vec4::ZERO
        }
    })
}

/// `out = D_a f` for a scalar field.
pub fn forward_diff(f: &Field4, axis: usize, out: &mut Field4) {
    let d = f.dims();
    let (n, s) = (d.as_array()[axis], d.strides()[axis]);
    let src = f.data();
    par_planes(d, out.data_mut(), |t, z, plane| {
        for y in 0..d.ny {
            for x in 0..d.nx {
                let c = [x, y, z, t];
                let i = d.idx(x, y, z, t);
                plane[y * d.nx + x] = if c[axis] + 1 < n {
                    src[i + s] - src[i]
                } else {
                    0.0
                };
            }
        }
    });
}

/// `out = D_aᵀ w` for a scalar field.
pub fn forward_diff_adjoint(w: &Field4, axis: usize, out: &mut Field4) {
    let d = w.dims();
    let (n, s) = (d.as_array()[axis], d.strides()[axis]);
    let src = w.data();
    par_planes(d, out.data_mut(), |t, z, plane| {
        for y in 0..d.ny {
            for x in 0..d.nx {
                let c = [x, y, z, t];
                let i = d.idx(x, y, z, t);
                let mut v = 0.0;
                if c[axis] > 0 {
                    v += src[i - s];
                }
                if c[axis] + 1 < n {
                    v -= src[i];
                }
                plane[y * d.nx + x] = v;
            }
        }
    });
}

/// `out = L u`, per component.
pub fn laplacian(u: &VecField4, out: &mut VecField4) {
    let d = u.dims();
    super::par_planes4(d, out, |t, z, base, o| {
        for y in 0..d.ny {
            for x in 0..d.nx {
                let j = y * d.nx + x;
                let (sum, deg) = neighbour_sum(u, d, base + j, [x, y, z, t]);
                let v = (deg * u.at(base + j) - sum).to_array();
                for c in 0..4 {
                    o[c][j] = v[c];
                }
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rand_field(d: Dims, seed: u64) -> Field4 {
        let mut s = seed;
        Field4::from_fn(d, |_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        })
    }

    #[test]
    fn adjoint_identity_on_random_fields() {
        let d = Dims::new(5, 4, 3, 6);
        let (u, w) = (rand_field(d, 1), rand_field(d, 2));
        let (mut du, mut dtw) = (Field4::zeros(d), Field4::zeros(d));
        for a in 0..4 {
            forward_diff(&u, a, &mut du);
            forward_diff_adjoint(&w, a, &mut dtw);
            let lhs: f64 = du
                .data()
                .iter()
                .zip(w.data())
                .map(|(a, b)| (*a as f64) * (*b as f64))
                .sum();
            let rhs: f64 = u
                .data()
                .iter()
                .zip(dtw.data())
                .map(|(a, b)| (*a as f64) * (*b as f64))
                .sum();
            assert!((lhs - rhs).abs() < 1e-5, "axis {a}: {lhs} vs {rhs}");
        }
    }

    #[test]
    fn laplacian_is_dtd_and_kills_constants() {
        let d = Dims::new(4, 3, 5, 2);
        let f = rand_field(d, 7);
        let mut u = VecField4::zeros(d);
        u.comp_mut(2).copy_from_slice(f.data());
        u.comp_mut(0).fill(1.0);
        let mut lu = VecField4::zeros(d);
        laplacian(&u, &mut lu);
        assert!(lu.comp(0).iter().all(|v| v.abs() < 1e-6));
        let (mut da, mut dtda, mut acc) = (Field4::zeros(d), Field4::zeros(d), Field4::zeros(d));
        for a in 0..4 {
            forward_diff(&f, a, &mut da);
            forward_diff_adjoint(&da, a, &mut dtda);
            for (o, v) in acc.data_mut().iter_mut().zip(dtda.data()) {
                *o += v;
            }
        }
        for (a, b) in acc.data().iter().zip(lu.comp(2)) {
            assert!((a - b).abs() < 1e-5);
        }
    }
}
