//! The forward splat of SPEC §7: a flow carried to the positions its material has at time
//! α, so that an in-between follows the material instead of reading the flow of whatever
//! sits at a point at the end. Twin of `shaders/splat.wgsl`.
//!
//! A *source* is a cell `p` of the grid a flow lives on, with its level-set value `ψ(p)`
//! (the material there) and flow vector `u(p)`. It lands at `q = p − shift·u(p)` and
//! carries `gain·u(p)` to the 2⁴ cells around `q`, with quadrilinear weights:
//!
//! - u12 (on ψ2's grid): shift `1 − α`, gain +1 (the material of ψ2's `p` came from
//!   `p − u12(p)`);
//! - u21 (on ψ1's grid): shift `α`, gain −1 (the material of ψ1's `p` goes to
//!   `p − u21(p)`; in u12's sense its vector is `−u21`).
//!
//! **Collisions** (several sources on one cell: a drop passing over air) are resolved by
//! the material, not averaged: a first pass ([`splat_key`]) keeps, per cell, the lowest
//! `ψ` among the sources that reach it — liquid before surface before air, the way the
//! front object wins in video interpolation (Baker et al., IJCV 2011, §3.3) — and the
//! second ([`splat_accumulate`]) averages only the sources within `accept` cells of it.
//! **Holes** (no source) are filled from their face neighbours ([`fill_holes`]), and what
//! is left after the passes takes a fallback flow.
//!
//! Sums are fixed-point integers (WGSL has no float atomics), so the result does not depend
//! on the order sources land in: the CPU's parallel splat is deterministic, and the GPU's
//! atomics give the same integers up to the last bit of a landing position (a GPU may fuse
//! `p − shift·u` into one multiply-add), which the twin test bounds.

use std::sync::atomic::{AtomicI32, AtomicU32, Ordering::Relaxed};

use rayon::prelude::*;

use crate::field::{Dims, Field4, Frames, VecField4};

/// Fixed-point scale of the sums (2¹⁴: 6·10⁻⁵ cells of resolution; flows up to ±128 cells
/// on 30 sources a cell stay within an i32).
pub const FIX: f32 = 16384.0;

/// A key no source has written.
pub const NO_KEY: u32 = u32::MAX;

