//! The CPU reference kernels (rayon), one file per kernel family, each the twin of the
//! `shaders/*.wgsl` file of the same name; each docstring states its formula. The
//! exceptions: this file is the twin of `common.wgsl` ([`Stencil`], `taps`) and of
//! `reduce.wgsl` (reductions sum plane by plane, below); `cg.wgsl`'s twin is the host
//! loop [`crate::solve::pcg::cg_iterations_on_host`]; `diff` holds the per-cell formulas
//! the row kernels are tested against, `gather` and `rows` the row-at-a-time traversals.
//! `l0flow_gpu::registry` pairs every WGSL entry point with its twin, and its tests check
//! the pairs.
//!
//! Parallelism: every kernel splits its output into (t, z) planes of `nx·ny` cells and
//! hands planes to rayon; no kernel allocates per cell. Reductions sum each plane in f64
//! sequentially and then the plane sums in plane order, so results do not depend on the
//! number of threads.

pub mod band;
pub mod blend;
pub mod compose;
pub mod diff;
pub mod dot;
pub(crate) mod gather;
pub mod grad;
pub mod half_cg;
pub mod metric;
pub mod project;
pub mod resample;
pub mod rhs;
mod rows;
pub mod splat;
pub mod ustep;
pub mod vecops;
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
    par_planes4_init(
        dims,
        out,
        || (),
        |t, z, base, planes, _| f(t, z, base, planes),
    );
}

/// [`par_planes`] with scratch made by `init` once per rayon job (never per plane).
pub(crate) fn par_planes_init<S>(
    dims: Dims,
    out: &mut [f32],
    init: impl Fn() -> S + Sync + Send,
    f: impl Fn(usize, usize, &mut [f32], &mut S) + Sync + Send,
) {
    let n = dims.nx * dims.ny;
    out.par_chunks_mut(n)
        .enumerate()
        .for_each_init(init, |s, (tz, plane)| {
            f(tz / dims.nz, tz % dims.nz, plane, s)
        });
}

/// [`par_planes4`] with scratch made by `init` once per rayon job (never per plane).
pub(crate) fn par_planes4_init<S>(
    dims: Dims,
    out: &mut VecField4,
    init: impl Fn() -> S + Sync + Send,
    f: impl Fn(usize, usize, usize, [&mut [f32]; 4], &mut S) + Sync + Send,
) {
    let n = dims.nx * dims.ny;
    let [a, b, c, d] = out.comps_mut();
    a.par_chunks_mut(n)
        .zip(b.par_chunks_mut(n))
        .zip(c.par_chunks_mut(n))
        .zip(d.par_chunks_mut(n))
        .enumerate()
        .for_each_init(init, |s, (tz, (((a, b), c), d))| {
            f(tz / dims.nz, tz % dims.nz, tz * n, [a, b, c, d], s)
        });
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
    // p ≥ 0 here (NaN casts to 0 either way), so truncation is floor, without the libm
    // call `floor` is on x86-64 targets lacking SSE4.1; through i32 because x86-64 has a
    // single instruction for f32 → i32 but none for f32 → u64. Axes are far shorter
    // than 2³¹ cells (a grid is capped well below that), so the i32 cannot overflow.
    let i0 = (p as i32 as usize).min(n - 2);
    (i0, i0 + 1, p - i0 as f32)
}

/// A quadrilinear sample position as 8 rows of two x-taps, in summation order t, then z,
/// then y: `value = Σ_k w[k]·((1 − fx)·f[row[k] + x0] + fx·f[row[k] + x1])`. The twin of
/// `stencil()` in `shaders/common.wgsl`.
///
/// Invariant (why the fields are private): every tap index is below `len`, the cell
/// count of the grid it was made for, so one length check covers all 16 loads.
#[derive(Clone, Copy, Debug)]
pub struct Stencil {
    /// Linear index of x = 0 in each of the 8 (t, z, y) tap rows.
    row: [usize; 8],
    /// Weight of each row: the product of its t, z and y weights.
    w: [f32; 8],
    /// The lower x tap.
    x0: usize,
    /// The upper x tap.
    x1: usize,
    /// Weight of `x1` (`x0` gets `1 − fx`).
    fx: f32,
    /// One more than the largest tap index (`usize::MAX` if that overflows): every
    /// `row[k] + x0/x1` is below it.
    len: usize,
}

impl Stencil {
    /// The stencil at `pos = (x, y, z, t)` on `dims`, coordinates clamped to the grid.
    #[inline(always)]
    pub fn new(dims: Dims, pos: [f32; 4]) -> Self {
        Self::in_frames(dims, pos, 0, dims.nt)
    }

    /// The stencil at `pos`, `t` in the time of an animation of `nt` frames, on a block of
    /// it (`dims`) that holds frames `first..`: the t taps and weights are the whole
    /// animation's (clamped to its ends), then indexed in the block. A tap outside the
    /// block reads the block's nearest frame, which the callers' windows rule out.
    #[inline(always)]
    pub fn in_frames(dims: Dims, pos: [f32; 4], first: usize, nt: usize) -> Self {
        let (t0, t1, ft) = taps(pos[3], nt);
        let last = dims.nt.saturating_sub(1);
        let (t0, t1) = (
            t0.saturating_sub(first).min(last),
            t1.saturating_sub(first).min(last),
        );
        Self::from_taps(
            dims,
            taps(pos[0], dims.nx),
            taps(pos[1], dims.ny),
            taps(pos[2], dims.nz),
            (t0, t1, ft),
        )
    }

