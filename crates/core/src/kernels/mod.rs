//! The CPU reference kernels (rayon), one file per kernel family. Each is the twin of a
//! `shaders/*.wgsl` file of the same name, and each docstring states its formula.
//!
//! Parallelism: every kernel splits its output into (t, z) planes of `nx·ny` cells and
//! hands planes to rayon; no kernel allocates per cell. Reductions sum each plane in f64
//! sequentially and then the plane sums in plane order, so results do not depend on the
//! number of threads.

pub mod band;
pub mod blend;
pub mod compose;
pub mod diff;
pub mod grad;
pub mod metric;
pub mod project;
pub mod resample;
pub mod ustep;
pub mod vstep;
pub mod warp;

use rayon::prelude::*;

use crate::field::{Dims, VecField4};

/// Runs `f(t, z, plane)` for every (t, z) plane of a scalar output, in parallel.
pub(crate) fn par_planes(dims: Dims, out: &mut [f32], f: impl Fn(usize, usize, &mut [f32]) + Sync) {
    let n = dims.nx * dims.ny;
    out.par_chunks_mut(n)
        .enumerate()
        .for_each(|(tz, plane)| f(tz / dims.nz, tz % dims.nz, plane));
}

/// Runs `f(t, z, base, [x, y, z, t planes])` for every (t, z) plane of a vector output,
/// in parallel; `base` is the linear index of the plane's first cell.
pub(crate) fn par_planes4(
    dims: Dims,
    out: &mut VecField4,
    f: impl Fn(usize, usize, usize, [&mut [f32]; 4]) + Sync,
) {
    let n = dims.nx * dims.ny;
    let [a, b, c, d] = out.comps_mut();
    a.par_chunks_mut(n)
        .zip(b.par_chunks_mut(n))
        .zip(c.par_chunks_mut(n))
        .zip(d.par_chunks_mut(n))
        .enumerate()
        .for_each(|(tz, (((a, b), c), d))| f(tz / dims.nz, tz % dims.nz, tz * n, [a, b, c, d]));
}

/// Sums `f(plane index)` over all (t, z) planes in plane order (deterministic).
pub(crate) fn par_plane_sum<const K: usize>(
    dims: Dims,
    f: impl Fn(usize) -> [f64; K] + Sync + Send,
) -> [f64; K] {
    let parts: Vec<[f64; K]> = (0..dims.nt * dims.nz).into_par_iter().map(f).collect();
    let mut acc = [0.0; K];
    for p in parts {
        for k in 0..K {
            acc[k] += p[k];
        }
    }
    acc
}

/// Interpolation weights along one axis: the two taps `(i0, i1)` and the weight of `i1`,
/// for coordinate `pos` clamped to `[0, n − 1]`.
#[inline(always)]
pub(crate) fn taps(pos: f32, n: usize) -> (usize, usize, f32) {
    if n <= 1 {
        return (0, 0, 0.0);
    }
    let p = pos.clamp(0.0, (n - 1) as f32);
    let i0 = (p.floor() as usize).min(n - 2);
    (i0, i0 + 1, p - i0 as f32)
}

/// Quadrilinear (16-tap) sample of a scalar plane set at `pos = (x, y, z, t)`, coordinates
/// clamped to the grid: the `W` of SPEC §2.
#[inline]
pub fn sample(data: &[f32], dims: Dims, pos: [f32; 4]) -> f32 {
    let (x0, x1, fx) = taps(pos[0], dims.nx);
    let (y0, y1, fy) = taps(pos[1], dims.ny);
    let (z0, z1, fz) = taps(pos[2], dims.nz);
    let (t0, t1, ft) = taps(pos[3], dims.nt);
    let s = dims.strides();
    let mut acc = 0.0f32;
    for (t, wt) in [(t0, 1.0 - ft), (t1, ft)] {
        for (z, wz) in [(z0, 1.0 - fz), (z1, fz)] {
            let w_tz = wt * wz;
            for (y, wy) in [(y0, 1.0 - fy), (y1, fy)] {
                let row = t * s[3] + z * s[2] + y * s[1];
                let w = w_tz * wy;
                acc += w * ((1.0 - fx) * data[row + x0] + fx * data[row + x1]);
            }
        }
    }
    acc
}

/// Quadrilinear sample of all four components of a vector field at `pos` (the taps are
/// computed once): the same sums, in the same order, as four [`sample`] calls.
#[inline]
pub fn sample_vec(u: &VecField4, pos: [f32; 4]) -> glam::Vec4 {
    let dims = u.dims();
    let (x0, x1, fx) = taps(pos[0], dims.nx);
    let (y0, y1, fy) = taps(pos[1], dims.ny);
    let (z0, z1, fz) = taps(pos[2], dims.nz);
    let (t0, t1, ft) = taps(pos[3], dims.nt);
    let s = dims.strides();
    let c = u.comps();
    let mut acc = [0.0f32; 4];
    for (t, wt) in [(t0, 1.0 - ft), (t1, ft)] {
        for (z, wz) in [(z0, 1.0 - fz), (z1, fz)] {
            let w_tz = wt * wz;
            for (y, wy) in [(y0, 1.0 - fy), (y1, fy)] {
                let row = t * s[3] + z * s[2] + y * s[1];
                let w = w_tz * wy;
                for k in 0..4 {
                    acc[k] += w * ((1.0 - fx) * c[k][row + x0] + fx * c[k][row + x1]);
                }
            }
        }
    }
    glam::Vec4::from_array(acc)
}
