//! Quadrilinear sampling a whole x-row at a time, for the gather kernels (warp, compose).
//!
//! [`super::Stencil`] samples one cell: it clamps four coordinates, builds eight row
//! indices and eight weights, then loads sixteen taps. Done cell by cell that is a long
//! chain of scalar work per cell — measured, the warp through a composition ran at 27 ns a
//! cell at 64⁴ on 2 threads, a twentieth of the copy bandwidth. Here the same arithmetic
//! runs in passes over the cells of a row: one makes every cell's taps (a base index and
//! four fractions) in straight loops the compiler vectorises, then the taps are loaded and
//! summed in one more pass — of a scalar field, or of a vector field stored cell by cell
//! (`Gather::sample_cells` says why). The bound is checked once per row instead of once
//! per cell.
//!
//! Every value is computed by the same floating-point operations in the same order as
//! [`super::Stencil::new`] and [`super::Stencil::apply`] (unit tests compare bit for bit),
//! so switching a kernel to this traversal changes no result.

use glam::Vec4;

use crate::field::{Dims, VecField4};

/// One cell's taps along an axis of `n` cells: the lower tap and the weight of the upper
/// one, for `pos` clamped to `[0, n − 1]` — [`super::taps`], whose upper tap is always the
/// lower one plus one cell (or the same cell on an axis of one cell).
///
/// The same numbers as `taps`, in operations that vectorise: `taps` truncates through a
/// saturating `as i32`, which LLVM lowers to compares and branches per lane (measured,
/// half of the warp's time at 64⁴ went to this pass); here the clamped position is made
/// finite first and truncated without the saturation, in 32-bit integers.
#[inline(always)]
fn axis_tap(pos: f32, n: usize) -> (u32, f32) {
    if n <= 1 {
        return (0, 0.0);
    }
    let p = pos.clamp(0.0, (n - 1) as f32);
    // NaN passes the clamp and casts to 0 in `taps`: the same lower tap, and its weight
    // stays NaN below (`p − 0`).
    let q = if p.is_nan() { 0.0 } else { p };
    // SAFETY: 0 ≤ q ≤ (n − 1) as f32, and an axis of `Gather` has at most 2²⁴ cells
    // (checked in `Gather::new`), so n − 1 is exact in f32, q is finite and its
    // truncation fits an i32 — `to_int_unchecked`'s requirement.
    let i = unsafe { q.to_int_unchecked::<i32>() } as u32;
    // As in `taps`: p ≥ 0, so the truncation is a floor.
    let i0 = i.min((n - 2) as u32);
    (i0, p - i0 as f32)
}

/// The longest axis the gathers sample: 2²⁴ cells, every integer coordinate exact in f32.
pub(crate) const MAX_AXIS: usize = 1 << 24;

/// Whether the gathers can sample `dims`: fewer than 2³² cells (the taps are 32-bit
/// indices) and no axis longer than [`MAX_AXIS`].
pub(crate) fn samples(dims: Dims) -> bool {
    u32::try_from(dims.len()).is_ok() && dims.as_array().iter().all(|&n| n <= MAX_AXIS)
}

/// The taps of the cells of one row: every cell's lower tap as a linear index, and its
/// four fractions (the weights of the upper taps along x, y, z, t).
pub(crate) struct RowTaps {
    /// 32-bit (the grid's cell count fits, `Gather::new`): the pass that makes them
    /// vectorises in 32-bit lanes.
    base: Vec<u32>,
    frac: [Vec<f32>; 4],
}

impl RowTaps {
    /// Scratch for rows of `nx` cells.
    pub fn new(nx: usize) -> Self {
        RowTaps {
            base: vec![0; nx],
            frac: std::array::from_fn(|_| vec![0.0; nx]),
        }
    }
}

/// Row sampling on one grid.
///
/// Invariant: `max_offset` is the largest offset of a tap from its cell's lower tap
/// (`base`), and every `base` [`Gather::taps`] makes is a cell whose offsets stay inside
/// the grid (each lower tap is at most `n − 2` on an axis of `n > 1` cells, whose upper
/// tap is one stride on; 0 with no upper tap on an axis of one cell).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Gather {
    dims: Dims,
    /// The offset of the upper tap along each axis: the axis' stride, or 0 on an axis of
    /// one cell (where both taps are the same cell, as in `taps`).
    step: [usize; 4],
    /// The strides of y, z and t, 32-bit (see `RowTaps::base`).
    stride: [u32; 3],
    /// The offset of each of the eight (t, z, y) tap rows from the lower tap, in the
    /// summation order of `Stencil`: t, then z, then y.
    row_offset: [usize; 8],
    max_offset: usize,
}

