//! The forward splat of docs/method.md §7: a flow carried to the positions its material has at time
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
//! **Far air** — the sources at the inputs' largest value, where a level set is clamped
//! (two thirds to three quarters of the real 64⁴ takes' cells) — writes no key: it cannot
//! lower one, and a cell that only far air reaches counts as keyed at that value
//! ([`SplatBuffers::with_ceiling`]). The same sums, bit for bit, from a key pass that
//! visits a third of the real takes' sources.
//!
//! Sums are fixed-point integers (WGSL has no float atomics), so the result does not depend
//! on the order sources land in: the CPU's parallel splat is deterministic, and the GPU's
//! atomics give the same integers up to the last bit of a landing position (a GPU may fuse
//! `p − shift·u` into one multiply-add), which the twin test bounds.

use std::sync::atomic::{AtomicI32, AtomicU32, Ordering::Relaxed};

use multiversion::multiversion;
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
    // Branch-free and without `as i32`'s per-lane saturation (which the compiler does
    // one lane at a time, a sixth of the in-between), so that a loop of them is a vector
    // loop: the saturated and NaN cases are selected around a plain conversion.
    let y = x * FIX + 0.5;
    const MIN: f32 = i32::MIN as f32; // −2³¹, exact
    let big = y >= 2_147_483_648.0; // 2³¹: saturates to i32::MAX
    let yc = if y.is_nan() || big { 0.0 } else { y.max(MIN) };
    // SAFETY: `yc` is finite and in [−2³¹, 2³¹), where truncation to i32 is defined.
    let i = unsafe { yc.to_int_unchecked::<i32>() };
    let i = i - ((i as f32) > yc) as i32;
    if big {
        i32::MAX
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
    ceiling: f32,
    /// The carried fields' sums ([`splat_carry`]): four a field a cell, cell-major.
    extra: Vec<AtomicI32>,
    fields: usize,
}

/// No ceiling: every source takes part in the key pass.
pub const NO_CEILING: f32 = f32::MAX;

impl SplatBuffers {
    /// Cleared buffers for `dims`, without a ceiling ([`SplatBuffers::with_ceiling`]).
    pub fn new(dims: Dims) -> Self {
        Self::with_ceiling(dims, NO_CEILING)
    }

    /// Cleared buffers for `dims` whose sources' `ψ` are at most `ceiling` (the inputs'
    /// largest value, where far air is clamped): the sources *at* it write no key, and a
    /// cell without a key counts, in the accumulation pass, as keyed at the ceiling.
    ///
    /// Why: the far air of a level set is one value, its largest (mantaflow's and
    /// OpenVDB's background: two thirds of the 64⁴ droplets' cells), and such a source
    /// can lower no key other sources leave: a cell's key is the lowest `ψ` reaching it,
    /// which is the ceiling exactly where only ceiling sources reach. So the key pass
    /// skips them and the result is the same, bit for bit, for any ceiling no source
    /// exceeds ([`NO_CEILING`] included). One below some sources is not a bound: they
    /// would write no key either, and the cells they reach could accept other sources.
    pub fn with_ceiling(dims: Dims, ceiling: f32) -> Self {
        Self::with_fields(dims, ceiling, 0)
    }

    /// [`SplatBuffers::with_ceiling`] with sums for `fields` carried fields
    /// ([`splat_carry`]).
    pub fn with_fields(dims: Dims, ceiling: f32, fields: usize) -> Self {
        SplatBuffers {
            dims,
            cells: (0..dims.len())
                .into_par_iter()
                .map(|_| Cell::empty())
                .collect(),
            ceiling,
            extra: (0..dims.len() * 4 * fields)
                .into_par_iter()
                .map(|_| AtomicI32::new(0))
                .collect(),
            fields,
        }
    }

    /// The carried fields' count ([`splat_carry`]).
    pub fn fields(&self) -> usize {
        self.fields
    }

    /// The grid.
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// Back to no source.
    pub fn clear(&mut self) {
        self.cells.par_iter_mut().for_each(|c| *c = Cell::empty());
        self.extra
            .par_iter_mut()
            .for_each(|x| *x = AtomicI32::new(0));
    }
}

/// `floor(p)` for `p` in [−2, 2·10⁹], exactly, without the libm call `floor` is on x86-64
/// targets lacking SSE4.1 (a tenth of the splat's time): truncate, then step down where
/// truncation went up (negative non-integers). NaN gives 0, as `floor(NaN) as i64` does.
#[inline(always)]
fn floor_small(p: f32) -> i64 {
    // Without `as i32`'s saturation checks, as in [`fix`]: NaN is selected to 0, and the
    // range is clamped once more (a no-op on the callers' [−2, n + 1]) so that the
    // conversion below is defined for every input.
    let pc = if p.is_nan() {
        0.0
    } else {
        p.clamp(-2.0, 2.0e9)
    };
    // SAFETY: `pc` is finite and in [−2, 2·10⁹], inside i32's range.
    let i = unsafe { pc.to_int_unchecked::<i32>() };
    (i - ((i as f32) > pc) as i32) as i64
}

/// A landing coordinate on an axis of `n` cells, clamped, and its floor: what the taps
/// are made from, and what the far sources are bucketed by ([`far_buckets`] must see the
/// frames the corners will write). Clamped so that the shader's i32 conversion stays in
/// range; no corner of a point beyond [−1, n] is inside either way.
#[inline(always)]
fn clamped_floor(p: f32, n: usize) -> (f32, i64) {
    let p = p.clamp(-2.0, n as f32 + 1.0);
    (p, floor_small(p))
}