    /// The stencil of the axes' taps `(i0, i1, weight of i1)` as [`taps`] gives them
    /// (t's in the frames of `dims`): a caller sampling a regular grid of positions works
    /// each axis's taps out once, not once a cell. The same stencil as
    /// [`Stencil::in_frames`] at the position those taps come from, bit for bit.
    #[inline(always)]
    pub(crate) fn from_taps(
        dims: Dims,
        (x0, x1, fx): (usize, usize, f32),
        (y0, y1, fy): (usize, usize, f32),
        (z0, z1, fz): (usize, usize, f32),
        (t0, t1, ft): (usize, usize, f32),
    ) -> Self {
        let s = dims.strides();
        let (mut row, mut w) = ([0usize; 8], [0.0f32; 8]);
        let mut k = 0;
        for (t, wt) in [(t0, 1.0 - ft), (t1, ft)] {
            for (z, wz) in [(z0, 1.0 - fz), (z1, fz)] {
                let w_tz = wt * wz;
                for (y, wy) in [(y0, 1.0 - fy), (y1, fy)] {
                    row[k] = t * s[3] + z * s[2] + y * s[1];
                    w[k] = w_tz * wy;
                    k += 1;
                }
            }
        }
        // The bound is computed from the taps themselves (not from `dims.len()`, which is
        // 0 for an empty grid and can wrap for absurd sizes), with checked arithmetic.
        let top = row.iter().copied().max().unwrap_or(0);
        let len = top
            .checked_add(x0.max(x1))
            .and_then(|m| m.checked_add(1))
            .unwrap_or(usize::MAX);
        Stencil {
            row,
            w,
            x0,
            x1,
            fx,
            len,
        }
    }

    /// The interpolated value of one field on the stencil's grid.
    ///
    /// # Panics
    /// When `data` holds fewer cells than that grid.
    #[inline(always)]
    pub fn apply(&self, data: &[f32]) -> f32 {
        assert!(
            data.len() >= self.len,
            "stencil: field smaller than its grid"
        );
        // SAFETY: data.len() ≥ self.len, and every tap is below self.len: `new`, the only
        // constructor (no struct literal outside it; child modules only read the
        // fields), sets len to one more than max(row) + max(x0, x1), so
        // row[k] + x0 and row[k] + x1 < len.
        unsafe { self.apply_unchecked(data) }
    }

    /// [`apply`](Self::apply) on the four components of a vector field.
    #[inline(always)]
    pub fn apply4(&self, c: [&[f32]; 4]) -> [f32; 4] {
        assert!(
            c.iter().all(|d| d.len() >= self.len),
            "stencil: field smaller than its grid"
        );
        let mut acc = [0.0f32; 4];
        for k in 0..8 {
            let (i0, i1) = (self.row[k] + self.x0, self.row[k] + self.x1);
            for (a, d) in acc.iter_mut().zip(&c) {
                // SAFETY: i0, i1 < self.len ≤ d.len() (the type's invariant, as in
                // `apply`, and the assertion above).
                let (v0, v1) = unsafe { (*d.get_unchecked(i0), *d.get_unchecked(i1)) };
                *a += self.w[k] * ((1.0 - self.fx) * v0 + self.fx * v1);
            }
        }
        acc
    }

    /// # Safety
    /// `data.len()` must be at least `self.len`.
    #[inline(always)]
    unsafe fn apply_unchecked(&self, data: &[f32]) -> f32 {
        let mut acc = 0.0f32;
        for k in 0..8 {
            let r = self.row[k];
            // SAFETY: r + x0, r + x1 < self.len ≤ data.len() (the type's invariant and
            // the caller's promise).
            let (a, b) = unsafe {
                (
                    *data.get_unchecked(r + self.x0),
                    *data.get_unchecked(r + self.x1),
                )
            };
            acc += self.w[k] * ((1.0 - self.fx) * a + self.fx * b);
        }
        acc
    }
}

/// Quadrilinear (16-tap) sample of a scalar plane set at `pos = (x, y, z, t)`, coordinates
/// clamped to the grid: the `W` of docs/method.md §2.
#[inline(always)]
pub fn sample(data: &[f32], dims: Dims, pos: [f32; 4]) -> f32 {
    Stencil::new(dims, pos).apply(data)
}

/// Quadrilinear sample of all four components of a vector field at `pos`, with one
/// stencil for all four.
#[inline(always)]
pub fn sample_vec(u: &VecField4, pos: [f32; 4]) -> glam::Vec4 {
    let st = Stencil::new(u.dims(), pos);
    let c = u.comps();
    glam::Vec4::from_array(st.apply4([&c[0], &c[1], &c[2], &c[3]]))
}