impl Gather {
    /// Sampling on `dims`.
    ///
    /// # Panics
    /// If the grid has 2³² cells or more (a 4D field of 16 GiB a component: the tap
    /// indices are 32-bit), or an axis of more than [`MAX_AXIS`] cells.
    pub fn new(dims: Dims) -> Self {
        assert!(
            samples(dims),
            "gather: grid {dims} has 2³² cells or more, or an axis of more than 2²⁴"
        );
        let s = dims.strides();
        let n = dims.as_array();
        let step: [usize; 4] = std::array::from_fn(|a| if n[a] > 1 { s[a] } else { 0 });
        let row_offset = std::array::from_fn(|k| {
            (k >> 2 & 1) * step[3] + (k >> 1 & 1) * step[2] + (k & 1) * step[1]
        });
        Gather {
            dims,
            step,
            stride: [s[1], s[2], s[3]].map(|s| s as u32),
            row_offset,
            max_offset: step.iter().sum(),
        }
    }

    /// Fills `out` with the taps of the cells of the row (y, z, t) whose sample positions
    /// are `p − α·disp(p)`: `disp` holds the four components of the displacement of the
    /// row's cells (all of one length, at most the scratch's).
    #[inline(always)]
    pub fn taps(&self, [y, z, t]: [usize; 3], alpha: f32, disp: [&[f32]; 4], out: &mut RowTaps) {
        let nx = disp[0].len();
        let d = self.dims;
        let [sy, sz, st] = self.stride;
        let [dx, dy, dz, dt] = disp.map(|r| &r[..nx]);
        let base = &mut out.base[..nx];
        let [fx, fy, fz, ft] = out.frac.each_mut().map(|f| &mut f[..nx]);
        let (yf, zf, tf) = (y as f32, z as f32, t as f32);
        for j in 0..nx {
            // j < nx ≤ 2²⁴: through i32, the same value as `j as f32`, in a vector lane.
            let xf = j as i32 as f32;
            let (x0, wx) = axis_tap(xf - alpha * dx[j], d.nx);
            let (y0, wy) = axis_tap(yf - alpha * dy[j], d.ny);
            let (z0, wz) = axis_tap(zf - alpha * dz[j], d.nz);
            let (t0, wt) = axis_tap(tf - alpha * dt[j], d.nt);
            // Below the cell count (each tap ≤ its axis' last cell), so no wrap.
            base[j] = t0 * st + z0 * sz + y0 * sy + x0;
            fx[j] = wx;
            fy[j] = wy;
            fz[j] = wz;
            ft[j] = wt;
        }
    }

    /// Checks that the taps of the first `nx` cells stay inside a field of `len` cells
    /// (the invariant makes it true for a field of this grid; this is what lets the loads
    /// go unchecked).
    #[inline(always)]
    fn check(&self, taps: &RowTaps, nx: usize, len: usize) {
        let top = taps.base[..nx].iter().copied().max().unwrap_or(0) as usize;
        assert!(
            nx <= taps.base.len() && top.checked_add(self.max_offset).is_some_and(|m| m < len),
            "gather: field smaller than its grid"
        );
    }

    /// `out[j]` = the quadrilinear sample of `data` at cell j's taps, summed in one pass
    /// over the cells with each cell's eight tap-row weights made in registers: as eight
    /// passes (one per tap row, the weights in scratch) every tap row re-read and re-wrote
    /// the output and re-read the fractions, the weight and the base — twice the memory
    /// operations of the loads themselves (measured, the warp at 64⁴ in half the time).
    #[inline(always)]
    pub fn sample(&self, taps: &RowTaps, data: &[f32], out: &mut [f32]) {
        let nx = out.len();
        self.check(taps, nx, data.len());
        let base = &taps.base[..nx];
        let [fx, fy, fz, ft] = taps.frac.each_ref().map(|f| &f[..nx]);
        let (off, sx) = (self.row_offset, self.step[0]);
        for j in 0..nx {
            let (wx, wy, wz, wt) = (fx[j], fy[j], fz[j], ft[j]);
            let b = base[j] as usize;
            let mut acc = 0.0f32;
            for (k, off) in off.iter().enumerate() {
                let w = row_weight(k, wy, wz, wt);
                let i = b + off;
                // SAFETY: `check` proved base[j] + max_offset < data.len(), and
                // off + sx ≤ max_offset.
                let (a, c) = unsafe { (*data.get_unchecked(i), *data.get_unchecked(i + sx)) };
                acc += w * ((1.0 - wx) * a + wx * c);
            }
            out[j] = acc;
        }
    }

