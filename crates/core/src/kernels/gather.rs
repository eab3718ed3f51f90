//! Quadrilinear sampling a whole x-row at a time, for the gather kernels (warp, compose).
//!
//! [`super::Stencil`] samples one cell: it clamps four coordinates, builds eight row
//! indices and eight weights, then loads sixteen taps. Done cell by cell that is a long
//! chain of scalar work per cell — measured, the warp through a composition ran at 27 ns a
//! cell at 64⁴ on 2 threads, a twentieth of the copy bandwidth. Here the same arithmetic
//! runs in passes over the cells of a row: one makes every cell's taps (a base index and
//! four fractions) in straight loops the compiler vectorises, then the taps are loaded and
//! summed — for one field in one more pass, for several in one pass per (t, z, y) tap row
//! with the weights shared (`Gather::sample_fields` says why). The bound is checked once
//! per row instead of once per cell.
//!
//! Every value is computed by the same floating-point operations in the same order as
//! [`super::Stencil::new`] and [`super::Stencil::apply`] (unit tests compare bit for bit),
//! so switching a kernel to this traversal changes no result.

use crate::field::Dims;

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
    /// The weights of the eight (t, z, y) tap rows of every cell, made by
    /// [`Gather::weights`] for [`Gather::sample4`], which shares them among the components.
    w: [Vec<f32>; 8],
}