/// Key pass: every cell reached by a source keeps the lowest `ψ` among them. `psi` and
/// `u` hold the source frames `f.src..` of an animation of `f.nt` frames, `s` the output
/// frames `f.out..` ([`Frames`]); corners and weights are those of the whole animation's
/// splat, so splatting every source frame whose material can reach an output block gives
/// that block of the whole, bit for bit.
pub fn splat_key(s: &SplatBuffers, psi: &Field4, u: &VecField4, shift: f32, f: Frames) {
    let ceiling = s.ceiling;
    splat_block(s, psi, u, &[], shift, f, Op::Key { ceiling });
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
    let ceiling = s.ceiling;
    let op = Op::Accumulate {
        gain,
        accept,
        ceiling,
    };
    splat_block(s, psi, u, &[], shift, f, op);
}

/// The accumulation pass of a splat that carries several displacement fields at once
/// (the in-between of many takes, [`crate::space`]), over a whole animation: a source `p`
/// lands at `p − land(p)` and adds, to the corners whose key it is within `accept` of,
/// `w` and, in field `k`, `w·(land(p) − carried[k](p))` (`w·land(p)` where `carried[k]`
/// is `None`). Run after a key pass of the same sources landing there ([`splat_key`] with
/// `land`, shift 1), into buffers made with one field per entry of `carried`
/// ([`SplatBuffers::with_fields`]); several calls (several bases' sources) add up.
pub fn splat_carry(
    s: &SplatBuffers,
    psi: &Field4,
    land: &VecField4,
    carried: &[Option<&VecField4>],
    accept: f32,
) {
    assert_eq!(
        carried.len(),
        s.fields,
        "splat_carry: {} carried fields into buffers of {}",
        carried.len(),
        s.fields
    );
    for c in carried.iter().flatten() {
        assert_eq!(c.dims(), land.dims(), "splat_carry: carried field's dims");
    }
    let op = Op::Carry {
        accept,
        ceiling: s.ceiling,
    };
    let f = Frames::whole(psi.dims().nt);
    splat_block(s, psi, land, carried, 1.0, f, op);
}

/// Field `k` of a [`splat_carry`]: each cell's weighted mean, NaN (in every component)
/// where no source landed, as [`splat_resolve`].
pub fn splat_resolve_field(s: &SplatBuffers, k: usize, out: &mut VecField4) {
    assert_eq!(out.dims(), s.dims, "splat_resolve_field: dims");
    assert!(
        k < s.fields,
        "splat_resolve_field: field {k} of {}",
        s.fields
    );
    let nf = s.fields;
    set_cells(out, |i| {
        let w = s.cells[i].weight.load(Relaxed);
        std::array::from_fn(|a| {
            if w > 0 {
                s.extra[(i * nf + k) * 4 + a].load(Relaxed) as f32 / w as f32
            } else {
                f32::NAN
            }
        })
    });
}

/// What a pass does at the corners a source reaches.
#[derive(Clone, Copy, Debug)]
enum Op {
    /// Each corner keeps the lowest key ([`splat_key`]); sources at or above `ceiling`
    /// write none ([`SplatBuffers::with_ceiling`]).
    Key { ceiling: f32 },
    /// The corners whose key (`ceiling` where none) the source is within `accept` of add
    /// `w·gain·u` and `w` ([`splat_accumulate`]).
    Accumulate {
        gain: f32,
        accept: f32,
        ceiling: f32,
    },
    /// [`Op::Accumulate`] at gain 1 into the carried fields' sums ([`splat_carry`]).
    Carry { accept: f32, ceiling: f32 },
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

/// Which sources of a block a sweep takes, by how far they move in t.
#[derive(Clone, Copy, Debug)]
enum Reach {
    /// Every source.
    All,
    /// Those with `|shift·u_t| ≤ c` (the striped sweeps; the others are bucketed,
    /// [`far_buckets`]).
    Near(f32),
}

/// Splats the source block `psi`, `u` (frames `f.src..`) into `s` in pass `op`.
///
/// Why stripes: atomic read-modify-writes (96 a source) made the CPU splat most of the
/// in-between's time at 64⁴. The corners of a source of frame `s` that moves at most `c`
/// frames (`|shift·u_t| ≤ c`) lie in frames `s − c ..= s + c + 1`, so stripes of
/// `2c + 1` source frames two apart write disjoint frames: the even stripes run in
/// parallel, then the odd ones, each cell written by one task at a time with plain loads
/// and stores (`exclusive`). The sources that move farther (a few fast cells) go after
/// them, bucketed by the frame they land in: one landing at frame `L` (floor) writes
/// frames `L` and `L + 1`, so buckets of `2c + 1` landing frames two apart write
/// disjoint frames too, with plain loads and stores (atomics for them were a ninth of
/// the 64⁴ in-between). The sums are integers, so the order changes nothing. Too few
/// stripes (short animations): one parallel pass with atomics. Work is handed out by
/// (t, z) planes of sources.
fn splat_block(
    s: &SplatBuffers,
    psi: &Field4,
    u: &VecField4,
    carried: &[Option<&VecField4>],
    shift: f32,
    f: Frames,
    op: Op,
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
    let sources = Sources {
        psi,
        u,
        carried,
        shift,
        src: f.src,
    };
    let sweep = |planes: &[usize], reach: Reach, exclusive: bool| {
        splat_planes(s, &block, &sources, planes, reach, op, exclusive);
    };
    let nz = ds.nz;
    // Stripes of 2c + 1 frames, at least four a thread.
    let threads = rayon::current_num_threads().max(1);
    let c = ((ds.nt / (4 * threads)).max(3) - 1) / 2;
    let w = 2 * c + 1;
    let stripes = ds.nt.div_ceil(w);
    if f.nt > 1 && stripes >= 4 {
        for color in 0..2 {
            (0..stripes)
                .into_par_iter()
                .filter(|j| j % 2 == color)
                .for_each(|j| {
                    // z before t: the corners of plane (t, z) are those of (t + 1, z)
                    // a frame on, so the stripe's frames at one z share their cells in
                    // the cache where a whole frame (tens of megabytes) between them
                    // did not.
                    let frames = j * w..((j + 1) * w).min(ds.nt);
                    let planes: Vec<usize> = (0..nz)
                        .flat_map(|z| frames.clone().map(move |t| t * nz + z))
                        .collect();
                    sweep(&planes, Reach::Near(c as f32), true);
                });
        }
        let buckets = far_buckets(&sources, c as f32, w, f.nt);
        for color in 0..2 {
            buckets
                .par_iter()
                .enumerate()
                .filter(|(j, _)| j % 2 == color)
                .for_each(|(_, list)| splat_indices(s, &block, &sources, list, op));
        }
        return;
    }
    (0..ds.nt * nz)
        .into_par_iter()
        .for_each(|p| sweep(&[p], Reach::All, false));
}

/// The sources of a block that move more than `c` frames (`!(|shift·u_t| ≤ c)`, NaN
/// included), bucketed by the frame they land in (floor, clamped as the corners clamp it,
/// then into the animation's `nt` frames): bucket `j` holds those landing in frames
/// `j·w .. (j + 1)·w`, and writes frames `j·w ..= (j + 1)·w` only.
fn far_buckets(src: &Sources<'_>, c: f32, w: usize, nt: usize) -> Vec<Vec<usize>> {
    let ds = src.psi.dims();
    let (n3, nb) = (ds.frame_len(), nt.div_ceil(w));
    let ut = src.u.comp(3);
    (0..ds.nt)
        .into_par_iter()
        .fold(
            || vec![Vec::new(); nb],
            |mut acc, t| {
                for i in t * n3..(t + 1) * n3 {
                    if !((src.shift * ut[i]).abs() <= c) {
                        let (_, fl) = clamped_floor(src.landing_t(t, i), nt);
                        acc[fl.clamp(0, nt as i64 - 1) as usize / w].push(i);
                    }
                }
                acc
            },
        )
        .reduce(
            || vec![Vec::new(); nb],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    x.extend(y);
                }
                a
            },
        )
}