    /// [`sample`](Self::sample) of a vector field stored cell by cell (the four components
    /// of a cell side by side, [`interleave`]): `out[c][j]` is component c's sample.
    ///
    /// Why cell by cell: the four components of a tap are then one 16-byte load, and a tap
    /// row's two taps 32 consecutive bytes, where four separate fields cost four scalar
    /// loads a tap — sixty-four a cell, which bounded compose (measured at 64⁴, `l0flow
    /// bench`: 220–227 ms a call through the four fields, one tap-row pass after another;
    /// 142–165 ms so, the interleaved copy's 18 ms included). The arithmetic is `sample`'s,
    /// lane by lane, so each component gets the same bits.
    #[inline(always)]
    pub fn sample_cells(&self, taps: &RowTaps, data: &[Vec4], out: [&mut [f32]; 4]) {
        let nx = out[0].len();
        self.check(taps, nx, data.len());
        let base = &taps.base[..nx];
        let [fx, fy, fz, ft] = taps.frac.each_ref().map(|f| &f[..nx]);
        let [ox, oy, oz, ot] = out.map(|o| &mut o[..nx]);
        let (off, sx) = (self.row_offset, self.step[0]);
        for j in 0..nx {
            let (wx, wy, wz, wt) = (fx[j], fy[j], fz[j], ft[j]);
            let (w0, w1) = (Vec4::splat(1.0 - wx), Vec4::splat(wx));
            let b = base[j] as usize;
            // `Vec4` is one 128-bit register (glam's SIMD layout): a tap's four components
            // load and combine as one, where plain arrays were vectorised across cells
            // instead, a scalar load a component again.
            let mut acc = Vec4::ZERO;
            for (k, off) in off.iter().enumerate() {
                let w = Vec4::splat(row_weight(k, wy, wz, wt));
                let i = b + off;
                // SAFETY: as in `sample`.
                let (a, c) = unsafe { (*data.get_unchecked(i), *data.get_unchecked(i + sx)) };
                acc += w * (w0 * a + w1 * c);
            }
            (ox[j], oy[j], oz[j], ot[j]) = (acc.x, acc.y, acc.z, acc.w);
        }
    }
}

/// The weight `(w_t·w_z)·w_y` of tap row k (bits 2, 1, 0: the upper tap along t, z, y),
/// in `Stencil`'s order.
#[inline(always)]
fn row_weight(k: usize, wy: f32, wz: f32, wt: f32) -> f32 {
    let wt = if k >> 2 & 1 == 1 { wt } else { 1.0 - wt };
    let wz = if k >> 1 & 1 == 1 { wz } else { 1.0 - wz };
    let wy = if k & 1 == 1 { wy } else { 1.0 - wy };
    wt * wz * wy
}