impl RowTaps {
    /// Scratch for rows of `nx` cells.
    pub fn new(nx: usize) -> Self {
        RowTaps {
            base: vec![0; nx],
            frac: std::array::from_fn(|_| vec![0.0; nx]),
            w: std::array::from_fn(|_| vec![0.0; nx]),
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

    /// `out[j]` = the quadrilinear sample of `data` at cell j's taps.
    #[inline(always)]
    pub fn sample(&self, taps: &mut RowTaps, data: &[f32], out: &mut [f32]) {
        self.sample_fields(taps, [data], [out]);
    }

    /// [`sample`](Self::sample) of the four components of a vector field.
    #[inline(always)]
    pub fn sample4(&self, taps: &mut RowTaps, data: [&[f32]; 4], out: [&mut [f32]; 4]) {
        self.sample_fields(taps, data, out);
    }

    /// Samples `C` fields at the same taps, one field after the other, in `Stencil`'s
    /// order. One field (the warp) is summed in one pass over the cells, each cell's
    /// eight tap-row weights made in registers: as eight passes (one per tap row, the
    /// weights in scratch) every tap row re-read and re-wrote the output and re-read the
    /// fractions, the weight and the base — twice the memory operations of the loads
    /// themselves (measured, the warp at 64⁴ in half the time). Several fields (compose's
    /// four components) keep the passes: their tap-row weights are made once in a
    /// vectorised pass and shared, and the passes' arithmetic vectorises, where one pass a
    /// cell runs it in scalar lanes four times over (measured at 64⁴, compose 1.6× slower so).
    /// Either way one field at a time: the components are separate allocations whose tap
    /// rows fall in the same first-level cache sets (the strides are powers of two), and
    /// all four fields' at once evicted each other (measured, compose 2.6× slower).
    #[inline(always)]
    fn sample_fields<const C: usize>(
        &self,
        taps: &mut RowTaps,
        data: [&[f32]; C],
        out: [&mut [f32]; C],
    ) {
        let Some(nx) = out.first().map(|o| o.len()) else {
            return;
        };
        if C > 1 {
            Self::weights(taps, nx);
            for (d, o) in data.into_iter().zip(out) {
                let o = &mut o[..nx];
                self.check(taps, nx, d.len());
                o.fill(0.0);
                for k in 0..8 {
                    // SAFETY: `check` proved base[j] + max_offset < d.len() for j < nx,
                    // and row_offset[k] + step[0] ≤ max_offset.
                    unsafe { self.accumulate(taps, k, d, o) };
                }
            }
            return;
        }
        let base = &taps.base[..nx];
        let [fx, fy, fz, ft] = taps.frac.each_ref().map(|f| &f[..nx]);
        let (off, sx) = (self.row_offset, self.step[0]);
        for (d, o) in data.into_iter().zip(out) {
            self.check(taps, nx, d.len());
            let o = &mut o[..nx];
            for j in 0..nx {
                let (wx, wy, wz, wt) = (fx[j], fy[j], fz[j], ft[j]);
                let b = base[j] as usize;
                let mut acc = 0.0f32;
                for (k, off) in off.iter().enumerate() {
                    // The weight (w_t·w_z)·w_y of tap row k, in Stencil's order (t, z, y).
                    let wt = if k >> 2 & 1 == 1 { wt } else { 1.0 - wt };
                    let wz = if k >> 1 & 1 == 1 { wz } else { 1.0 - wz };
                    let wy = if k & 1 == 1 { wy } else { 1.0 - wy };
                    let i = b + off;
                    // SAFETY: `check` proved base[j] + max_offset < d.len(), and
                    // off + sx ≤ max_offset.
                    let (a, c) = unsafe { (*d.get_unchecked(i), *d.get_unchecked(i + sx)) };
                    acc += wt * wz * wy * ((1.0 - wx) * a + wx * c);
                }
                o[j] = acc;
            }
        }
    }

    /// Stores the weight `(w_t·w_z)·w_y` of each of the eight tap rows of the first `nx`
    /// cells in `taps.w`: the weights and the operations of `Stencil`.
    #[inline(always)]
    fn weights(taps: &mut RowTaps, nx: usize) {
        let [_, fy, fz, ft] = taps.frac.each_ref().map(|f| &f[..nx]);
        for (k, wk) in taps.w.iter_mut().enumerate() {
            let wk = &mut wk[..nx];
            let (hi_t, hi_z, hi_y) = (k >> 2 & 1 == 1, k >> 1 & 1 == 1, k & 1 == 1);
            for j in 0..nx {
                let wt = if hi_t { ft[j] } else { 1.0 - ft[j] };
                let wz = if hi_z { fz[j] } else { 1.0 - fz[j] };
                let wy = if hi_y { fy[j] } else { 1.0 - fy[j] };
                wk[j] = wt * wz * wy;
            }
        }
    }

    /// `out[j] += w_k(j)·((1 − fx)·data[i] + fx·data[i + step_x])`, `i` = base[j] plus
    /// tap row k's offset, `w_k` from [`weights`](Self::weights): one (t, z, y) row of
    /// every cell's stencil, in `Stencil`'s order.
    ///
    /// # Safety
    /// `base[j] + max_offset < data.len()` for every `j < out.len()`.
    #[inline(always)]
    unsafe fn accumulate(&self, taps: &RowTaps, k: usize, data: &[f32], out: &mut [f32]) {
        let nx = out.len();
        let off = self.row_offset[k];
        let sx = self.step[0];
        let (base, fx, w) = (&taps.base[..nx], &taps.frac[0][..nx], &taps.w[k][..nx]);
        for j in 0..nx {
            let i = base[j] as usize + off;
            // SAFETY: i + sx ≤ base[j] + max_offset < data.len() (the caller's promise).
            let (a, b) = unsafe { (*data.get_unchecked(i), *data.get_unchecked(i + sx)) };
            out[j] += w[j] * ((1.0 - fx[j]) * a + fx[j] * b);
        }
    }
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
                g.sample(&mut taps, &data, &mut out);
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

    #[test]
    #[should_panic(expected = "gather")]
    fn row_sampling_refuses_a_field_smaller_than_its_grid() {
        let d = Dims::new(4, 3, 2, 2);
        let g = Gather::new(d);
        let mut taps = RowTaps::new(4);
        let zero = [0.0f32; 4];
        g.taps([2, 1, 1], 1.0, [&zero, &zero, &zero, &zero], &mut taps);
        g.sample(&mut taps, &[0.0; 40], &mut [0.0; 4]);
    }
}