/// The sources `list` (indices into the block) splatted in pass `op`, with plain loads
/// and stores: the caller has the frames they write to itself. Compiled as
/// [`splat_planes`].
#[multiversion(targets("x86_64+avx2+avx", "x86_64+sse4.1"))]
fn splat_indices<'a>(
    s: &SplatBuffers,
    block: &OutBlock,
    src: &Sources<'a>,
    list: &[usize],
    op: Op,
) {
    let ds = src.psi.dims();
    for &i in list {
        let (pos, flow) = src.landing(ds.coords(i), i);
        if let Op::Carry { .. } = op {
            carry_source(
                s,
                block,
                pos,
                src.psi.data()[i],
                flow,
                src.carried,
                i,
                op,
                true,
            );
            continue;
        }
        splat_source(&s.cells, block, pos, src.psi.data()[i], flow, op, true);
    }
}

/// A block of sources: level set and flow on frames `src..` of the animation, landing at
/// `p − shift·u(p)`.
struct Sources<'a> {
    psi: &'a Field4,
    u: &'a VecField4,
    /// The fields a [`splat_carry`] pass carries against (empty otherwise).
    carried: &'a [Option<&'a VecField4>],
    shift: f32,
    src: usize,
}

impl Sources<'_> {
    /// Where source `i` (cell `c` of the block) lands, t in the animation's time, and its
    /// flow: one expression for every sweep, so that a source lands on the same bits
    /// whichever pass takes it.
    #[inline(always)]
    fn landing(&self, c: [usize; 4], i: usize) -> ([f32; 4], [f32; 4]) {
        let flow = [0, 1, 2, 3].map(|a| self.u.comp(a)[i]);
        let pos = [0, 1, 2].map(|a| c[a] as f32 - self.shift * flow[a]);
        ([pos[0], pos[1], pos[2], self.landing_t(c[3], i)], flow)
    }

    /// [`Sources::landing`]'s t alone, for source `i` of block frame `t`.
    #[inline(always)]
    fn landing_t(&self, t: usize, i: usize) -> f32 {
        (self.src + t) as f32 - self.shift * self.u.comp(3)[i]
    }
}

/// The sources of (t, z) planes `planes` of a block that `reach` takes, splatted in pass
/// `op`. Compiled also for the wider vector units (multiversion picks one at run time):
/// the 16 corners' weights and fixed-point sums are computed side by side; the
/// operations are the same element-wise ones, so every version gives the same integers.
#[multiversion(targets("x86_64+avx2+avx", "x86_64+sse4.1"))]
fn splat_planes<'a>(
    s: &SplatBuffers,
    block: &OutBlock,
    src: &Sources<'a>,
    planes: &[usize],
    reach: Reach,
    op: Op,
    exclusive: bool,
) {
    let ds = src.psi.dims();
    let (nx, ny, nz) = (ds.nx, ds.ny, ds.nz);
    let ut = src.u.comp(3);
    let psi = src.psi.data();
    for &plane in planes {
        let (t, z) = (plane / nz, plane % nz);
        for y in 0..ny {
            let row = (plane * ny + y) * nx;
            for x in 0..nx {
                let i = row + x;
                let take = match reach {
                    Reach::All => true,
                    Reach::Near(c) => (src.shift * ut[i]).abs() <= c,
                };
                if !take {
                    continue;
                }
                let (pos, flow) = src.landing([x, y, z, t], i);
                if let Op::Carry { .. } = op {
                    carry_source(s, block, pos, psi[i], flow, src.carried, i, op, exclusive);
                    continue;
                }
                splat_source(&s.cells, block, pos, psi[i], flow, op, exclusive);
            }
        }
    }
}