/// Fills `out` with the cells of `v`, the four components of each side by side: the
/// layout [`Gather::sample_cells`] reads. `out` is resized to the field (kept allocations
/// make no page faults: the caller keeps it between calls).
pub(crate) fn interleave(v: &VecField4, out: &mut Vec<Vec4>) {
    use rayon::prelude::*;
    let n = v.dims().len();
    out.resize(n, Vec4::ZERO);
    let [x, y, z, t] = v.comps();
    // Chunks of (t, z) planes' size, for rayon: big enough to amortise a job.
    let chunk = (v.dims().nx * v.dims().ny).max(4096);
    out.par_chunks_mut(chunk).enumerate().for_each(|(c, o)| {
        let r = c * chunk..c * chunk + o.len();
        let (x, y, z, t) = (&x[r.clone()], &y[r.clone()], &z[r.clone()], &t[r]);
        for (j, o) in o.iter_mut().enumerate() {
            *o = Vec4::new(x[j], y[j], z[j], t[j]);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::Stencil;

    /// Row sampling equals the per-cell stencil bit for bit, on grids with one-cell axes,
    /// for positions inside, outside (clamped) and not a number.
    #[test]
    fn row_sampling_is_the_stencil_bit_for_bit() {
        for d in [
            Dims::new(7, 5, 4, 3),
            Dims::new(1, 6, 3, 4),
            Dims::new(5, 1, 1, 4),
            Dims::new(6, 4, 3, 1),
        ] {
            let data: Vec<f32> = (0..d.len())
                .map(|i| ((i as f32) * 0.37).sin() * 5.0 + (i % 7) as f32)
                .collect();
            let g = Gather::new(d);
            let mut taps = RowTaps::new(d.nx);
            let mut seed = 12345u32;
            let mut rnd = || {
                seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
                (seed >> 8) as f32 / (1u32 << 24) as f32 * 14.0 - 7.0
            };
            for (y, z, t) in [
                (0, 0, 0),
                (d.ny - 1, d.nz / 2, d.nt - 1),
                (d.ny / 2, d.nz - 1, 0),
            ] {
                let mut disp: [Vec<f32>; 4] =
                    std::array::from_fn(|_| (0..d.nx).map(|_| rnd()).collect());
                disp[1][0] = f32::NAN;
                if d.nx > 2 {
                    disp[0][2] = f32::INFINITY;
                    disp[3][1] = -1e30;
                }
                let alpha = 0.75;
                g.taps([y, z, t], alpha, disp.each_ref().map(|v| &v[..]), &mut taps);
                let mut out = vec![0.0; d.nx];
                g.sample(&taps, &data, &mut out);
                for x in 0..d.nx {
                    let pos = [
                        x as f32 - alpha * disp[0][x],
                        y as f32 - alpha * disp[1][x],
                        z as f32 - alpha * disp[2][x],
                        t as f32 - alpha * disp[3][x],
                    ];
                    let want = Stencil::new(d, pos).apply(&data);
                    assert_eq!(out[x].to_bits(), want.to_bits(), "{d} x={x} pos={pos:?}");
                }
            }
        }
    }

    /// The four components sampled cell by cell are each field's scalar sample, bit for
    /// bit (so compose keeps `Stencil`'s numbers), NaN and clamped positions included.
    #[test]
    fn cell_by_cell_sampling_is_each_components_sample() {
        for d in [
            Dims::new(9, 5, 3, 4),
            Dims::new(1, 4, 3, 2),
            Dims::new(6, 3, 1, 1),
        ] {
            let v = VecField4::from_fn(d, |[x, y, z, t]| {
                Vec4::new(
                    (x as f32 * 0.7).sin() * 3.0,
                    y as f32 - 0.5 * t as f32,
                    (z as f32 + x as f32 * 0.3).cos(),
                    0.25 * (x * y) as f32 - t as f32,
                )
            });
            let mut cells = Vec::new();
            interleave(&v, &mut cells);
            let g = Gather::new(d);
            let mut taps = RowTaps::new(d.nx);
            for (y, z, t) in [
                (0, 0, 0),
                (d.ny - 1, d.nz - 1, d.nt - 1),
                (d.ny / 2, 0, d.nt / 2),
            ] {
                let mut disp: [Vec<f32>; 4] = std::array::from_fn(|c| {
                    (0..d.nx)
                        .map(|x| ((x + 3 * c) as f32 * 1.9).sin() * 2.5)
                        .collect()
                });
                disp[2][0] = f32::NAN;
                disp[0][d.nx - 1] = -1e30;
                g.taps([y, z, t], 1.0, disp.each_ref().map(|v| &v[..]), &mut taps);
                let mut got: [Vec<f32>; 4] = std::array::from_fn(|_| vec![0.0; d.nx]);
                g.sample_cells(&taps, &cells, got.each_mut().map(|o| &mut o[..]));
                for (c, got_c) in got.iter().enumerate() {
                    let mut want = vec![0.0; d.nx];
                    g.sample(&taps, v.comp(c), &mut want);
                    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(
                        bits(got_c),
                        bits(&want),
                        "{d} row {y} {z} {t} component {c}"
                    );
                }
            }
        }
    }

    #[test]
    #[should_panic(expected = "gather")]
    fn row_sampling_refuses_a_field_smaller_than_its_grid() {
        let d = Dims::new(4, 3, 2, 2);
        let g = Gather::new(d);
        let mut taps = RowTaps::new(4);
        let zero = [0.0f32; 4];
        g.taps([2, 1, 1], 1.0, [&zero, &zero, &zero, &zero], &mut taps);
        g.sample(&taps, &[0.0; 40], &mut [0.0; 4]);
    }
}
