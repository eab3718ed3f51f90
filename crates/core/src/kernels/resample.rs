//! Pyramid resampling: restriction (2⁴ average) and prolongation (quadrilinear).
//! Twin of `shaders/resample.wgsl`.
//!
//! Coarse cell `c` covers fine cells `2c` and `2c + 1` on every axis of more than one
//! cell (odd sizes round up: the last coarse cell then has one child). An axis of one
//! cell stays one cell. Cell centres map as `x_coarse = (x_fine + 0.5) / 2 − 0.5`.

use super::{par_planes, par_planes4, sample, taps, Stencil};
use crate::field::{Dims, Field4, VecField4};

/// True when `coarse` is the pyramid level below `fine` (every axis halved, rounded up).
pub fn is_halving(fine: Dims, coarse: Dims) -> bool {
    fine.halved() == coarse
}

/// `coarse(c) = scale · mean{ fine(f) : f a child of c }`. A level set in cells uses
/// `scale = 0.5` (the coarse cells are twice as large).
pub fn restrict(fine: &Field4, scale: f32, coarse: &mut Field4) {
    let (fd, cd) = (fine.dims(), coarse.dims());
    restrict_slice(fine.data(), fd, scale, coarse.data_mut(), cd);
}

/// [`restrict`] of each component of a vector field (the multigrid transfer of a
/// residual; `scale = 1` averages).
pub fn restrict_vector(fine: &VecField4, scale: f32, coarse: &mut VecField4) {
    let (fd, cd) = (fine.dims(), coarse.dims());
    for c in 0..4 {
        restrict_slice(fine.comp(c), fd, scale, coarse.comp_mut(c), cd);
    }
}

fn restrict_slice(src: &[f32], fd: Dims, scale: f32, dst: &mut [f32], cd: Dims) {
    assert!(is_halving(fd, cd), "restrict: {cd} is not {fd} halved");
    assert!(
        src.len() == fd.len() && dst.len() == cd.len(),
        "restrict: field sizes"
    );
    let kids = |c: usize, n: usize| {
        if n > 1 {
            (2 * c, (2 * c + 1).min(n - 1))
        } else {
            (0, 0)
        }
    };
    par_planes(cd, dst, |t, z, plane| {
        let (t0, t1) = kids(t, fd.nt);
        let (z0, z1) = kids(z, fd.nz);
        for y in 0..cd.ny {
            let (y0, y1) = kids(y, fd.ny);
            for x in 0..cd.nx {
                let (x0, x1) = kids(x, fd.nx);
                let mut acc = 0.0f32;
                let mut count = 0u32;
                for ft in t0..=t1 {
                    for fz in z0..=z1 {
                        for fy in y0..=y1 {
                            for fx in x0..=x1 {
                                acc += src[fd.idx(fx, fy, fz, ft)];
                                count += 1;
                            }
                        }
                    }
                }
                plane[y * cd.nx + x] = scale * acc / count as f32;
            }
        }
    });
}

/// `fine(f) = 2 · u_coarse((f + 0.5)/2 − 0.5)` per component, quadrilinear: a deformation
/// in coarse cells becomes one in fine cells (×1 on an axis of one cell).
pub fn prolong(coarse: &VecField4, fine: &mut VecField4) {
    let (cd, fd) = (coarse.dims(), fine.dims());
    assert!(is_halving(fd, cd), "prolong: {cd} is not {fd} halved");
    let map = |f: usize, n: usize| {
        if n > 1 {
            (f as f32 + 0.5) * 0.5 - 0.5
        } else {
            0.0
        }
    };
    let gain = fd.as_array().map(|n| if n > 1 { 2.0f32 } else { 1.0 });
    // The same samples as `sample_vec` at each fine cell, with the (t, z, y) part of the
    // stencil made once per fine row and the x taps once per call: the stencil of a cell
    // was most of the cost (300 ms at 64⁴; this kernel runs in every multigrid cycle).
    let tx: Vec<(usize, usize, f32)> = (0..fd.nx).map(|x| taps(map(x, fd.nx), cd.nx)).collect();
    let cc = coarse.comps();
    par_planes4(fd, fine, |t, z, _base, mut outs| {
        for y in 0..fd.ny {
            let st = Stencil::new(cd, [0.0, map(y, fd.ny), map(z, fd.nz), map(t, fd.nt)]);
            for (x, &(x0, x1, fx)) in tx.iter().enumerate() {
                let mut acc = [0.0f32; 4];
                for k in 0..8 {
                    let (i0, i1) = (st.row[k] + x0, st.row[k] + x1);
                    for (a, d) in acc.iter_mut().zip(cc) {
                        *a += st.w[k] * ((1.0 - fx) * d[i0] + fx * d[i1]);
                    }
                }
                for (c, o) in outs.iter_mut().enumerate() {
                    o[y * fd.nx + x] = gain[c] * acc[c];
                }
            }
        }
    });
}

/// Prolongation of a scalar field (no gain): used to compare levels and in tests.
pub fn prolong_scalar(coarse: &Field4, fine: &mut Field4) {
    let (cd, fd) = (coarse.dims(), fine.dims());
    assert!(is_halving(fd, cd));
    let map = |f: usize, n: usize| {
        if n > 1 {
            (f as f32 + 0.5) * 0.5 - 0.5
        } else {
            0.0
        }
    };
    par_planes(fd, fine.data_mut(), |t, z, plane| {
        for y in 0..fd.ny {
            for x in 0..fd.nx {
                let pos = [map(x, fd.nx), map(y, fd.ny), map(z, fd.nz), map(t, fd.nt)];
                plane[y * fd.nx + x] = sample(coarse.data(), cd, pos);
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec4;

    #[test]
    fn restriction_of_constant_is_constant_any_size() {
        for d in [Dims::cube(8), Dims::new(7, 5, 3, 9), Dims::new(4, 4, 1, 1)] {
            let f = Field4::filled(d, 3.0);
            let mut c = Field4::zeros(d.halved());
            restrict(&f, 1.0, &mut c);
            assert!(c.data().iter().all(|&v| v == 3.0));
            restrict(&f, 0.5, &mut c);
            assert!(c.data().iter().all(|&v| v == 1.5));
        }
    }

    #[test]
    fn restriction_averages_children() {
        let d = Dims::new(4, 2, 2, 2);
        let f = Field4::from_fn(d, |[x, ..]| x as f32);
        let mut c = Field4::zeros(d.halved());
        restrict(&f, 1.0, &mut c);
        assert_eq!(c.data(), &[0.5, 2.5]);
    }

    #[test]
    fn prolongation_of_constant_doubles_it() {
        let fd = Dims::new(9, 6, 4, 5);
        let u = VecField4::from_fn(fd.halved(), |_| Vec4::new(1.0, -2.0, 0.5, 0.25));
        let mut f = VecField4::zeros(fd);
        prolong(&u, &mut f);
        for i in 0..fd.len() {
            assert_eq!(f.at(i), Vec4::new(2.0, -4.0, 1.0, 0.5));
        }
    }

    #[test]
    fn prolongation_of_linear_is_linear_inside() {
        // A coarse field linear in the coarse coordinate maps to the same physical field.
        let fd = Dims::new(8, 8, 2, 2);
        let cd = fd.halved();
        let c = Field4::from_fn(cd, |[x, ..]| x as f32);
        let mut f = Field4::zeros(fd);
        prolong_scalar(&c, &mut f);
        for x in 1..7 {
            let want = (x as f32 + 0.5) * 0.5 - 0.5;
            assert!((f.get(x, 3, 1, 1) - want).abs() < 1e-6);
        }
    }
}