/// One source with level set `v` and flow `flow`, landing at `pos` (t in the animation's
/// time), splatted into the output block in pass `op`.
#[inline(always)]
fn splat_source(
    cells: &[Cell],
    block: &OutBlock,
    pos: [f32; 4],
    v: f32,
    flow: [f32; 4],
    op: Op,
    exclusive: bool,
) {
    if let Op::Key { ceiling } = op {
        if v >= ceiling {
            return;
        }
    }
    let Some((idx, w)) = block.corners(pos) else {
        return;
    };
    // The sources after this one in its row land, where the flow is smooth, on the cells
    // after these: ask for them now, so that their misses overlap this source's work.
    for k in (0..16).step_by(2) {
        prefetch(cells, idx[k] + PREFETCH_AHEAD);
    }
    match op {
        // Carried fields take their own path (carry_source).
        Op::Carry { .. } => {}
        Op::Key { .. } => {
            let key = ordered(v);
            for k in 0..16 {
                if w[k] > 0.0 {
                    min_u32(&cells[idx[k]].key, key, exclusive);
                }
            }
        }
        Op::Accumulate {
            gain,
            accept,
            ceiling,
        } => {
            // All 16 corners' sums first, side by side (a vector loop), then the few
            // scattered adds.
            let mut q = [[0i32; 16]; 5];
            for a in 0..4 {
                let gu = gain * flow[a];
                for k in 0..16 {
                    q[a][k] = fix(w[k] * gu);
                }
            }
            for k in 0..16 {
                q[4][k] = fix(w[k]);
            }
            for k in 0..16 {
                if w[k] > 0.0 {
                    let cell = &cells[idx[k]];
                    let key = cell.key.load(Relaxed);
                    let key = if key == NO_KEY {
                        ceiling
                    } else {
                        unordered(key)
                    };
                    if v <= key + accept {
                        let sums = [q[0][k], q[1][k], q[2][k], q[3][k]];
                        if exclusive {
                            add_exclusive(&cell.acc, &sums);
                        } else {
                            for a in 0..4 {
                                cell.acc[a].fetch_add(sums[a], Relaxed);
                            }
                        }
                        add_i32(&cell.weight, q[4][k], exclusive);
                    }
                }
            }
        }
    }
}

/// One source of a [`splat_carry`] (block index `i`, landing at `pos`, flow `land`): the
/// weight and every carried field's sums of the corners that accept it.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn carry_source(
    s: &SplatBuffers,
    block: &OutBlock,
    pos: [f32; 4],
    v: f32,
    land: [f32; 4],
    carried: &[Option<&VecField4>],
    i: usize,
    op: Op,
    exclusive: bool,
) {
    let Op::Carry { accept, ceiling } = op else {
        return;
    };
    let Some((idx, w)) = block.corners(pos) else {
        return;
    };
    let nf = carried.len();
    let mut qw = [0i32; 16];
    for k in 0..16 {
        qw[k] = fix(w[k]);
    }
    let mut accepted = [false; 16];
    for k in 0..16 {
        if w[k] > 0.0 {
            let cell = &s.cells[idx[k]];
            let key = cell.key.load(Relaxed);
            let key = if key == NO_KEY {
                ceiling
            } else {
                unordered(key)
            };
            if v <= key + accept {
                accepted[k] = true;
                add_i32(&cell.weight, qw[k], exclusive);
            }
        }
    }
    // Four fields at a time: a corner's 16 sums of them are consecutive, so each
    // accepted corner takes 16 products side by side (a vector loop) and, with the cell
    // to itself, one vector add where the scalar adds were 16 (the carry pass of a
    // four-take point was most of its time).
    for (chunk, fields) in carried.chunks(4).enumerate() {
        let m = 4 * fields.len();
        let mut val = [0.0f32; 16];
        for (f, c) in fields.iter().enumerate() {
            for a in 0..4 {
                val[4 * f + a] = match c {
                    None => land[a],
                    Some(c) => land[a] - c.comp(a)[i],
                };
            }
        }
        for k in 0..16 {
            if !accepted[k] {
                continue;
            }
            let mut q = [0i32; 16];
            for j in 0..16 {
                q[j] = fix(w[k] * val[j]);
            }
            let base = (idx[k] * nf + 4 * chunk) * 4;
            let sums = &s.extra[base..base + m];
            if exclusive {
                add_exclusive(sums, &q[..m]);
            } else {
                for (x, &v) in sums.iter().zip(&q[..m]) {
                    x.fetch_add(v, Relaxed);
                }
            }
        }
    }
}

/// `sums[j] += add[j]` (wrapping), with plain loads and stores, for a caller that has the
/// cells of `sums` to itself: no other task reads or writes them until it returns
/// ([`splat_block`]'s stripes and buckets write disjoint frames, and each sweep of them
/// ends before the next begins).
#[inline(always)]
fn add_exclusive(sums: &[AtomicI32], add: &[i32]) {
    debug_assert_eq!(sums.len(), add.len());
    // SAFETY: `AtomicI32` has the size, alignment and bit validity of `i32` and holds it
    // in an `UnsafeCell`, so a pointer from the shared slice may write its elements; the
    // slice made from it covers exactly `sums`' elements; and no other access to them
    // happens while it lives (the caller's exclusivity, above), so it aliases nothing and
    // races with nothing. Afterwards the cells are read through the atomics again, after
    // the join that ends the sweep (a happens-before edge).
    let dst = unsafe { std::slice::from_raw_parts_mut(sums.as_ptr() as *mut i32, sums.len()) };
    if let (Ok(d), Ok(a)) = (
        <&mut [i32; 16]>::try_from(&mut *dst),
        <&[i32; 16]>::try_from(add),
    ) {
        for j in 0..16 {
            d[j] = d[j].wrapping_add(a[j]);
        }
        return;
    }
    if let (Ok(d), Ok(a)) = (
        <&mut [i32; 4]>::try_from(&mut *dst),
        <&[i32; 4]>::try_from(add),
    ) {
        for j in 0..4 {
            d[j] = d[j].wrapping_add(a[j]);
        }
        return;
    }
    for (x, &v) in dst.iter_mut().zip(add) {
        *x = x.wrapping_add(v);
    }
}

