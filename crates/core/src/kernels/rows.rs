//! Row-at-a-time traversal for the stencil kernels of the u-step and the v-step.
//!
//! A kernel that visits one cell at a time pays, per cell, for coordinates (divisions),
//! eight bounds tests, and four gathers from the four component planes; measured at 32⁴
//! that made the operator compute-bound at ~1.5 GB/s. Walking an x-row instead makes the
//! border tests per row (only the row's two ends differ along x) and turns every pass
//! into straight loops over equal-length slices, which the compiler vectorises. Each
//! kernel keeps its per-cell formula, and the same summation order as the per-cell
//! formula of its docstring, so results do not depend on the traversal.
//!
//! The u-step's operator, preconditioner and CG update walk [`Run`]s of several rows
//! (up to [`RUN_CELLS`] cells) instead: on 32- and 64-cell rows the set-up of each short
//! loop was much of their time. The x borders inside a run are per-cell selects, the y
//! borders loop bounds, and the reductions still sum row by row, so a run gives the same
//! bits as its rows (tests below).

use multiversion::multiversion;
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
/// degree without the x neighbours. (The per-row reference of the run kernels.)
#[cfg(test)]
#[derive(Clone, Copy, Debug)]
pub(crate) struct RowNeighbours {
    pub start: [usize; 6],
    pub count: usize,
    /// Which of the six exist, in the same order (`lower[a]`, `upper[a]` for a = y, z, t).
    pub lower: [bool; 3],
    pub upper: [bool; 3],
}

#[cfg(test)]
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
#[cfg(test)]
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
    par_runs(d, 1, outs, init, |run, outs, scratch, acc| {
        let row = Row {
            i0: run.i0,
            y: run.y0,
            z: run.z,
            t: run.t,
        };
        let v = f(row, outs, scratch);
        for k in 0..K {
            acc[k] += v[k];
        }
    })
}

/// A run of whole x-rows `y0..y1` of one (t, z) plane, cells `i0..i0 + (y1 − y0)·nx`:
/// the unit the u-step's stencil kernels walk. Longer than one row because on a 32- or
/// 64-cell row the set-up of each short loop was a large part of the operator's time;
/// short enough ([`RUN_CELLS`]) that a run's scratch stays in the first-level cache.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Run {
    pub i0: usize,
    pub y0: usize,
    pub y1: usize,
    pub z: usize,
    pub t: usize,
}

/// Cells of a run, at most (a run is at least one row).
pub(crate) const RUN_CELLS: usize = 1024;

/// Rows per run on grid `d`: as many as [`RUN_CELLS`] holds, at least one.
pub(crate) fn rows_per_run(d: Dims) -> usize {
    (RUN_CELLS / d.nx.max(1)).clamp(1, d.ny.max(1))
}

impl Run {
    /// Number of rows.
    #[inline(always)]
    pub fn rows(&self) -> usize {
        self.y1 - self.y0
    }

    /// The run's cells as a range of linear indices.
    #[inline(always)]
    pub fn range(&self, nx: usize) -> std::ops::Range<usize> {
        self.i0..self.i0 + self.rows() * nx
    }
}

/// `sum[j] = Σ_n u_n` over the grid neighbours of every cell of run `r`, added in axis
/// order (x−, x+, y−, y+, z−, z+, t−, t+) — the per-row [`neighbour_sum_row`] summed
/// the same way, so the same bits. The x neighbours are added row by row (a row's ends
/// have one), the others in one long pass over the whole run. Compiled also for the
/// wider vector units (multiversion picks one at run time): additions only, the same
/// bits in every version.
///
/// Most runs lie inside the grid along z and t, and most of their rows inside along y:
/// those rows take [`neighbour_sum_inside`], one pass of eight loads and one store a cell,
/// where the passes below load and store the sum once for each neighbour (measured, the
/// neighbour sums were 17 % of a 64⁴ registration, most of it those loads and stores).
#[multiversion(targets("x86_64+avx2+avx", "x86_64+sse4.1"))]
pub(crate) fn neighbour_sum_run(u: &[f32], d: Dims, r: Run, sum: &mut [f32]) {
    let nx = d.nx;
    if r.rows() == 0 || nx == 0 {
        return;
    }
    let inside_zt = r.z > 0 && r.z + 1 < d.nz && r.t > 0 && r.t + 1 < d.nt;
    // The run's rows with both y neighbours: ya..yb.
    let (ya, yb) = (r.y0.max(1), r.y1.min(d.ny.saturating_sub(1)));
    if !(inside_zt && nx >= 2 && ya < yb) {
        return neighbour_sum_passes(u, d, r, sum);
    }
    let (a, b) = ((ya - r.y0) * nx, (yb - r.y0) * nx);
    neighbour_sum_inside(u, d, r.i0 + a, &mut sum[a..b]);
    // The rows at the grid's y borders (at most the run's first and last).
    let sub = |y0: usize, y1: usize| Run {
        i0: r.i0 + (y0 - r.y0) * nx,
        y0,
        y1,
        ..r
    };
    if r.y0 < ya {
        neighbour_sum_passes(u, d, sub(r.y0, ya), &mut sum[..a]);
    }
    if yb < r.y1 {
        neighbour_sum_passes(u, d, sub(yb, r.y1), &mut sum[b..]);
    }
}

