//! The L0 v-step (SPEC §4.2): hard threshold of the 4×4 Jacobian, and its contribution
//! `β_A Dᵀv` to the u-step right-hand side. Twin of `shaders/vstep.wgsl`.
//!
//! `v` (16 numbers per cell) is never stored: it equals `D u` where the cell is kept and 0
//! elsewhere, so a one-byte mask holds it and `Dᵀv` recomputes `D u` on the fly.

use rayon::prelude::*;

use super::diff::jacobian;
use super::par_planes4;
use crate::field::VecField4;

/// `mask_p = 1` when `Σ_{a,c} (D_a u_c)_p² > threshold` (v_p = J_p), else 0 (v_p = 0);
/// `threshold = β_S / β_A`. Returns the number of kept cells.
pub fn vstep_mask(u: &VecField4, threshold: f32, mask: &mut [u8]) -> usize {
    let d = u.dims();
    assert_eq!(mask.len(), d.len());
    let n = d.nx * d.ny;
    mask.par_chunks_mut(n)
        .enumerate()
        .map(|(tz, m)| {
            let (t, z) = (tz / d.nz, tz % d.nz);
            let mut kept = 0;
            for (j, mj) in m.iter_mut().enumerate() {
                let jac = jacobian(u, d, tz * n + j, [j % d.nx, j / d.nx, z, t]);
                let e: f32 = jac.iter().map(|v| v.dot(*v)).sum();
                *mj = (e > threshold) as u8;
                kept += *mj as usize;
            }
            kept
        })
        .sum()
}

/// `b += β_A Dᵀv` with `v_a(q) = mask_q · (D_a u)_q`:
/// `(Dᵀv)_p = Σ_a [p_a > 0]·v_a(p − e_a) − v_a(p)`.
pub fn add_dtv(u: &VecField4, mask: &[u8], beta_a: f32, b: &mut VecField4) {
    let d = u.dims();
    let n = d.nx * d.ny;
    let dims = d.as_array();
    let s = d.strides();
    par_planes4(d, b, |t, z, base, o| {
        for j in 0..n {
            let i = base + j;
            let c = [j % d.nx, j / d.nx, z, t];
            let here = u.at(i);
            let mut acc = glam::Vec4::ZERO;
            for a in 0..4 {
                if c[a] > 0 && mask[i - s[a]] != 0 {
                    acc += here - u.at(i - s[a]);
                }
                if c[a] + 1 < dims[a] && mask[i] != 0 {
                    acc -= u.at(i + s[a]) - here;
                }
            }
            let v = (beta_a * acc).to_array();
            for k in 0..4 {
                o[k][j] += v[k];
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{Dims, Field4};
    use crate::kernels::diff::{forward_diff, forward_diff_adjoint, laplacian};
    use glam::Vec4;

    #[test]
    fn all_kept_dtv_is_laplacian() {
        // With every cell kept, v = Du and Dᵀv = L u.
        let d = Dims::new(4, 3, 3, 3);
        let u = VecField4::from_fn(d, |[x, y, z, t]| {
            Vec4::new(
                (x * y) as f32,
                (z + t * t) as f32,
                (x * t) as f32 * 0.5,
                y as f32,
            )
        });
        let mask = vec![1u8; d.len()];
        let mut b = VecField4::zeros(d);
        add_dtv(&u, &mask, 2.0, &mut b);
        let mut lu = VecField4::zeros(d);
        laplacian(&u, &mut lu);
        for i in 0..d.len() {
            assert!((b.at(i) - 2.0 * lu.at(i)).abs().max_element() < 1e-4);
        }
    }

    #[test]
    fn masked_dtv_matches_explicit_adjoint() {
        let d = Dims::new(5, 4, 2, 3);
        let u = VecField4::from_fn(d, |[x, y, z, t]| {
            Vec4::new(
                ((x * 7 + y * 3) % 5) as f32,
                (z + t) as f32,
                (x ^ t) as f32,
                (y * y) as f32,
            )
        });
        let mut mask = vec![0u8; d.len()];
        let kept = vstep_mask(&u, 3.0, &mut mask);
        assert!(kept > 0 && kept < d.len());
        let mut b = VecField4::zeros(d);
        add_dtv(&u, &mask, 1.0, &mut b);
        // Explicit: v_a = mask ⊙ D_a u_c, then Σ_a D_aᵀ v_a.
        for c in 0..4 {
            let uc = Field4::from_vec(d, u.comp(c).to_vec()).unwrap();
            let mut want = vec![0.0f32; d.len()];
            let (mut da, mut dt) = (Field4::zeros(d), Field4::zeros(d));
            for a in 0..4 {
                forward_diff(&uc, a, &mut da);
                for (v, m) in da.data_mut().iter_mut().zip(&mask) {
                    *v *= *m as f32;
                }
                forward_diff_adjoint(&da, a, &mut dt);
                for (w, v) in want.iter_mut().zip(dt.data()) {
                    *w += v;
                }
            }
            for (w, g) in want.iter().zip(b.comp(c)) {
                assert!((w - g).abs() < 1e-4);
            }
        }
    }
}
