//! Pyramid resampling: restriction (2⁴ average) and prolongation (quadrilinear).
//! Twin of `shaders/resample.wgsl`.
//!
//! Coarse cell `c` covers fine cells `2c` and `2c + 1` on every axis of more than one
//! cell (odd sizes round up: the last coarse cell then has one child). An axis of one
//! cell stays one cell. Cell centres map as `x_coarse = (x_fine + 0.5) / 2 − 0.5`.

use super::{par_planes, par_planes4_init, sample, taps};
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

/// The coarse coordinate of fine cell `f`'s centre on an axis of `n` fine cells (0 on an
/// axis of one cell, which does not halve).
fn coarse_pos(f: usize, n: usize) -> f32 {
    if n > 1 {
        (f as f32 + 0.5) * 0.5 - 0.5
    } else {
        0.0
    }
}

/// `fine(f) = 2 · u_coarse((f + 0.5)/2 − 0.5)` per component, quadrilinear: a deformation
/// in coarse cells becomes one in fine cells (×1 on an axis of one cell).
pub fn prolong(coarse: &VecField4, fine: &mut VecField4) {
    let (cd, fd) = (coarse.dims(), fine.dims());
    assert!(is_halving(fd, cd), "prolong: {cd} is not {fd} halved");
    let gain = fd.as_array().map(|n| if n > 1 { 2.0f32 } else { 1.0 });
    // Separable: each fine (t, z) plane first blends its four coarse (t, z) planes into
    // one coarse-sized plane, then each fine row blends two rows of that, then the x taps.
    // About 4 operations a fine cell and component instead of the 8-row stencil's 16 taps
    // (it runs in every multigrid cycle; at 64⁴ 670–700 ms → 40 ms, measured
    // 2026-12-18). The same quadrilinear weights as `sample_vec`, summed in another order.
    let axis = |n: usize, m: usize| -> Vec<(usize, usize, f32)> {
        (0..n).map(|f| taps(coarse_pos(f, n), m)).collect()
    };
    let (tx, ty, tz, tt) = (
        axis(fd.nx, cd.nx),
        axis(fd.ny, cd.ny),
        axis(fd.nz, cd.nz),
        axis(fd.nt, cd.nt),
    );
    let cc = coarse.comps();
    let cn = cd.nx * cd.ny;
    let cs = cd.strides();
    par_planes4_init(
        fd,
        fine,
        || vec![0.0f32; cn + cd.nx],
        |t, z, _base, outs, scratch| {
            let (plane, row) = scratch.split_at_mut(cn);
            let (t0, t1, ft) = tt[t];
            let (z0, z1, fz) = tz[z];
            let w = [
                (1.0 - ft) * (1.0 - fz),
                (1.0 - ft) * fz,
                ft * (1.0 - fz),
                ft * fz,
            ];
            let at = |tc: usize, zc: usize| tc * cs[3] + zc * cs[2];
            let starts = [at(t0, z0), at(t0, z1), at(t1, z0), at(t1, z1)];
            for (c, o) in outs.into_iter().enumerate() {
                let src: &[f32] = &cc[c][..];
                let [p0, p1, p2, p3] = starts.map(|s0| &src[s0..s0 + cn]);
                for (j, v) in plane.iter_mut().enumerate() {
                    *v = w[0] * p0[j] + w[1] * p1[j] + w[2] * p2[j] + w[3] * p3[j];
                }
                for (y, &(y0, y1, fy)) in ty.iter().enumerate() {
                    let (r0, r1) = (
                        &plane[y0 * cd.nx..(y0 + 1) * cd.nx],
                        &plane[y1 * cd.nx..(y1 + 1) * cd.nx],
                    );
                    for (v, (a, b)) in row.iter_mut().zip(r0.iter().zip(r1)) {
                        *v = (1.0 - fy) * a + fy * b;
                    }
                    let out = &mut o[y * fd.nx..(y + 1) * fd.nx];
                    for (v, &(x0, x1, fx)) in out.iter_mut().zip(&tx) {
                        *v = gain[c] * ((1.0 - fx) * row[x0] + fx * row[x1]);
                    }
                }
            }
        },
    );
}

/// Prolongation of a scalar field (no gain): used to compare levels and in tests.
pub fn prolong_scalar(coarse: &Field4, fine: &mut Field4) {
    let (cd, fd) = (coarse.dims(), fine.dims());
    assert!(is_halving(fd, cd));
    par_planes(fd, fine.data_mut(), |t, z, plane| {
        for y in 0..fd.ny {
            for x in 0..fd.nx {
                let pos = [
                    coarse_pos(x, fd.nx),
                    coarse_pos(y, fd.ny),
                    coarse_pos(z, fd.nz),
                    coarse_pos(t, fd.nt),
                ];
                plane[y * fd.nx + x] = sample(coarse.data(), cd, pos);
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::sample_vec;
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
    fn prolongation_is_the_doubled_quadrilinear_sample() {
        // Odd sizes, one-cell axes, and rows of one cell: the separable passes against
        // `sample_vec` at each fine cell's coarse position.
        for fd in [
            Dims::new(9, 6, 4, 5),
            Dims::new(8, 8, 8, 8),
            Dims::new(5, 1, 3, 2),
            Dims::new(1, 7, 1, 3),
            Dims::new(4, 4, 1, 1),
        ] {
            let cd = fd.halved();
            let u = VecField4::from_fn(cd, |[x, y, z, t]| {
                let f = |a: usize, b: f32| ((a as f32 * b).sin() * 3.0).round() * 0.25;
                Vec4::new(
                    f(x + 2 * y, 0.7),
                    f(y + 3 * z, 1.3),
                    f(z + t, 0.9),
                    f(x + t, 2.1),
                )
            });
            let mut f = VecField4::zeros(fd);
            prolong(&u, &mut f);
            let gain = fd.as_array().map(|n| if n > 1 { 2.0f32 } else { 1.0 });
            for i in 0..fd.len() {
                let [x, y, z, t] = fd.coords(i);
                let pos = [
                    coarse_pos(x, fd.nx),
                    coarse_pos(y, fd.ny),
                    coarse_pos(z, fd.nz),
                    coarse_pos(t, fd.nt),
                ];
                let want = sample_vec(&u, pos) * Vec4::from_array(gain);
                let got = f.at(i);
                assert!(
                    (got - want).abs().max_element() <= 1e-5 * (1.0 + want.abs().max_element()),
                    "{fd} cell {i}: {got} vs {want}"
                );
            }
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