/// `f` as a u32 whose unsigned order is the float order (for `atomicMin`).
#[inline(always)]
pub fn ordered(f: f32) -> u32 {
    let b = f.to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

/// The inverse of [`ordered`].
#[inline(always)]
pub fn unordered(k: u32) -> f32 {
    f32::from_bits(if k & 0x8000_0000 != 0 {
        k & 0x7fff_ffff
    } else {
        !k
    })
}

/// `x` in fixed point, rounded half up (the same expression as the shader's).
#[inline(always)]
pub fn fix(x: f32) -> i32 {
    // floor without the libm call (80 of them a source made it most of the accumulation
    // pass): truncate, step down where truncation went up. Saturates as `floor as i32`.
    let y = x * FIX + 0.5;
    let i = y as i32;
    if (i as f32) > y {
        i.saturating_sub(1)
    } else {
        i
    }
}

/// One cell's accumulators: the key, the four flow sums and the weight sum.
///
/// Why one struct a cell (not one array per sum, as the GPU's buffers): a corner's
/// accumulation touches all six, and six arrays cost six cache misses a corner where one
/// 24-byte cell costs one.
struct Cell {
    key: AtomicU32,
    acc: [AtomicI32; 4],
    weight: AtomicI32,
}

impl Cell {
    fn empty() -> Self {
        Cell {
            key: AtomicU32::new(NO_KEY),
            acc: Default::default(),
            weight: AtomicI32::new(0),
        }
    }
}

/// The splat's accumulators over one grid: a key, four flow sums and a weight sum per
/// cell, all integers.
pub struct SplatBuffers {
    dims: Dims,
    cells: Vec<Cell>,
}

impl SplatBuffers {
    /// Cleared buffers for `dims`.
    pub fn new(dims: Dims) -> Self {
        SplatBuffers {
            dims,
            cells: (0..dims.len())
                .into_par_iter()
                .map(|_| Cell::empty())
                .collect(),
        }
    }

    /// The grid.
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// Back to no source.
    pub fn clear(&mut self) {
        self.cells.par_iter_mut().for_each(|c| *c = Cell::empty());
    }
}

/// The 2⁴ corners a source at `pos` reaches on grid `d`: linear index and weight, corners
/// outside the grid left out (weight 0). Axes of one cell take the one cell, weight 1.
/// The weight is `wt·wz·wy·wx` in that order, as the shader multiplies it.
#[inline(always)]
fn corners(pos: [f32; 4], d: Dims) -> [(usize, f32); 16] {
    let n = [d.nx, d.ny, d.nz, d.nt];
    let stride = [1, d.nx, d.nx * d.ny, d.nx * d.ny * d.nz];
    // Per axis, the two taps: offset in the grid, weight, inside the grid. Computed once
    // per axis (not per corner): the splat's cost is here.
    let mut ax = [[(0usize, 0f32, true); 2]; 4];
    for a in 0..4 {
        if n[a] > 1 {
            // Clamped so that the shader's i32 conversion stays in range; no corner of a
            // point beyond [−1, n] is inside either way.
            let p = pos[a].clamp(-2.0, n[a] as f32 + 1.0);
            let fl = floor_small(p);
            let f = p - fl as f32;
            for (bit, tap) in ax[a].iter_mut().enumerate() {
                let c = fl + bit as i64;
                let w = if bit == 1 { f } else { 1.0 - f };
                let inside = c >= 0 && c < n[a] as i64;
                *tap = (c.clamp(0, n[a] as i64 - 1) as usize * stride[a], w, inside);
            }
        } else {
            ax[a] = [(0, 1.0, true), (0, 0.0, true)];
        }
    }
    let mut out = [(0usize, 0f32); 16];
    for (k, o) in out.iter_mut().enumerate() {
        let [(ix, wx, vx), (iy, wy, vy), (iz, wz, vz), (it, wt, vt)] =
            [0, 1, 2, 3].map(|a| ax[a][(k >> a) & 1]);
        // wt·wz·wy·wx in that order, as the shader multiplies it.
        let w = ((wt * wz) * wy) * wx;
        *o = if vx && vy && vz && vt && w > 0.0 {
            (it + iz + iy + ix, w)
        } else {
            (0, 0.0)
        };
    }
    out
}

/// `floor(p)` for `p` in [−2, 2³¹), exactly, without the libm call `floor` is on x86-64
/// targets lacking SSE4.1 (a tenth of the splat's time): truncate, then step down where
/// truncation went up (negative non-integers). NaN gives 0, as `floor(NaN) as i64` does.
#[inline(always)]
fn floor_small(p: f32) -> i64 {
    let i = p as i32;
    (if (i as f32) > p { i - 1 } else { i }) as i64
}

/// Where the source at cell `i` (coordinates `c`, t in the animation's time) lands.
#[inline(always)]
fn landing(c: [usize; 4], u: &VecField4, i: usize, shift: f32) -> [f32; 4] {
    [0, 1, 2, 3].map(|a| c[a] as f32 - shift * u.comp(a)[i])
}

/// Key pass: every cell reached by a source keeps the lowest `ψ` among them. `psi` and
/// `u` hold the source frames `f.src..` of an animation of `f.nt` frames, `s` the output
/// frames `f.out..` ([`Frames`]); corners and weights are those of the whole animation's
/// splat, so splatting every source frame whose material can reach an output block gives
/// that block of the whole, bit for bit.
pub fn splat_key(s: &SplatBuffers, psi: &Field4, u: &VecField4, shift: f32, f: Frames) {
    for_corners(s, psi, u, shift, f, |c, _w, v, _i, excl| {
        min_u32(&s.cells[c].key, ordered(v), excl);
    });
}

/// Accumulation pass: every source within `accept` cells of a cell's key adds
/// `w·gain·u(p)` and `w` to it, in fixed point (blocks as in [`splat_key`]).
pub fn splat_accumulate(
    s: &SplatBuffers,
    psi: &Field4,
    u: &VecField4,
    shift: f32,
    gain: f32,
    accept: f32,
    f: Frames,
) {
    for_corners(s, psi, u, shift, f, |c, w, v, i, excl| {
        let cell = &s.cells[c];
        if v <= unordered(cell.key.load(Relaxed)) + accept {
            for a in 0..4 {
                add_i32(&cell.acc[a], fix(w * (gain * u.comp(a)[i])), excl);
            }
            add_i32(&cell.weight, fix(w), excl);
        }
    });
}

/// `a += v`: a plain load and store where the caller has the cell to itself (no other
/// task writes it meanwhile), an atomic add otherwise. Both wrap, so both give the same
/// integers.
#[inline(always)]
fn add_i32(a: &AtomicI32, v: i32, exclusive: bool) {
    if exclusive {
        a.store(a.load(Relaxed).wrapping_add(v), Relaxed);
    } else {
        a.fetch_add(v, Relaxed);
    }
}

/// `a = min(a, v)`, as [`add_i32`].
#[inline(always)]
fn min_u32(a: &AtomicU32, v: u32, exclusive: bool) {
    if exclusive {
        a.store(a.load(Relaxed).min(v), Relaxed);
    } else {
        a.fetch_min(v, Relaxed);
    }
}

/// Calls `visit(cell of the output block, weight, ψ, source index, exclusive)` for every
/// corner in the output block of every source of the source block.
///
/// Why stripes: atomic read-modify-writes (96 a source) made the CPU splat most of the
/// in-between's time at 64⁴. The corners of a source of frame `s` that moves at most `c`
/// frames (`|shift·u_t| ≤ c`) lie in frames `s − c ..= s + c + 1`, so stripes of
/// `2c + 1` source frames two apart write disjoint frames: the even stripes run in
/// parallel, then the odd ones, each cell written by one task at a time with plain loads
/// and stores (`exclusive`); then the sources that move farther, with atomics. The sums
/// are integers, so the order changes nothing. Too few stripes (short animations): one
/// parallel pass with atomics.
fn for_corners(
    s: &SplatBuffers,
    psi: &Field4,
    u: &VecField4,
    shift: f32,
    f: Frames,
    visit: impl Fn(usize, f32, f32, usize, bool) + Sync,
) {
    let (ds, d) = (psi.dims(), s.dims);
    assert!(
        u.dims() == ds && (ds.nx, ds.ny, ds.nz) == (d.nx, d.ny, d.nz) && f.fits(ds.nt, d.nt),
        "splat: source block {ds} from frame {} into {d} from frame {} of {}",
        f.src,
        f.out,
        f.nt
    );
    let block = OutBlock::new(d, f);
    let source = |i: usize, exclusive: bool| {
        let [x, y, z, t] = ds.coords(i);
        let pos = landing([x, y, z, f.src + t], u, i, shift);
        block.corners(pos, |c, w| visit(c, w, psi.data()[i], i, exclusive));
    };
    // Stripes of 2c + 1 frames, at least four a thread; the sources that move farther
    // than c frames (a few fast cells) go after them, atomically.
    let threads = rayon::current_num_threads().max(1);
    let c = ((ds.nt / (4 * threads)).max(3) - 1) / 2;
    let w = 2 * c + 1;
    let stripes = ds.nt.div_ceil(w);
    let near = |i: usize| (shift * u.comp(3)[i]).abs() <= c as f32;
    let n_src = ds.frame_len();
    if f.nt > 1 && stripes >= 4 {
        for color in 0..2 {
            (0..stripes)
                .into_par_iter()
                .filter(|j| j % 2 == color)
                .for_each(|j| {
                    let frames = j * w..((j + 1) * w).min(ds.nt);
                    for i in frames.start * n_src..frames.end * n_src {
                        if near(i) {
                            source(i, true);
                        }
                    }
                });
        }
        (0..ds.len()).into_par_iter().for_each(|i| {
            if !near(i) {
                source(i, false);
            }
        });
        return;
    }
    (0..ds.len()).into_par_iter().for_each(|i| source(i, false));
}

/// [`splat_key`] for sources given as a list instead of a block of frames: source `i` is
/// the cell `at(i)` of the animation (x, y, z and t in the animation's time, whole
/// numbers), with level set `psi[i]` and flow `u(i)`. It lands where the same cell of a
/// block would, bit for bit (`at` is exact), so a block's splat can take a few sources of
/// far frames from a list instead of those frames whole. Fields of the list have
/// `Dims::new(n, 1, 1, 1)`; `f.src` is not read.
pub fn splat_key_list(
    s: &SplatBuffers,
    psi: &Field4,
    at: &VecField4,
    u: &VecField4,
    shift: f32,
    f: Frames,
) {
    for_listed_corners(s, psi, at, u, shift, f, |c, _w, v, _i| {
        min_u32(&s.cells[c].key, ordered(v), false);
    });
}

/// [`splat_accumulate`] for a list of sources, as [`splat_key_list`].
#[allow(clippy::too_many_arguments)]
pub fn splat_accumulate_list(
    s: &SplatBuffers,
    psi: &Field4,
    at: &VecField4,
    u: &VecField4,
    shift: f32,
    gain: f32,
    accept: f32,
    f: Frames,
) {
    for_listed_corners(s, psi, at, u, shift, f, |c, w, v, i| {
        let cell = &s.cells[c];
        if v <= unordered(cell.key.load(Relaxed)) + accept {
            for a in 0..4 {
                add_i32(&cell.acc[a], fix(w * (gain * u.comp(a)[i])), false);
            }
            add_i32(&cell.weight, fix(w), false);
        }
    });
}

/// [`for_corners`] over a list of sources (atomically: listed sources may land anywhere).
#[allow(clippy::too_many_arguments)]
fn for_listed_corners(
    s: &SplatBuffers,
    psi: &Field4,
    at: &VecField4,
    u: &VecField4,
    shift: f32,
    f: Frames,
    visit: impl Fn(usize, f32, f32, usize) + Sync,
) {
    let (dl, d) = (psi.dims(), s.dims);
    assert!(
        at.dims() == dl && u.dims() == dl && f.out + d.nt <= f.nt,
        "splat list: {dl} sources (at {}, u {}) into {d} from frame {} of {}",
        at.dims(),
        u.dims(),
        f.out,
        f.nt
    );
    let block = OutBlock::new(d, f);
    (0..dl.len()).into_par_iter().for_each(|i| {
        let pos = [0, 1, 2, 3].map(|a| at.comp(a)[i] - shift * u.comp(a)[i]);
        block.corners(pos, |c, w| visit(c, w, psi.data()[i], i));
    });
}

/// The output block of a splat (frames `f.out..` of `d`), as a run of the cells of the
/// animation's grid, where the corners are found.
struct OutBlock {
    whole: Dims,
    cells: std::ops::Range<usize>,
    first: f32,
    last: f32,
}

impl OutBlock {
    fn new(d: Dims, f: Frames) -> Self {
        let n3 = d.frame_len();
        OutBlock {
            whole: Dims { nt: f.nt, ..d },
            cells: f.out * n3..(f.out + d.nt) * n3,
            first: f.out as f32,
            last: (f.out + d.nt) as f32 - 1.0,
        }
    }

    /// Calls `visit(cell of the block, weight)` for each weighted corner in the block of a
    /// source landing at `pos` (t in the animation's time).
    #[inline(always)]
    fn corners(&self, pos: [f32; 4], mut visit: impl FnMut(usize, f32)) {
        // A source a frame or more outside the output block has no weighted corner in it
        // (most sources of a window): skip its corners.
        if self.whole.nt > 1 && (pos[3] < self.first - 1.0 || pos[3] > self.last + 1.0) {
            return;
        }
        for (c, w) in corners(pos, self.whole) {
            if w > 0.0 && self.cells.contains(&c) {
                visit(c - self.cells.start, w);
            }
        }
    }
}

/// The carried flow: each cell's weighted mean, NaN (in every component) where no source
/// landed — the holes [`fill_holes`] fills.
pub fn splat_resolve(s: &SplatBuffers, out: &mut VecField4) {
    assert_eq!(out.dims(), s.dims, "splat_resolve: dims");
    let [ox, oy, oz, ot] = out.comps_mut();
    ox.par_iter_mut()
        .zip(oy.par_iter_mut())
        .zip(oz.par_iter_mut())
        .zip(ot.par_iter_mut())
        .enumerate()
        .for_each(|(i, (((x, y), z), t))| {
            let cell = &s.cells[i];
            let w = cell.weight.load(Relaxed);
            let v = |a: usize| {
                if w > 0 {
                    cell.acc[a].load(Relaxed) as f32 / w as f32
                } else {
                    f32::NAN
                }
            };
            (*x, *y, *z, *t) = (v(0), v(1), v(2), v(3));
        });
}

/// One hole-filling pass: a hole (NaN) of `src` takes the mean of its spatial face
/// neighbours that are not holes (x, y, z, − before +; not along t, so that a frame is
/// filled from itself alone and the frame-by-frame path makes the same frames); one with
/// none stays a hole, or takes `fallback` when given (the last pass). Other cells are
/// copied.
pub fn fill_holes(src: &VecField4, fallback: Option<&VecField4>, out: &mut VecField4) {
    let d = src.dims();
    assert_eq!(out.dims(), d, "fill_holes: dims");
    let n = [d.nx, d.ny, d.nz, d.nt];
    let stride = [1, d.nx, d.nx * d.ny, d.nx * d.ny * d.nz];
    let vals: Vec<[f32; 4]> = (0..d.len())
        .into_par_iter()
        .map(|i| {
            let here = src.at(i).to_array();
            if !here[0].is_nan() {
                return here;
            }
            let c = d.coords(i);
            let mut sum = [0f32; 4];
            let mut count = 0u32;
            for a in 0..3 {
                for up in [false, true] {
                    let ok = if up { c[a] + 1 < n[a] } else { c[a] > 0 };
                    if !ok {
                        continue;
                    }
                    let j = if up { i + stride[a] } else { i - stride[a] };
                    let v = src.at(j).to_array();
                    if !v[0].is_nan() {
                        for k in 0..4 {
                            sum[k] += v[k];
                        }
                        count += 1;
                    }
                }
            }
            if count > 0 {
                sum.map(|s| s / count as f32)
            } else if let Some(f) = fallback {
                f.at(i).to_array()
            } else {
                [f32::NAN; 4]
            }
        })
        .collect();
    for a in 0..4 {
        out.comp_mut(a)
            .par_iter_mut()
            .zip(vals.par_iter())
            .for_each(|(o, v)| *o = v[a]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ordered_keys_sort_like_floats() {
        let vs = [-1e30f32, -7.0, -0.5, -0.0, 0.0, 1e-8, 0.5, 5.0, 1e30];
        for w in vs.windows(2) {
            assert!(ordered(w[0]) <= ordered(w[1]), "{w:?}");
        }
        for v in vs {
            assert_eq!(unordered(ordered(v)).to_bits(), v.to_bits());
        }
        assert!(unordered(NO_KEY) > 1e30 || unordered(NO_KEY).is_nan());
    }

    #[test]
    fn small_floors_are_floors() {
        for p in [
            -2.0f32,
            -1.5,
            -1.0,
            -1e-10,
            -0.0,
            0.0,
            1e-10,
            0.5,
            1.0,
            3.999,
            4.0,
            1e6 + 0.5,
        ] {
            assert_eq!(floor_small(p), p.floor() as i64, "{p}");
        }
        assert_eq!(floor_small(f32::NAN), 0);
        for x in [
            -1e9f32,
            -3.0,
            -1.0 / 32768.0,
            -1e-9,
            0.0,
            1e-9,
            0.25,
            1.0 / 32768.0,
            7.5,
            1e9,
        ] {
            assert_eq!(fix(x), (x * FIX + 0.5).floor() as i32, "fix({x})");
        }
        assert_eq!(fix(f32::NAN), 0);
    }

    #[test]
    fn corners_hold_the_quadrilinear_weights() {
        let d = Dims::new(4, 3, 2, 5);
        let cs = corners([1.25, 0.5, 0.0, 3.75], d);
        let total: f32 = cs.iter().map(|c| c.1).sum();
        assert!((total - 1.0).abs() < 1e-6);
        // Landing exactly on a cell puts all the weight there.
        let cs = corners([2.0, 1.0, 1.0, 4.0], d);
        let hit: Vec<_> = cs.iter().filter(|c| c.1 > 0.0).collect();
        assert_eq!(hit.len(), 1);
        assert_eq!(hit[0].0, ((4 * 2 + 1) * 3 + 1) * 4 + 2);
        // Outside the grid: no corner.
        assert!(corners([-2.0, 1.0, 1.0, 1.0], d).iter().all(|c| c.1 == 0.0));
    }

    #[test]
    fn a_moving_slab_is_carried_and_wins_over_still_air() {
        // A 1D line: liquid (ψ < 0) in cells 12..16 of ψ2 with flow +8 (it came from 4..8),
        // air elsewhere with flow 0. At α = 0.5 the liquid's flow sits at 8..12.
        let d = Dims::new(24, 1, 1, 1);
        let psi2 = Field4::from_fn(d, |[x, ..]| if (12..16).contains(&x) { -1.0 } else { 3.0 });
        let mut u = VecField4::zeros(d);
        for x in 12..16 {
            u.comp_mut(0)[x] = 8.0;
        }
        let s = SplatBuffers::new(d);
        splat_key(&s, &psi2, &u, 0.5, Frames::whole(1));
        splat_accumulate(&s, &psi2, &u, 0.5, 1.0, 1.0, Frames::whole(1));
        let mut out = VecField4::zeros(d);
        splat_resolve(&s, &mut out);
        for x in 8..12 {
            assert_eq!(out.comp(0)[x], 8.0, "x = {x}");
        }
        // Cells 12..16 lost their source (it moved): holes, filled from the neighbours.
        assert!(out.comp(0)[13].is_nan());
        assert_eq!(out.comp(0)[20], 0.0);
        let mut filled = VecField4::zeros(d);
        fill_holes(&out, Some(&u), &mut filled);
        assert!(!filled.comp(0)[12].is_nan());
        // The inner holes (no neighbour yet) take the fallback on a last pass.
        assert_eq!(filled.comp(0)[13], u.comp(0)[13]);
    }

    /// A block of output frames splatted from a block of source frames that holds every
    /// source reaching it is that block of the whole animation's splat, bit for bit.
    #[test]
    fn a_block_of_frames_is_the_whole_splat_there() {
        let d = Dims::new(6, 5, 4, 9);
        let psi = Field4::from_fn(d, |[x, y, z, t]| {
            (x as f32 * 0.8).sin() * 2.0 + y as f32 * 0.3 - z as f32 + 0.2 * t as f32
        });
        let u = VecField4::from_fn(d, |[x, y, z, t]| {
            glam::Vec4::new(
                (y as f32 + t as f32).sin() * 2.0,
                (x as f32 * 0.7).cos(),
                0.3 * z as f32 - 0.2 * t as f32,
                (x as f32 + y as f32 * 0.5).sin() * 1.5,
            )
        });
        let shift = 0.5;
        let whole = SplatBuffers::new(d);
        splat_key(&whole, &psi, &u, shift, Frames::whole(d.nt));
        splat_accumulate(&whole, &psi, &u, shift, -1.0, 0.7, Frames::whole(d.nt));
        let mut want = VecField4::zeros(d);
        splat_resolve(&whole, &mut want);
        // Output frames 3..6; |shift·u_t| ≤ 0.75, so sources of frames 1..8 reach them.
        let (out, src) = (3..6, 1..8);
        let block = |r: std::ops::Range<usize>| Dims { nt: r.len(), ..d };
        let n3 = d.frame_len();
        let psi_b = Field4::from_vec(
            block(src.clone()),
            psi.data()[src.start * n3..src.end * n3].to_vec(),
        )
        .unwrap();
        let u_b = VecField4::from_components(
            block(src.clone()),
            [0, 1, 2, 3].map(|a| u.comp(a)[src.start * n3..src.end * n3].to_vec()),
        )
        .unwrap();
        let f = Frames {
            src: src.start,
            out: out.start,
            nt: d.nt,
        };
        let s = SplatBuffers::new(block(out.clone()));
        splat_key(&s, &psi_b, &u_b, shift, f);
        splat_accumulate(&s, &psi_b, &u_b, shift, -1.0, 0.7, f);
        let mut got = VecField4::zeros(block(out.clone()));
        splat_resolve(&s, &mut got);
        for a in 0..4 {
            let w = &want.comp(a)[out.start * n3..out.end * n3];
            for (i, (g, w)) in got.comp(a).iter().zip(w).enumerate() {
                assert_eq!(g.to_bits(), w.to_bits(), "component {a}, cell {i}");
            }
        }
    }

    /// The striped passes (plain loads and stores in disjoint frames) give the integers
    /// of a plain sequential splat, on an animation long enough for stripes.
    #[test]
    fn the_striped_splat_is_the_sequential_one() {
        let d = Dims::new(5, 4, 3, 24);
        let psi = Field4::from_fn(d, |[x, y, z, t]| {
            (x as f32 * 0.8 + t as f32 * 0.3).sin() * 2.0 + y as f32 * 0.3 - z as f32
        });
        let u = VecField4::from_fn(d, |[x, y, z, t]| {
            glam::Vec4::new(
                (y as f32 + t as f32).sin() * 2.0,
                (x as f32 * 0.7).cos(),
                0.3 * z as f32,
                (x as f32 + t as f32 * 0.5).sin() * 1.7,
            )
        });
        let (shift, gain, accept) = (0.6, -1.0, 0.8);
        let s = SplatBuffers::new(d);
        splat_key(&s, &psi, &u, shift, Frames::whole(d.nt));
        splat_accumulate(&s, &psi, &u, shift, gain, accept, Frames::whole(d.nt));
        // c = ⌈0.6·1.7⌉ = 2: stripes of 5 frames, 5 of them.
        let mut key = vec![NO_KEY; d.len()];
        let mut acc = vec![[0i32; 5]; d.len()];
        for pass in 0..2 {
            for i in 0..d.len() {
                let pos = landing(d.coords(i), &u, i, shift);
                for (c, w) in corners(pos, d) {
                    if w <= 0.0 {
                        continue;
                    }
                    let v = psi.data()[i];
                    if pass == 0 {
                        key[c] = key[c].min(ordered(v));
                    } else if v <= unordered(key[c]) + accept {
                        for a in 0..4 {
                            acc[c][a] = acc[c][a].wrapping_add(fix(w * (gain * u.comp(a)[i])));
                        }
                        acc[c][4] = acc[c][4].wrapping_add(fix(w));
                    }
                }
            }
        }
        for c in 0..d.len() {
            let cell = &s.cells[c];
            assert_eq!(cell.key.load(Relaxed), key[c], "key, cell {c}");
            for a in 0..4 {
                assert_eq!(cell.acc[a].load(Relaxed), acc[c][a], "sum {a}, cell {c}");
            }
            assert_eq!(cell.weight.load(Relaxed), acc[c][4], "weight, cell {c}");
        }
        assert!(acc.iter().any(|a| a[4] > 0));
    }
}