/// How many cells ahead of a source's corners [`splat_source`] prefetches.
const PREFETCH_AHEAD: usize = 8;

/// Asks the cache for the line holding `cells[i]`, when there is one: a hint, with no
/// effect on any result.
#[inline(always)]
fn prefetch(cells: &[Cell], i: usize) {
    #[cfg(target_arch = "x86_64")]
    if let Some(c) = cells.get(i) {
        // SAFETY: a prefetch cannot fault and reads nothing into the program (the address
        // is a live element's besides), and SSE, the only feature it needs, is part of
        // the x86-64 baseline.
        unsafe {
            use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
            _mm_prefetch::<_MM_HINT_T0>((c as *const Cell).cast::<i8>());
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (cells, i);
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
    let ceiling = s.ceiling;
    splat_list(s, psi, at, u, shift, f, Op::Key { ceiling });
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
    let ceiling = s.ceiling;
    let op = Op::Accumulate {
        gain,
        accept,
        ceiling,
    };
    splat_list(s, psi, at, u, shift, f, op);
}

/// [`splat_block`] over a list of sources (atomically: listed sources may land anywhere).
fn splat_list(
    s: &SplatBuffers,
    psi: &Field4,
    at: &VecField4,
    u: &VecField4,
    shift: f32,
    f: Frames,
    op: Op,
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
    const CHUNK: usize = 4096;
    (0..dl.len().div_ceil(CHUNK)).into_par_iter().for_each(|c| {
        for i in c * CHUNK..((c + 1) * CHUNK).min(dl.len()) {
            let pos = [0, 1, 2, 3].map(|a| at.comp(a)[i] - shift * u.comp(a)[i]);
            let flow = [0, 1, 2, 3].map(|a| u.comp(a)[i]);
            splat_source(&s.cells, &block, pos, psi.data()[i], flow, op, false);
        }
    });
}

/// The output block of a splat: frames `out..out + nt_out` of an animation whose grid is
/// `whole`, where the corners are found.
struct OutBlock {
    whole: Dims,
    out: usize,
    nt_out: usize,
    first: f32,
    last: f32,
}

/// One axis's two taps around a landing coordinate: offset in the output block, weight,
/// and whether the tap is inside.
type Taps = ([usize; 2], [f32; 2], [bool; 2]);

impl OutBlock {
    fn new(d: Dims, f: Frames) -> Self {
        OutBlock {
            whole: Dims { nt: f.nt, ..d },
            out: f.out,
            nt_out: d.nt,
            first: f.out as f32,
            last: (f.out + d.nt) as f32 - 1.0,
        }
    }

    /// The taps along an axis of `n` cells of the whole grid, inside where they fall in
    /// `lo..hi`, offsets `(c − lo)·stride`. An axis of one cell takes the one cell,
    /// weight 1.
    #[inline(always)]
    fn taps(p: f32, n: usize, lo: usize, hi: usize, stride: usize) -> Taps {
        if n <= 1 {
            return ([0, 0], [1.0, 0.0], [true, true]);
        }
        let (p, fl) = clamped_floor(p, n);
        let f = p - fl as f32;
        let tap = |c: i64| {
            let inside = c >= lo as i64 && c < hi as i64;
            let off = (c.clamp(lo as i64, hi as i64 - 1) - lo as i64) as usize * stride;
            (off, inside)
        };
        let ((o0, in0), (o1, in1)) = (tap(fl), tap(fl + 1));
        ([o0, o1], [1.0 - f, f], [in0, in1])
    }

    /// The 2⁴ corners in the block of a source landing at `pos` (t in the animation's
    /// time): index in the block and quadrilinear weight, `wt·wz·wy·wx` in that order as
    /// the shader multiplies it; a weight that is not > 0 (0, or NaN for a NaN landing)
    /// for a corner outside the grid or the block, which callers skip. None for a source a frame or more outside the block (most sources of a window).
    #[inline(always)]
    fn corners(&self, pos: [f32; 4]) -> Option<([usize; 16], [f32; 16])> {
        let d = self.whole;
        if d.nt > 1 && (pos[3] < self.first - 1.0 || pos[3] > self.last + 1.0) {
            return None;
        }
        let n3 = d.frame_len();
        let (ix, wx, vx) = Self::taps(pos[0], d.nx, 0, d.nx, 1);
        let (iy, wy, vy) = Self::taps(pos[1], d.ny, 0, d.ny, d.nx);
        let (iz, wz, vz) = Self::taps(pos[2], d.nz, 0, d.nz, d.nx * d.ny);
        let (it, wt, vt) = Self::taps(pos[3], d.nt, self.out, self.out + self.nt_out, n3);
        // A tap outside weighs 0, so that its corners' products are 0 (or NaN, for a NaN
        // landing): dropped by the `w > 0` of the callers, as a corner outside must be.
        // The products are built axis by axis, t first, in the shader's order.
        let inside = |w: [f32; 2], v: [bool; 2]| [0, 1].map(|b| if v[b] { w[b] } else { 0.0 });
        let (wx, wy, wz, wt) = (
            inside(wx, vx),
            inside(wy, vy),
            inside(wz, vz),
            inside(wt, vt),
        );
        let wtz: [f32; 4] = std::array::from_fn(|j| wt[j >> 1] * wz[j & 1]);
        let wtzy: [f32; 8] = std::array::from_fn(|j| wtz[j >> 1] * wy[j & 1]);
        let w: [f32; 16] = std::array::from_fn(|k| wtzy[k >> 1] * wx[k & 1]);
        let itz: [usize; 4] = std::array::from_fn(|j| it[j >> 1] + iz[j & 1]);
        let itzy: [usize; 8] = std::array::from_fn(|j| itz[j >> 1] + iy[j & 1]);
        let idx: [usize; 16] = std::array::from_fn(|k| itzy[k >> 1] + ix[k & 1]);
        Some((idx, w))
    }
}

/// The carried flow: each cell's weighted mean, NaN (in every component) where no source
/// landed — the holes [`fill_holes`] fills.
pub fn splat_resolve(s: &SplatBuffers, out: &mut VecField4) {
    assert_eq!(out.dims(), s.dims, "splat_resolve: dims");
    set_cells(out, |i| {
        let cell = &s.cells[i];
        let w = cell.weight.load(Relaxed);
        std::array::from_fn(|a| {
            if w > 0 {
                cell.acc[a].load(Relaxed) as f32 / w as f32
            } else {
                f32::NAN
            }
        })
    });
}

/// Every cell `i` of `out` set to `value(i)`, in parallel, straight into the four
/// components (a vector of the cells' values first was a fresh 16 bytes a cell each
/// call: page faults a tenth of the in-between).
fn set_cells(out: &mut VecField4, value: impl Fn(usize) -> [f32; 4] + Sync + Send) {
    let [ox, oy, oz, ot] = out.comps_mut();
    ox.par_iter_mut()
        .zip(oy.par_iter_mut())
        .zip(oz.par_iter_mut())
        .zip(ot.par_iter_mut())
        .enumerate()
        .for_each(|(i, (((x, y), z), t))| {
            let [vx, vy, vz, vt] = value(i);
            (*x, *y, *z, *t) = (vx, vy, vz, vt);
        });
}

/// The mean of the spatial face neighbours of cell `i` of `src` that are not holes (x, y,
/// z, − before +), or `None` where all are: one hole's value in a filling pass.
#[inline(always)]
fn hole_value(src: &VecField4, i: usize) -> Option<[f32; 4]> {
    let d = src.dims();
    let n = [d.nx, d.ny, d.nz];
    let stride = [1, d.nx, d.nx * d.ny];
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
    (count > 0).then(|| sum.map(|s| s / count as f32))
}

/// One hole-filling pass: a hole (NaN) of `src` takes the mean of its spatial face
/// neighbours that are not holes (x, y, z, − before +; not along t, so that a frame is
/// filled from itself alone and the frame-by-frame path makes the same frames); one with
/// none stays a hole, or takes `fallback` when given (the last pass). Other cells are
/// copied.
pub fn fill_holes(src: &VecField4, fallback: Option<&VecField4>, out: &mut VecField4) {
    assert_eq!(out.dims(), src.dims(), "fill_holes: dims");
    set_cells(out, |i| {
        let here = src.at(i).to_array();
        if !here[0].is_nan() {
            return here;
        }
        hole_value(src, i).unwrap_or_else(|| match fallback {
            Some(f) => f.at(i).to_array(),
            None => [f32::NAN; 4],
        })
    });
}

/// `passes` passes of [`fill_holes`] on `u` in place, the last with `fallback`: the same
/// bits as passing `u` back and forth through a second field, in time and memory that
/// follow the holes rather than the grid (each two-field pass read and wrote every cell,
/// 32 bytes a cell, through a second field of the grid's size, where a few per cent are
/// holes).
pub fn fill_holes_in_place(u: &mut VecField4, passes: usize, fallback: &VecField4) {
    assert_eq!(fallback.dims(), u.dims(), "fill_holes_in_place: dims");
    let mut holes: Vec<usize> = u
        .comp(0)
        .par_iter()
        .enumerate()
        .filter_map(|(i, v)| v.is_nan().then_some(i))
        .collect();
    for pass in 0..passes {
        if holes.is_empty() {
            break;
        }
        let last = pass + 1 == passes;
        // Every hole's value from the field as the pass found it, then written: a pass
        // reads its source whole before any hole changes, as the two-field passes do.
        let values: Vec<[f32; 4]> = holes
            .par_iter()
            .map(|&i| {
                hole_value(u, i).unwrap_or_else(|| {
                    if last {
                        fallback.at(i).to_array()
                    } else {
                        [f32::NAN; 4]
                    }
                })
            })
            .collect();
        for (&i, v) in holes.iter().zip(&values) {
            for (c, &x) in v.iter().enumerate() {
                u.comp_mut(c)[i] = x;
            }
        }
        holes.retain(|&i| u.comp(0)[i].is_nan());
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
            -131072.0,
            131071.99,
            1e12,
            -1e12,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::MAX,
            f32::MIN,
        ] {
            assert_eq!(fix(x), (x * FIX + 0.5).floor() as i32, "fix({x})");
        }
        // Every float around the i32 range's ends, and a sweep of small ones.
        for b in [i32::MIN as f32, 2_147_483_648.0f32] {
            let mut x = b / FIX;
            for _ in 0..64 {
                x = f32::from_bits(x.to_bits() - 1);
            }
            for _ in 0..128 {
                assert_eq!(fix(x), (x * FIX + 0.5).floor() as i32, "fix({x})");
                x = f32::from_bits(x.to_bits() + 1);
            }
        }
        for k in -4000..4000 {
            let x = k as f32 * 1.37e-5;
            assert_eq!(fix(x), (x * FIX + 0.5).floor() as i32, "fix({x})");
        }
        assert_eq!(fix(f32::NAN), 0);
    }

    /// The plain formulation of a source's corners on the whole grid `d` (linear index
    /// and weight, 0 outside), per axis and then per corner: the reference the block's
    /// corners are checked against.
    fn reference_corners(pos: [f32; 4], d: Dims) -> [(usize, f32); 16] {
        let n = [d.nx, d.ny, d.nz, d.nt];
        let stride = [1, d.nx, d.nx * d.ny, d.nx * d.ny * d.nz];
        let mut ax = [[(0usize, 0f32, true); 2]; 4];
        for a in 0..4 {
            if n[a] > 1 {
                let p = pos[a].clamp(-2.0, n[a] as f32 + 1.0);
                let fl = p.floor();
                let f = p - fl;
                for (bit, tap) in ax[a].iter_mut().enumerate() {
                    let c = fl as i64 + bit as i64;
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
            let w = ((wt * wz) * wy) * wx;
            *o = if vx && vy && vz && vt && w > 0.0 {
                (it + iz + iy + ix, w)
            } else {
                (0, 0.0)
            };
        }
        out
    }

    /// The corners of the whole grid's block.
    fn corners(pos: [f32; 4], d: Dims) -> [(usize, f32); 16] {
        let block = OutBlock::new(d, Frames::whole(d.nt));
        match block.corners(pos) {
            Some((idx, w)) => {
                std::array::from_fn(|k| if w[k] > 0.0 { (idx[k], w[k]) } else { (0, 0.0) })
            }
            None => [(0, 0.0); 16],
        }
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

    /// A block's corners are the whole grid's corners that fall in its frames, shifted
    /// to the block's first cell, weights bit for bit: for landings inside, outside, on
    /// cells and NaN, and for blocks at the start, middle and end of the animation.
    #[test]
    fn block_corners_are_the_whole_grids_in_the_block() {
        for d in [
            Dims::new(5, 4, 3, 9),
            Dims::new(6, 1, 3, 7),
            Dims::new(4, 3, 2, 1),
        ] {
            let n3 = d.frame_len();
            let mut seed = 0x9e37_79b9u32;
            let mut rand = move || {
                seed ^= seed << 13;
                seed ^= seed >> 17;
                seed ^= seed << 5;
                seed as f32 / u32::MAX as f32
            };
            let mut positions: Vec<[f32; 4]> = (0..400)
                .map(|_| {
                    let n = [d.nx, d.ny, d.nz, d.nt];
                    std::array::from_fn(|a| (rand() * 1.4 - 0.2) * n[a] as f32)
                })
                .collect();
            positions.push([1.0, 2.0, 1.0, 3.0]);
            positions.push([f32::NAN, 1.0, 1.0, 1.0]);
            positions.push([1.0, 1.0, 1.0, f32::NAN]);
            positions.push([-1.0, -1.0, 0.5, -0.5]);
            let blocks: Vec<(usize, usize)> = if d.nt == 1 {
                vec![(0, 1)]
            } else {
                vec![(0, d.nt), (0, 2), (3, 3), (d.nt - 1, 1)]
            };
            for (out, nt_out) in blocks {
                let f = Frames {
                    src: 0,
                    out,
                    nt: d.nt,
                };
                let block = OutBlock::new(Dims { nt: nt_out, ..d }, f);
                let cells = out * n3..(out + nt_out) * n3;
                for &pos in &positions {
                    let want = reference_corners(pos, d).map(|(c, w)| {
                        if w > 0.0 && cells.contains(&c) {
                            (c - cells.start, w.to_bits())
                        } else {
                            (0, 0)
                        }
                    });
                    let got = match block.corners(pos) {
                        Some((idx, w)) => std::array::from_fn(|k| {
                            if w[k] > 0.0 {
                                (idx[k], w[k].to_bits())
                            } else {
                                (0, 0)
                            }
                        }),
                        None => [(0, 0); 16],
                    };
                    assert_eq!(got, want, "{d}, block {out}+{nt_out}, landing {pos:?}");
                }
            }
        }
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

    /// In-place filling is the two-field passes bit for bit: holes of every size (one
    /// cell, a slab wider than the passes reach, a whole frame), NaN in every component.
    #[test]
    fn filling_in_place_is_the_passes_back_and_forth() {
        let d = Dims::new(13, 9, 7, 3);
        let mut u = VecField4::from_fn(d, |[x, y, z, t]| {
            glam::Vec4::new(
                (x as f32 * 0.37).sin() + y as f32,
                z as f32 - 0.5 * t as f32,
                (x * y) as f32 * 0.01,
                -(t as f32),
            )
        });
        let fallback = VecField4::from_fn(d, |[x, y, z, t]| {
            glam::Vec4::splat((x + 2 * y + 3 * z + 5 * t) as f32 * 0.125)
        });
        for i in 0..d.len() {
            let [x, y, z, t] = d.coords(i);
            let slab = (3..11).contains(&x) && (1..8).contains(&y) && (2..6).contains(&z);
            let speck = (x * 7 + y * 3 + z * 5) % 11 == 0;
            if t == 2 || (t == 1 && slab) || (t == 0 && speck) {
                for c in 0..4 {
                    u.comp_mut(c)[i] = f32::NAN;
                }
            }
        }
        for passes in [1, 2, 4, 9] {
            let mut want = u.clone();
            let mut tmp = VecField4::zeros(d);
            for k in 0..passes {
                let last = k + 1 == passes;
                fill_holes(&want, last.then_some(&fallback), &mut tmp);
                std::mem::swap(&mut want, &mut tmp);
            }
            let mut got = u.clone();
            fill_holes_in_place(&mut got, passes, &fallback);
            for c in 0..4 {
                let (g, w) = (got.comp(c), want.comp(c));
                assert!(
                    g.iter().zip(w).all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{passes} passes, component {c}"
                );
            }
            assert!(got.comp(0).iter().all(|v| !v.is_nan()), "{passes} passes");
        }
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
    /// of a plain sequential splat, on an animation long enough for stripes: with sources
    /// that move a frame or two in t, and with many that move farther than a stripe
    /// (the bucketed pass).
    #[test]
    fn the_striped_splat_is_the_sequential_one() {
        for speed in [1.7, 9.0] {
            striped_against_sequential(speed);
        }
    }

    /// A flow that moves along t by up to `speed` frames, and in space by a few cells.
    fn moving_flow(d: Dims, speed: f32) -> VecField4 {
        VecField4::from_fn(d, |[x, y, z, t]| {
            glam::Vec4::new(
                (y as f32 + t as f32).sin() * 2.0,
                (x as f32 * 0.7).cos(),
                0.3 * z as f32,
                (x as f32 + t as f32 * 0.5).sin() * speed,
            )
        })
    }

    fn striped_against_sequential(speed: f32) {
        let d = Dims::new(5, 4, 3, 24);
        let psi = Field4::from_fn(d, |[x, y, z, t]| {
            (x as f32 * 0.8 + t as f32 * 0.3).sin() * 2.0 + y as f32 * 0.3 - z as f32
        });
        let u = moving_flow(d, speed);
        let (shift, gain, accept) = (0.6, -1.0, 0.8);
        let s = SplatBuffers::new(d);
        splat_key(&s, &psi, &u, shift, Frames::whole(d.nt));
        splat_accumulate(&s, &psi, &u, shift, gain, accept, Frames::whole(d.nt));
        // 24 frames: stripes of 3 or 5 frames (c = 1 or 2, by the thread count), at least
        // 5 of them; |0.6·u_t| reaches 1.02 at speed 1.7 (a few far sources), 5.4 at 9.
        let mut key = vec![NO_KEY; d.len()];
        let mut acc = vec![[0i32; 5]; d.len()];
        for pass in 0..2 {
            for i in 0..d.len() {
                let c = d.coords(i);
                let pos = [0, 1, 2, 3].map(|a| c[a] as f32 - shift * u.comp(a)[i]);
                for (c, w) in reference_corners(pos, d) {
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

    /// Far air at the ceiling writes no key and moves no sum: on the striped and bucketed
    /// sweeps, the atomic one (too few frames for stripes) and the listed sources, a splat
    /// made with the sources' largest value as its ceiling has every sum and weight of one
    /// made without, bit for bit, and its keys but where only ceiling sources reached.
    #[test]
    fn far_air_at_the_ceiling_changes_no_sum() {
        for (nt, speed) in [(24, 1.7), (24, 9.0), (3, 1.7)] {
            let d = Dims::new(5, 4, 3, nt);
            // Capped at 1: a third of the cells are far air, as a clamped level set's.
            let psi = Field4::from_fn(d, |[x, y, z, t]| {
                ((x as f32 * 0.8 + t as f32 * 0.3).sin() * 2.0 + y as f32 * 0.3 - z as f32).min(1.0)
            });
            let u = moving_flow(d, speed);
            let ceiling = psi.max_value();
            assert_eq!(ceiling, 1.0);
            let at = VecField4::from_fn(Dims::new(d.len(), 1, 1, 1), |[i, ..]| {
                let c = d.coords(i);
                glam::Vec4::new(c[0] as f32, c[1] as f32, c[2] as f32, c[3] as f32)
            });
            let flat =
                |f: &Field4| Field4::from_vec(Dims::new(d.len(), 1, 1, 1), f.data().to_vec());
            let (lp, lu) = (
                flat(&psi).unwrap(),
                VecField4::from_components(Dims::new(d.len(), 1, 1, 1), u.comps().clone()).unwrap(),
            );
            for listed in [false, true] {
                let made = |ceiling: f32| {
                    let s = SplatBuffers::with_ceiling(d, ceiling);
                    let f = Frames::whole(d.nt);
                    if listed {
                        splat_key_list(&s, &lp, &at, &lu, 0.6, f);
                        splat_accumulate_list(&s, &lp, &at, &lu, 0.6, -1.0, 0.8, f);
                    } else {
                        splat_key(&s, &psi, &u, 0.6, f);
                        splat_accumulate(&s, &psi, &u, 0.6, -1.0, 0.8, f);
                    }
                    s
                };
                let (with, without) = (made(ceiling), made(NO_CEILING));
                let mut unkeyed = 0;
                for (c, (a, b)) in with.cells.iter().zip(&without.cells).enumerate() {
                    let (ka, kb) = (a.key.load(Relaxed), b.key.load(Relaxed));
                    if ka != kb {
                        assert!(ka == NO_KEY && kb == ordered(ceiling), "key, cell {c}");
                        assert!(b.weight.load(Relaxed) > 0, "cell {c}: no far-air sum");
                        unkeyed += 1;
                    }
                    for k in 0..4 {
                        assert_eq!(a.acc[k].load(Relaxed), b.acc[k].load(Relaxed), "cell {c}");
                    }
                    assert_eq!(a.weight.load(Relaxed), b.weight.load(Relaxed), "cell {c}");
                }
                assert!(
                    unkeyed > 0,
                    "nt {nt}, speed {speed}: no cell only far air reached"
                );
            }
        }
    }
}