/// [`neighbour_sum_run`] on the whole rows of cells `i0..i0 + sum.len()`, every one of
/// which has both neighbours along y, z and t (rows of at least two cells): one pass adds
/// the eight neighbours in axis order, then each row's two ends, which lack one x
/// neighbour, are summed again without it — the passes' operations, so the same bits.
#[inline(always)]
fn neighbour_sum_inside(u: &[f32], d: Dims, i0: usize, sum: &mut [f32]) {
    let n = sum.len();
    let [_, sy, sz, st] = d.strides();
    let at = |off: isize| {
        let start = (i0 as isize + off) as usize;
        &u[start..start + n]
    };
    let (xm, xp, ym, yp) = (at(-1), at(1), at(-(sy as isize)), at(sy as isize));
    let (zm, zp, tm, tp) = (
        at(-(sz as isize)),
        at(sz as isize),
        at(-(st as isize)),
        at(st as isize),
    );
    for j in 0..n {
        sum[j] = xm[j] + xp[j] + ym[j] + yp[j] + zm[j] + zp[j] + tm[j] + tp[j];
    }
    let nx = d.nx;
    for row in (0..n).step_by(nx) {
        // x = 0 has no x− neighbour: the passes start it from 0 and add x+; x = nx − 1
        // has no x+ neighbour: the passes start it from x−.
        let last = row + nx - 1;
        for (j, x) in [(row, 0.0 + xp[row]), (last, xm[last])] {
            sum[j] = x + ym[j] + yp[j] + zm[j] + zp[j] + tm[j] + tp[j];
        }
    }
}

/// [`neighbour_sum_run`] as passes over the run, one neighbour at a time: any run.
#[inline(always)]
fn neighbour_sum_passes(u: &[f32], d: Dims, r: Run, sum: &mut [f32]) {
    let nx = d.nx;
    let len = r.rows() * nx;
    if len == 0 {
        return;
    }
    let i0 = r.i0;
    let run = &u[i0..i0 + len];
    let sum = &mut sum[..len];
    for (s, row) in sum.chunks_exact_mut(nx).zip(run.chunks_exact(nx)) {
        s[0] = 0.0;
        s[1..].copy_from_slice(&row[..nx - 1]);
        for (s, v) in s[..nx - 1].iter_mut().zip(&row[1..]) {
            *s += v;
        }
    }
    // y−: every row but the grid's first; y+: every row but the grid's last.
    let first = if r.y0 == 0 { nx } else { 0 };
    if first < len {
        let below = &u[i0 + first - nx..i0 + len - nx];
        for (s, v) in sum[first..].iter_mut().zip(below) {
            *s += v;
        }
    }
    let last = if r.y1 == d.ny { len - nx } else { len };
    let above = &u[i0 + nx..i0 + nx + last];
    for (s, v) in sum[..last].iter_mut().zip(above) {
        *s += v;
    }
    // z and t: the whole run shifted by a stride, where that plane exists.
    let st = d.strides();
    for (c, n, stride) in [(r.z, d.nz, st[2]), (r.t, d.nt, st[3])] {
        if c > 0 {
            for (s, v) in sum.iter_mut().zip(&u[i0 - stride..i0 - stride + len]) {
                *s += v;
            }
        }
        if c + 1 < n {
            for (s, v) in sum.iter_mut().zip(&u[i0 + stride..i0 + stride + len]) {
                *s += v;
            }
        }
    }
}

/// Every cell's degree (number of grid neighbours, ≤ 8) on run `r`, as the per-row
/// kernels make it: the row's count of y, z, t neighbour rows plus the cell's x part
/// (`dx`, from [`x_degrees`]).
#[inline]
pub(crate) fn run_degrees(d: Dims, r: Run, dx: &[f32], deg: &mut [f32]) {
    let nx = d.nx;
    let zt = (r.z > 0) as usize
        + (r.z + 1 < d.nz) as usize
        + (r.t > 0) as usize
        + (r.t + 1 < d.nt) as usize;
    for (k, y) in (r.y0..r.y1).enumerate() {
        let base = ((y > 0) as usize + (y + 1 < d.ny) as usize + zt) as f32;
        for (o, x) in deg[k * nx..(k + 1) * nx].iter_mut().zip(&dx[..nx]) {
            *o = base + x;
        }
    }
}

