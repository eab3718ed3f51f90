//! Row-at-a-time traversal for the stencil kernels of the u-step and the v-step.
//!
//! A kernel that visits one cell at a time pays, per cell, for coordinates (divisions),
//! eight bounds tests, and four gathers from the four component planes; measured at 32⁴
//! that made the operator compute-bound at ~1.5 GB/s. Walking an x-row instead makes the
//! border tests per row (only the row's two ends differ along x) and turns every pass
//! into straight loops over equal-length slices, which the compiler vectorises. Each
//! kernel keeps its per-cell formula, and the same summation order as the per-cell
//! formula of its docstring, so results do not depend on the traversal.

use rayon::prelude::*;

use crate::field::{Dims, VecField4};

/// One x-row of the grid.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Row {
    /// Linear index of the row's first cell (x = 0).
    pub i0: usize,
    /// The row's (y, z, t).
    pub y: usize,
    pub z: usize,
    pub t: usize,
}

impl Row {
    /// The row's cells as a range of linear indices.
    #[inline(always)]
    pub fn range(&self, nx: usize) -> std::ops::Range<usize> {
        self.i0..self.i0 + nx
    }
}

/// The neighbour rows of a row along y, z and t that exist, in axis order (y−, y+, z−,
/// z+, t−, t+): the linear index of each one's first cell. Their count is the row's
/// degree without the x neighbours.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RowNeighbours {
    pub start: [usize; 6],
    pub count: usize,
    /// Which of the six exist, in the same order (`lower[a]`, `upper[a]` for a = y, z, t).
    pub lower: [bool; 3],
    pub upper: [bool; 3],
}

impl RowNeighbours {
    pub fn new(d: Dims, r: Row) -> Self {
        let s = d.strides();
        let (c, n) = ([r.y, r.z, r.t], [d.ny, d.nz, d.nt]);
        let mut out = RowNeighbours {
            start: [0; 6],
            count: 0,
            lower: [false; 3],
            upper: [false; 3],
        };
        for a in 0..3 {
            if c[a] > 0 {
                out.start[out.count] = r.i0 - s[a + 1];
                out.count += 1;
                out.lower[a] = true;
            }
            if c[a] + 1 < n[a] {
                out.start[out.count] = r.i0 + s[a + 1];
                out.count += 1;
                out.upper[a] = true;
            }
        }
        out
    }

    /// The existing neighbour rows of component data `u`.
    #[inline(always)]
    pub fn rows<'a>(&self, u: &'a [f32], nx: usize) -> impl Iterator<Item = &'a [f32]> + 'a {
        let start = self.start;
        (0..self.count).map(move |k| &u[start[k]..start[k] + nx])
    }
}

/// The x part of every cell's degree: 2 inside the row, 1 at its ends, 0 on a row of one
/// cell.
pub(crate) fn x_degrees(nx: usize) -> Vec<f32> {
    (0..nx)
        .map(|x| ((x > 0) as u32 + (x + 1 < nx) as u32) as f32)
        .collect()
}

/// `sum[x] = Σ_n u_n` over the grid neighbours of every cell of row `r`, added in axis
/// order (x−, x+, y−, y+, z−, z+, t−, t+) as [`super::diff::neighbour_sum`] does.
#[inline]
pub(crate) fn neighbour_sum_row(u: &[f32], nx: usize, r: Row, nb: &RowNeighbours, sum: &mut [f32]) {
    let row = &u[r.range(nx)];
    let sum = &mut sum[..nx];
    sum[0] = 0.0;
    if nx > 1 {
        sum[1..].copy_from_slice(&row[..nx - 1]);
        for (s, v) in sum[..nx - 1].iter_mut().zip(&row[1..]) {
            *s += v;
        }
    }
    for other in nb.rows(u, nx) {
        for (s, v) in sum.iter_mut().zip(other) {
            *s += v;
        }
    }
}

/// `Σ v` in f64, in a fixed order (four interleaved partial sums, then pairwise).
///
/// The kernels write each cell's contribution to a row of scratch and sum it here,
/// instead of accumulating inside their main loop: a floating-point reduction in a loop
/// keeps the compiler from vectorising the whole loop (it may not reorder the sum).
#[inline]
pub(crate) fn sum_f64(v: &[f32]) -> f64 {
    let mut acc = [0.0f64; 4];
    let chunks = v.chunks_exact(4);
    let rest = chunks.remainder();
    for c in chunks {
        for k in 0..4 {
            acc[k] += c[k] as f64;
        }
    }
    for (k, x) in rest.iter().enumerate() {
        acc[k] += *x as f64;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// The four components of `v` on the cells `range`.
#[inline(always)]
pub(crate) fn rows4(v: &VecField4, range: std::ops::Range<usize>) -> [&[f32]; 4] {
    std::array::from_fn(|c| &v.comp(c)[range.clone()])
}

/// Runs `f(row, outputs, scratch)` on every x-row, in parallel over (t, z) planes, and
/// returns the sums of its `K` results, summed per plane in row order and then over the
/// planes in plane order (so they do not depend on the number of threads). `outputs`
/// holds the row of each of the `M` output fields, four components each; `scratch` is
/// made by `init` once per rayon job, never per row or cell.
pub(crate) fn par_rows<const M: usize, const K: usize, S>(
    d: Dims,
    outs: [&mut VecField4; M],
    init: impl Fn() -> S + Sync + Send,
    f: impl Fn(Row, [[&mut [f32]; 4]; M], &mut S) -> [f64; K] + Sync + Send,
) -> [f64; K] {
    let n = d.nx * d.ny;
    if n == 0 || d.is_empty() {
        return [0.0; K];
    }
    for o in &outs {
        assert_eq!(o.dims(), d, "kernel output dims");
    }
    // One entry per (t, z) plane: the plane of every component of every output.
    let mut chunks = outs.map(|o| o.comps_mut().each_mut().map(|c| c.chunks_mut(n)));
    let planes: Vec<[[&mut [f32]; 4]; M]> = (0..d.nt * d.nz)
        .map(|_| {
            chunks
                .each_mut()
                .map(|o| o.each_mut().map(|c| c.next().expect("plane count")))
        })
        .collect();
    let parts: Vec<[f64; K]> = planes
        .into_par_iter()
        .enumerate()
        .map_init(init, |scratch, (tz, mut plane)| {
            let (t, z) = (tz / d.nz, tz % d.nz);
            let mut acc = [0.0f64; K];
            for y in 0..d.ny {
                let j0 = y * d.nx;
                let row = Row {
                    i0: tz * n + j0,
                    y,
                    z,
                    t,
                };
                let outs = plane
                    .each_mut()
                    .map(|o| o.each_mut().map(|c| &mut c[j0..j0 + d.nx]));
                let v = f(row, outs, scratch);
                for k in 0..K {
                    acc[k] += v[k];
                }
            }
            acc
        })
        .collect();
    let mut acc = [0.0; K];
    for p in parts {
        for k in 0..K {
            acc[k] += p[k];
        }
    }
    acc
}