/// Adds `sum_f64` of each row's segment of `tmp` (a run's per-cell values) to `acc`, in
/// row order: the reduction the per-row kernels make.
#[inline]
pub(crate) fn add_row_sums(tmp: &[f32], nx: usize, rows: usize, acc: &mut f64) {
    for k in 0..rows {
        *acc += sum_f64(&tmp[k * nx..(k + 1) * nx]);
    }
}

/// Runs `f(run, outputs, scratch, sums)` on every run of `rows` x-rows (fewer at a plane's
/// end), in parallel over (t, z) planes, the runs of a plane in order. `f` adds its
/// reductions to `sums`, the plane's running totals (start 0, added row by row, as
/// [`par_rows`] does); the planes' totals are then summed in plane order, so the result
/// does not depend on the number of threads. `outputs` holds the run of each of the `M`
/// output fields, four components each; `scratch` is made by `init` once per rayon job.
pub(crate) fn par_runs<const M: usize, const K: usize, S>(
    d: Dims,
    rows: usize,
    outs: [&mut VecField4; M],
    init: impl Fn() -> S + Sync + Send,
    f: impl Fn(Run, [[&mut [f32]; 4]; M], &mut S, &mut [f64; K]) + Sync + Send,
) -> [f64; K] {
    let n = d.nx * d.ny;
    if n == 0 || d.is_empty() {
        return [0.0; K];
    }
    let rows = rows.max(1);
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
            let mut y0 = 0;
            while y0 < d.ny {
                let y1 = (y0 + rows).min(d.ny);
                let (j0, j1) = (y0 * d.nx, y1 * d.nx);
                let run = Run {
                    i0: tz * n + j0,
                    y0,
                    y1,
                    z,
                    t,
                };
                let outs = plane
                    .each_mut()
                    .map(|o| o.each_mut().map(|c| &mut c[j0..j1]));
                f(run, outs, scratch, &mut acc);
                y0 = y1;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A run's neighbour sums and degrees are its rows', bit for bit, on grids with
    /// one-cell axes, with interiors (the one-pass path) and with runs that end before a
    /// plane does. The values are not sums of a few binary digits, so a different
    /// summation order would change bits.
    #[test]
    fn runs_are_their_rows_bit_for_bit() {
        for d in [
            Dims::new(5, 7, 3, 4),
            Dims::new(1, 6, 2, 3),
            Dims::new(4, 1, 3, 2),
            Dims::new(3, 5, 1, 1),
            Dims::new(2, 4, 3, 3),
            Dims::new(6, 5, 4, 4),
        ] {
            let u: Vec<f32> = (0..d.len())
                .map(|i| (i as f32 * 0.61).sin() * 7.0 + 1.0 / (1.0 + i as f32))
                .collect();
            let dx = x_degrees(d.nx);
            for rows in [1, 2, 3, d.ny] {
                let (mut sum, mut deg) = (vec![0.0; rows * d.nx], vec![0.0; rows * d.nx]);
                let mut row_sum = vec![0.0; d.nx];
                for tz in 0..d.nt * d.nz {
                    let (t, z) = (tz / d.nz, tz % d.nz);
                    let mut y0 = 0;
                    while y0 < d.ny {
                        let y1 = (y0 + rows).min(d.ny);
                        let run = Run {
                            i0: d.idx(0, y0, z, t),
                            y0,
                            y1,
                            z,
                            t,
                        };
                        neighbour_sum_run(&u, d, run, &mut sum);
                        run_degrees(d, run, &dx, &mut deg);
                        for (k, y) in (y0..y1).enumerate() {
                            let row = Row {
                                i0: d.idx(0, y, z, t),
                                y,
                                z,
                                t,
                            };
                            let nb = RowNeighbours::new(d, row);
                            neighbour_sum_row(&u, d.nx, row, &nb, &mut row_sum);
                            for x in 0..d.nx {
                                let j = k * d.nx + x;
                                assert_eq!(sum[j].to_bits(), row_sum[x].to_bits(), "{d} {y} {x}");
                                let want = nb.count as f32 + dx[x];
                                assert_eq!(deg[j].to_bits(), want.to_bits());
                            }
                        }
                        y0 = y1;
                    }
                }
            }
        }
    }
}
