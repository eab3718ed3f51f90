//! Applying a deformation frame by frame, on any [`Backend`]: the in-between, `W(A, u)`
//! and its error, for flows solved on any grid of the inputs' domain.
//!
//! The output is made in **blocks of output frames**. A block needs the input frames its
//! lookups and splatted material reach — `max |u_t|` frames around it and one more for
//! the interpolation taps — and the flows of those frames, sampled from the solve grid at
//! full resolution and refined there ([`Refine`]), each frame's flow made once. The
//! material splat takes the frames within [`DENSE_REACH`] of the block whole and, from
//! farther frames, only their few sources that move far in time, as a list
//! ([`LevelSetOps::splat_key_list`](crate::backend::LevelSetOps::splat_key_list)); frames
//! made only for those wait as patches; the dense window goes to the splat a frame at a
//! time ([`crate::interpolate::Carry`]). Each block is made by the same kernels as the
//! whole-animation path ([`crate::interpolate::carried_flow`]'s splat,
//! [`SamplingOps::warp_frames`](crate::backend::SamplingOps::warp_frames): they work in
//! the animation's time, so a block's frames are those frames of the whole, bit for bit),
//! downloaded and emitted; the frames no later block needs are dropped. Memory: a block,
//! its dense window and the far-moving sources of its reach, whatever the length of the
//! animation; with one block for the whole animation this is the in-memory path.
//!
//! Every input is first brought onto the output grid ([`frame_on`]: a copy when the
//! grids agree), so the kernels see one grid; flows are sampled at the output's cells and
//! scaled to them.

use std::collections::BTreeMap;
use std::sync::Arc;

use rayon::prelude::*;

use super::grid::map_axis;
use super::resample::frame_on;
use crate::backend::{Backend, Lent};
use crate::error::{Error, Result};
use crate::field::{max_of, Dims, Field4, Frames, VecField4};
use crate::interpolate::{
    check_alpha, interpolate_block, sample_along, BlockFlows, Carry, Dir, Flows, Listed, Pass,
    Scheme,
};
use crate::io::FrameReader;
use crate::kernels::{metric, taps, Stencil};

/// The band of the per-frame projection, as the registration's own projection uses it.
pub use crate::pipeline::PROJECT_BAND;

/// The full-resolution projection (docs/method.md §5) a coarse-grid flow gets when it is applied:
/// per output frame, up to `passes` bounded per-cell corrections of at most `max_step`
/// cells, each kept only if that frame's error against the target fell. It recovers the
/// sub-cell alignment the solve grid could not represent.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Refine {
    /// The most correction passes per frame.
    pub passes: usize,
    /// The largest correction of one pass, in cells of the output grid.
    pub max_step: f32,
}

impl Refine {
    /// The full-resolution refinement a registration solved on `solved` cells records for
    /// its source of `full` cells: none on the source's own grid or without the
    /// projection; else the registration's projection, its passes scaled with the
    /// resolution ratio, since the same physical correction is `ratio` times more
    /// full-resolution cells, each pass moving at most `max_step` cells (measured on the
    /// shared 64⁴ pairs from a 32⁴ solve: 3 passes 0.0449 %, 6 passes 0.0347 %, 12 passes
    /// 0.0331 % on the dam break A→B). At most 16 passes.
    pub fn for_registration(params: &crate::Params, full: Dims, solved: Dims) -> Option<Self> {
        let ratio = 1.0 / super::sdf_scale(full, solved);
        (full != solved && params.project).then(|| Refine {
            passes: ((params.project_iters as f32 * ratio).ceil() as usize)
                .clamp(params.project_iters.min(16), 16),
            max_step: params.project_max_step,
        })
    }
}

/// A deformation as applied at full resolution: `u` on its solve grid and, optionally,
/// the per-frame projection against the animation it maps onto.
#[derive(Clone, Copy, Debug)]
pub struct Apply<'a> {
    /// The deformation on its solve grid, in that grid's cells.
    pub u: &'a VecField4,
    /// The per-frame projection to run at full resolution, if any.
    pub refine: Option<Refine>,
}

impl<'a> Apply<'a> {
    /// `u` as it is, without refinement.
    pub fn plain(u: &'a VecField4) -> Self {
        Apply { u, refine: None }
    }

    /// The most frames, on grid `out`, that a point moved by `shift·u` travels in time.
    /// The refinement does not add to it: its corrections have no t component, and each
    /// compose samples the frame's own flow ([`refined_flow`]).
    fn reach(&self, out: Dims, shift: f32) -> f32 {
        let gain = out.nt as f32 / self.u.dims().nt as f32;
        let m = self.u.comp(3).iter().fold(0.0f32, |m, v| m.max(v.abs())) * gain;
        shift * m
    }

    /// For each output frame `t` of grid `out`, the first frame of the animation `u`
    /// deforms that the refinement of `t`'s flow reads, and of every later frame's: how
    /// many frames of that animation the apply must still hold once frames before `t`
    /// are made. [`frame_flow`] samples two solve-grid frames, so frame `t`'s t
    /// component lies within the extent of those two, scaled.
    fn reads_from(&self, out: Dims) -> Vec<usize> {
        let c = self.u.dims();
        let gain = out.nt as f32 / c.nt as f32;
        let per_frame: Vec<(f32, f32)> = self
            .u
            .comp(3)
            .par_chunks(c.frame_len().max(1))
            .map(|f| {
                f.iter()
                    .fold((0.0f32, 0.0f32), |(lo, hi), &v| (lo.min(v), hi.max(v)))
            })
            .collect();
        // A frame's flow is a weighted sum of these; a thousandth of a frame covers its
        // rounding.
        let slack = 1e-3;
        let mut first: Vec<usize> = (0..out.nt)
            .map(|t| {
                let (i0, i1, _) = taps(map_axis(t, out.nt, c.nt), c.nt);
                let lo = gain * per_frame[i0].0.min(per_frame[i1].0) - slack;
                let hi = gain * per_frame[i0].1.max(per_frame[i1].1) + slack;
                frames_between(t as f32 - hi, t as f32 - lo, out.nt).start
            })
            .collect();
        for t in (0..out.nt.saturating_sub(1)).rev() {
            first[t] = first[t].min(first[t + 1]);
        }
        first
    }
}

/// How many output frames a block holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Blocks {
    /// The longest blocks whose working set stays within this many bytes (at least one
    /// frame; the whole animation when it fits).
    Budget(u64),
    /// This many output frames (at least 1).
    Frames(usize),
}

/// The default working-set budget of a block: 1 GiB.
pub const DEFAULT_BLOCK_BYTES: u64 = 1 << 30;

impl Default for Blocks {
    fn default() -> Self {
        Blocks::Budget(DEFAULT_BLOCK_BYTES)
    }
}

impl Blocks {
    /// Bytes a block holds per cell of its output frames, its reach counted once: the
    /// inputs and flows on the host and on the backend, the splat and the outputs.
    const BYTES_PER_CELL: u64 = 160;

    /// Output frames per block on grid `out`.
    pub fn frames(self, out: Dims) -> usize {
        let n = match self {
            Blocks::Budget(bytes) => {
                let per_frame = (out.frame_len() as u64).max(1) * Self::BYTES_PER_CELL;
                (bytes / per_frame) as usize
            }
            Blocks::Frames(n) => n,
        };
        n.clamp(1, out.nt.max(1))
    }
}

/// An input animation on the output grid, frames read on demand and dropped when no
/// later block needs them, held as one field of consecutive frames: the kernels borrow a
/// block of them from it ([`Source::lend`]) instead of each getting a copy.
///
/// Why one field: a frame's refinement reads 20 to 75 input frames at 128³ (up to
/// 600 MB) and a block's lookups along the carried flow as many of both takes; copied
/// into a fresh block for each, they were 18 % of the in-between's time (paged in and
/// zeroed by the kernel: 523 s → 427 s) and 0.18 GB of its peak (measured 2026-12-15).
struct Source<'r> {
    reader: &'r mut FrameReader,
    out: Dims,
    /// Frames `first..first + window.dims().nt`.
    window: Field4,
    first: usize,
}

impl<'r> Source<'r> {
    fn new(reader: &'r mut FrameReader, out: Dims) -> Self {
        Source {
            reader,
            out,
            window: Self::empty(out),
            first: 0,
        }
    }

    fn empty(out: Dims) -> Field4 {
        Self::frames(out, Vec::new())
    }

    /// The frames held.
    fn held(&self) -> std::ops::Range<usize> {
        self.first..self.first + self.window.dims().nt
    }

    /// Reads frame `t` on the output grid; the reader keeps none of the output grid's
    /// frames (the window holds them), only what resampling reads.
    fn read(&mut self, t: usize) -> Result<Arc<Vec<f32>>> {
        let f = frame_on(self.reader, self.out, t)?;
        if self.reader.dims() == self.out {
            self.reader.forget(t);
        }
        Ok(f)
    }

    /// Makes the window hold frames `range`, and with them every frame between those and
    /// the frames it holds. On a read error it holds what it held.
    fn load(&mut self, range: std::ops::Range<usize>) -> Result<()> {
        let held = self.held();
        if range.is_empty() || (held.start <= range.start && range.end <= held.end) {
            return Ok(());
        }
        let (lo, hi) = if held.is_empty() {
            (range.start, range.end)
        } else {
            (range.start.min(held.start), range.end.max(held.end))
        };
        let n = self.out.frame_len();
        // Frames in front of those held (rare: frames are asked for in order), read first.
        let mut data = Vec::new();
        if held.is_empty() || lo < held.start {
            let front = lo..if held.is_empty() { hi } else { held.start };
            // Sized exactly: a window grown by doubling would hold up to twice its frames.
            data.reserve_exact((hi - lo) * n);
            for t in front {
                data.extend_from_slice(&self.read(t)?);
            }
        }
        if held.is_empty() {
            self.first = lo;
            self.window = Self::frames(self.out, data);
            self.reader.note_held(hi - lo);
            return Ok(());
        }
        let old = std::mem::replace(&mut self.window, Self::empty(self.out)).into_vec();
        let mut data = if data.is_empty() {
            old
        } else {
            data.extend_from_slice(&old);
            data
        };
        let kept = data.len();
        data.reserve_exact((hi - held.end) * n);
        for t in held.end..hi {
            match self.read(t) {
                Ok(f) => data.extend_from_slice(&f),
                Err(e) => {
                    data.truncate(kept);
                    self.first = lo;
                    self.window = Self::frames(self.out, data);
                    return Err(e);
                }
            }
        }
        self.first = lo;
        self.window = Self::frames(self.out, data);
        self.reader.note_held(hi - lo);
        Ok(())
    }

    /// Whole frames of the output grid as a field.
    fn frames(out: Dims, data: Vec<f32>) -> Field4 {
        let nt = data.len() / out.frame_len().max(1);
        Field4::from_vec(Dims { nt, ..out }, data).expect("whole frames")
    }

    /// Frame `t`.
    fn frame(&mut self, t: usize) -> Result<&[f32]> {
        self.load(t..t + 1)?;
        let n = self.out.frame_len();
        let k = t - self.first;
        Ok(&self.window.data()[k * n..(k + 1) * n])
    }

    /// Drops the frames before output frame `first`.
    fn drop_before(&mut self, first: usize) {
        let held = self.held();
        if first > held.start {
            let k = (first - held.start).min(held.len());
            let n = self.out.frame_len();
            let mut data = std::mem::replace(&mut self.window, Self::empty(self.out)).into_vec();
            // The frames left move to the front (one copy of the window a block; its
            // capacity stays for the frames read next).
            data.drain(..k * n);
            self.window = Self::frames(self.out, data);
            self.first = held.start + k;
        }
        let s = self.reader.dims();
        if s != self.out {
            let keep = map_axis(first, self.out.nt, s.nt).floor().max(0.0) as usize;
            self.reader.keep(keep, usize::MAX);
        }
    }

    /// Frames `range` as one field of their own.
    fn block(&mut self, range: std::ops::Range<usize>) -> Result<Field4> {
        assert!(!range.is_empty(), "a block of no frames");
        self.load(range.clone())?;
        let n = self.out.frame_len();
        let k = range.start - self.first;
        Field4::from_vec(
            Dims {
                nt: range.len(),
                ..self.out
            },
            self.window.data()[k * n..(k + range.len()) * n].to_vec(),
        )
    }

    /// Frames `range` on the backend, lent where it can ([`crate::backend::MemoryOps::lend_frames`]), and
    /// the animation frame the lent field begins at (its [`Frames::src`]).
    fn lend<B: Backend>(
        &mut self,
        be: &B,
        range: std::ops::Range<usize>,
    ) -> Result<(Lent<'_, B::Scalar>, usize)> {
        assert!(!range.is_empty(), "lending no frames");
        self.load(range.clone())?;
        let f = self.first;
        let (lent, at) = be.lend_frames(&self.window, range.start - f..range.end - f)?;
        Ok((lent, f + at))
    }
}

/// The deformation at the cells of output frame `t` (grid `out`), in the output's cells:
/// `u` sampled quadrilinearly and scaled from its solve grid. A one-frame field.
///
/// It is [`crate::kernels::sample_vec`] at every cell, bit for bit, with the taps of each
/// axis worked out once ([`Stencil::from_taps`]) and the values written straight into the
/// components (a frame of `Vec4`s was one more 32 MiB block paged in for every frame).
fn frame_flow(u: &VecField4, out: Dims, t: usize) -> VecField4 {
    let c = u.dims();
    let gain = [0, 1, 2, 3].map(|k| out.as_array()[k] as f32 / c.as_array()[k] as f32);
    let axis = |n: usize, nc: usize| -> Vec<(usize, usize, f32)> {
        (0..n).map(|i| taps(map_axis(i, n, nc), nc)).collect()
    };
    let (xt, yt, zt) = (axis(out.nx, c.nx), axis(out.ny, c.ny), axis(out.nz, c.nz));
    let tt = taps(map_axis(t, out.nt, c.nt), c.nt);
    let src = u.comps();
    let src = [&src[0][..], &src[1][..], &src[2][..], &src[3][..]];
    let mut flow = VecField4::zeros(Dims::new(out.nx, out.ny, out.nz, 1));
    let [cx, cy, cz, ct] = flow.comps_mut().each_mut();
    (
        cx.par_chunks_mut(out.nx),
        cy.par_chunks_mut(out.nx),
        cz.par_chunks_mut(out.nx),
        ct.par_chunks_mut(out.nx),
    )
        .into_par_iter()
        .enumerate()
        .for_each(|(r, (ox, oy, oz, ot))| {
            let (y, z) = (yt[r % out.ny], zt[r / out.ny]);
            for (x, &xt) in xt.iter().enumerate() {
                let v = Stencil::from_taps(c, xt, y, z, tt).apply4(src);
                (ox[x], oy[x], oz[x], ot[x]) = (
                    gain[0] * v[0],
                    gain[1] * v[1],
                    gain[2] * v[2],
                    gain[3] * v[3],
                );
            }
        });
    flow
}

/// The deformation of output frame `t` as applied when it is refined: [`frame_flow`]'s
/// `flow` refined ([`Refine`]) against `target`'s frame `t`, on the backend.
fn refined_flow<B: Backend>(
    be: &B,
    src: &mut Source<'_>,
    target: &mut Source<'_>,
    flow: VecField4,
    r: Refine,
    t: usize,
) -> Result<VecField4> {
    let out = src.out;
    // The frames this frame's lookups reach: its own flow's extent in t, which the passes
    // keep. A correction moves the surface within its frame (its t component is 0), and
    // each compose samples this one-frame flow, so every pass's t component is a convex
    // combination of the sampled one's. Most frames reach far fewer frames than the
    // fastest cell of the animation.
    let (lo, hi) = flow
        .comp(3)
        .iter()
        .fold((0.0f32, 0.0f32), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    // W(ψ, u)(p) reads ψ at p − u(p): frames t − hi ..= t − lo.
    let range = frames_between(t as f32 - hi, t as f32 - lo, out.nt);
    let target_frame = target.frame(t)?.to_vec();
    let (slab, first) = src.lend(be, range)?;
    let f = Frames {
        src: first,
        out: t,
        nt: out.nt,
    };
    refine_frame(be, &slab, f, target_frame, flow, r)
}

/// Frame `f.out`'s flow `flow` refined ([`Refine`]) against that frame of the target,
/// `target_frame`, warping the source frames `slab` (frames `f.src..` of `f.nt`).
fn refine_frame<B: Backend>(
    be: &B,
    slab: &B::Scalar,
    f: Frames,
    target_frame: Vec<f32>,
    flow: VecField4,
    r: Refine,
) -> Result<VecField4> {
    let d = flow.dims();
    let tgt = be.upload_scalar_owned(Field4::from_vec(d, target_frame)?)?;
    let mut u = be.upload_vector_owned(flow)?;
    let mut w = be.scalar(d)?;
    let (mut delta, mut next) = (be.vector(d)?, be.vector(d)?);
    be.warp_frames(slab, &u, 1.0, f, &mut w);
    let mut err = be.error(&w, &tgt);
    for _ in 0..r.passes {
        if err == 0.0 {
            break;
        }
        // The step is zero away from the surface, so the composition copies most rows and
        // only the cells it moved are warped again: `w` becomes the warp of `next`.
        be.project_step(&w, &tgt, PROJECT_BAND, r.max_step, &mut delta);
        be.compose(&u, &delta, &mut next);
        be.rewarp_frames(slab, &next, &delta, 1.0, f, &mut w);
        let e = be.error(&w, &tgt);
        if e >= err {
            // `w` is the rejected pass's; nothing reads it after the loop.
            break;
        }
        std::mem::swap(&mut u, &mut next);
        let stalled = e > REFINE_STALL * err;
        err = e;
        if stalled {
            break;
        }
    }
    be.download_vector_owned(u)
}

/// A refinement pass that leaves more than this share of its frame's error is the last,
/// as a registration's finest level stops ([`crate::Params::stop_factor`]'s default).
/// Measured (2026-12-15): the 128³ in-between 742 s → 564 s with its
/// error against the simulated half-way take unchanged (0.3354 %); the error of a 32⁴ solve
/// applied at 64⁴ 0.0397 → 0.0413 % (dam break A→B), 0.0079 → 0.0084 % (droplets A→B).
pub const REFINE_STALL: f64 = 0.95;

/// The frames an interpolating lookup at times `lo ..= hi` (in frames) reads, with a
/// frame to spare either side, within an animation of `nt` frames.
fn frames_between(lo: f32, hi: f32, nt: usize) -> std::ops::Range<usize> {
    let first = (lo.floor() - 1.0).max(0.0) as usize;
    let end = ((hi.ceil() + 2.0).max(1.0) as usize).min(nt);
    first.min(end.saturating_sub(1))..end
}

/// Frames either side of an output block whose sources its splat takes as whole frames
/// (the dense window); farther frames give it only their sources that move more than
/// `DENSE_REACH − 1` frames in time, as a list. Those are few (at 64⁴,
/// 2.7 % of the droplets' cells move more than 8 frames, in the air), while the fastest
/// cell sets how far a block's sources reach (47 frames at 128 frames).
pub const DENSE_REACH: usize = 4;

/// The sources of one direction's splat that move more than `reach − 1` frames in time
/// (`|shift·u_t|`), gathered from each frame as its flow is made: a block takes from here
/// those of frames outside its dense window that land in it. A source outside the window
/// `t0 − reach .. t1 + reach` of block `t0..t1` moves more than `reach` frames to reach
/// it, so none is missed.
///
/// They are held by frame, each frame's list allocated to its size, 24 bytes a source:
/// at 128 frames a fifth of the cells move more than 3 frames and are held from their
/// frame's making (up to the fastest cell's reach ahead of the block) until they land.
/// One list grown by doubling, 32 bytes a source, was 3.2 GB of the peak of a 128³
/// in-between's last 18 frames (heaptrack, measured 2026-12-15); the whole
/// run's peak fell 4.44 → 3.91 GiB.
struct FarSources {
    shift: f32,
    reach: usize,
    /// Frame → its far-moving sources, in cell order.
    frames: BTreeMap<usize, Vec<FarSource>>,
}

/// One far-moving source: its cell in its frame, its ψ and its flow.
struct FarSource {
    cell: u32,
    psi: f32,
    u: [f32; 4],
}

impl FarSources {
    fn new(shift: f32, reach: usize) -> Self {
        FarSources {
            shift,
            reach,
            frames: BTreeMap::new(),
        }
    }

    /// Gathers the far-moving sources of frame `t`: its flow and ψ (the material of the
    /// grid the flow lives on).
    fn gather(&mut self, t: usize, psi: &[f32], flow: &VecField4) {
        let lim = self.reach as f32 - 1.0;
        let c = flow.comps();
        let far = |ut: f32| (self.shift * ut).abs() > lim;
        let n = c[3].iter().filter(|&&ut| far(ut)).count();
        if n == 0 {
            return;
        }
        let mut sources = Vec::with_capacity(n);
        for (i, &ut) in c[3].iter().enumerate() {
            if far(ut) {
                sources.push(FarSource {
                    cell: u32::try_from(i).expect("a frame of fewer than 2³² cells"),
                    psi: psi[i],
                    u: [c[0][i], c[1][i], c[2][i], ut],
                });
            }
        }
        self.frames.insert(t, sources);
    }

    /// The sources of frames outside `dense` that land in or next to output frames
    /// `t0..t1` (grid `out`), as list fields; those landing before `t0 − 2`, which no
    /// later block needs, are dropped.
    fn for_block(
        &mut self,
        t0: usize,
        t1: usize,
        dense: std::ops::Range<usize>,
        out: Dims,
    ) -> Option<(Field4, VecField4, VecField4)> {
        let shift = self.shift;
        let landing = |t: usize, s: &FarSource| t as f32 - shift * s.u[3];
        for (&t, sources) in self.frames.iter_mut() {
            sources.retain(|s| landing(t, s) >= t0 as f32 - 2.0);
            if sources.len() < sources.capacity() / 2 {
                sources.shrink_to_fit();
            }
        }
        self.frames.retain(|_, sources| !sources.is_empty());
        let chosen: Vec<(usize, &FarSource)> = self
            .frames
            .iter()
            .filter(|(t, _)| !dense.contains(t))
            .flat_map(|(&t, sources)| sources.iter().map(move |s| (t, s)))
            .filter(|&(t, s)| landing(t, s) <= t1 as f32 + 1.0)
            .collect();
        if chosen.is_empty() {
            return None;
        }
        let d = Dims::new(chosen.len(), 1, 1, 1);
        let n3 = out.frame_len();
        let psi = chosen.iter().map(|(_, s)| s.psi).collect();
        let at = [0, 1, 2, 3].map(|a| {
            chosen
                .iter()
                .map(|&(t, s)| out.coords(t * n3 + s.cell as usize)[a] as f32)
                .collect::<Vec<f32>>()
        });
        let u = [0, 1, 2, 3].map(|a| chosen.iter().map(|(_, s)| s.u[a]).collect::<Vec<f32>>());
        Some((
            Field4::from_vec(d, psi).expect("one value a source"),
            VecField4::from_components(d, at).expect("four components a source"),
            VecField4::from_components(d, u).expect("four components a source"),
        ))
    }
}

/// A made frame's flow: whole, or as the cells where its refinement changed the flow
/// sampled from the solve grid (bit for bit), which is cheap to sample again. A frame
/// made only to look ahead (its far-moving sources reach earlier blocks) waits as a
/// patch, a few percent of the frame, until a block needs it whole.
enum Held {
    Whole(VecField4),
    Patch {
        cells: Vec<u32>,
        vals: Vec<[f32; 4]>,
    },
}

impl Held {
    /// What `applied` changed in `sampled`.
    fn patch(sampled: &VecField4, applied: &VecField4) -> Self {
        let (s, a) = (sampled.comps(), applied.comps());
        let mut cells = Vec::new();
        let mut vals = Vec::new();
        for i in 0..sampled.dims().len() {
            if (0..4).any(|k| s[k][i].to_bits() != a[k][i].to_bits()) {
                cells.push(i as u32);
                vals.push([a[0][i], a[1][i], a[2][i], a[3][i]]);
            }
        }
        Held::Patch { cells, vals }
    }

    /// The flow whole again, given the frame's sampled flow.
    fn whole(self, mut sampled: VecField4) -> VecField4 {
        match self {
            Held::Whole(f) => f,
            Held::Patch { cells, vals } => {
                let c = sampled.comps_mut();
                for (&i, v) in cells.iter().zip(&vals) {
                    for k in 0..4 {
                        c[k][i as usize] = v[k];
                    }
                }
                sampled
            }
        }
    }
}

/// The applied flows of the frames one block needs, by frame, computed once each; with
/// `far`, the far-moving sources of each frame are gathered as it is made.
struct FlowCache<'a> {
    ap: Apply<'a>,
    frames: BTreeMap<usize, Held>,
    far: Option<FarSources>,
    /// Frames made so far (each once, in one run).
    made: std::ops::Range<usize>,
}

impl<'a> FlowCache<'a> {
    fn new(ap: Apply<'a>) -> Self {
        FlowCache {
            ap,
            frames: BTreeMap::new(),
            far: None,
            made: 0..0,
        }
    }

    /// A cache that gathers the sources moving more than `reach − 1` frames by `shift`.
    fn gathering(ap: Apply<'a>, shift: f32, reach: usize) -> Self {
        FlowCache {
            far: Some(FarSources::new(shift, reach)),
            ..FlowCache::new(ap)
        }
    }

    /// Makes the flows of frames `range` not made yet, drops those before `keep_from`, and
    /// holds those of `whole` whole (the rest as patches); `src` is the animation they
    /// deform, `target` the one they are refined against (and whose ψ is their material).
    fn make<B: Backend>(
        &mut self,
        be: &B,
        src: &mut Source<'_>,
        target: &mut Source<'_>,
        range: std::ops::Range<usize>,
        keep_from: usize,
        whole: std::ops::Range<usize>,
    ) -> Result<()> {
        self.frames.retain(|&t, _| t >= keep_from);
        let out = src.out;
        for t in range {
            if self.made.contains(&t) {
                continue;
            }
            let sampled = frame_flow(self.ap.u, out, t);
            let applied = match self.ap.refine.filter(|r| r.passes > 0) {
                Some(r) => Some(refined_flow(be, src, target, sampled.clone(), r, t)?),
                None => None,
            };
            let flow = applied.as_ref().unwrap_or(&sampled);
            if let Some(far) = self.far.as_mut() {
                far.gather(t, target.frame(t)?, flow);
            }
            self.made = if self.made.is_empty() {
                t..t + 1
            } else {
                self.made.start.min(t)..self.made.end.max(t + 1)
            };
            if t < keep_from {
                continue;
            }
            let held = match applied {
                _ if whole.contains(&t) => Held::Whole(applied.unwrap_or(sampled)),
                Some(a) => Held::patch(&sampled, &a),
                // Unrefined, the flow is its sample: nothing to patch.
                None => Held::Patch {
                    cells: Vec::new(),
                    vals: Vec::new(),
                },
            };
            self.frames.insert(t, held);
        }
        for t in whole {
            if matches!(self.frames.get(&t), Some(Held::Patch { .. })) {
                let held = self.frames.remove(&t).expect("held as a patch");
                let f = held.whole(frame_flow(self.ap.u, out, t));
                self.frames.insert(t, Held::Whole(f));
            }
        }
        Ok(())
    }

    /// The flows of frames `range`, one field, on the backend; `src` is the animation they
    /// deform, `target` the one they are refined against.
    fn block<B: Backend>(
        &mut self,
        be: &B,
        src: &mut Source<'_>,
        target: &mut Source<'_>,
        range: std::ops::Range<usize>,
    ) -> Result<B::Vector> {
        let r = range.clone();
        self.make(be, src, target, r.clone(), r.start, r)?;
        self.cached(be, src.out, range)
    }

    /// The flows of frames `range`, made whole by [`FlowCache::make`] before, one field,
    /// on the backend.
    fn cached<B: Backend>(
        &self,
        be: &B,
        out: Dims,
        range: std::ops::Range<usize>,
    ) -> Result<B::Vector> {
        let d = Dims {
            nt: range.len(),
            ..out
        };
        let comp = |a: usize| {
            let mut v = Vec::with_capacity(d.len());
            for t in range.clone() {
                match &self.frames[&t] {
                    Held::Whole(f) => v.extend_from_slice(f.comp(a)),
                    Held::Patch { .. } => unreachable!("frame {t} is held whole by make"),
                }
            }
            v
        };
        let u = VecField4::from_components(d, [comp(0), comp(1), comp(2), comp(3)])?;
        be.upload_vector_owned(u)
    }
}

/// The in-between animation of docs/method.md §7 on grid `out` by `scheme`, block by block:
/// two-way when `ba` is given; each deformation refined against the other animation when
/// asked ([`Refine`]). `emit` receives each frame `(t, values)` in order, as soon as its
/// block is made.
#[allow(clippy::too_many_arguments)]
pub fn interpolate_stream<B: Backend>(
    be: &B,
    a: &mut FrameReader,
    b: &mut FrameReader,
    ab: Apply<'_>,
    ba: Option<Apply<'_>>,
    alpha: f32,
    scheme: Scheme,
    out: Dims,
    blocks: Blocks,
    emit: impl FnMut(usize, Vec<f32>) -> Result<()>,
) -> Result<()> {
    let all = 0..out.nt;
    interpolate_stream_frames(be, a, b, ab, ba, alpha, scheme, out, blocks, all, emit)
}

/// [`interpolate_stream`] for output frames `only` (0-based, within the animation): those
/// frames of the whole in-between, bit for bit, reading only the input frames they reach —
/// so that jobs on many machines can each make a run of frames.
#[allow(clippy::too_many_arguments)]
pub fn interpolate_stream_frames<B: Backend>(
    be: &B,
    a: &mut FrameReader,
    b: &mut FrameReader,
    ab: Apply<'_>,
    ba: Option<Apply<'_>>,
    alpha: f32,
    scheme: Scheme,
    out: Dims,
    blocks: Blocks,
    only: std::ops::Range<usize>,
    mut emit: impl FnMut(usize, Vec<f32>) -> Result<()>,
) -> Result<()> {
    interpolate_stream_frames_with_flow(
        be,
        a,
        b,
        ab,
        ba,
        alpha,
        scheme,
        out,
        blocks,
        only,
        |t, f, _| emit(t, f),
    )
}

/// [`interpolate_stream_frames`], handing each frame's carried flow u_α too (its x, y, z
/// and t components, on the output grid) with the material scheme (None with the scaled
/// one): what the frame-by-frame whole Blender cache carries the takes' particles along.
#[allow(clippy::too_many_arguments)]
pub fn interpolate_stream_frames_with_flow<B: Backend>(
    be: &B,
    a: &mut FrameReader,
    b: &mut FrameReader,
    ab: Apply<'_>,
    ba: Option<Apply<'_>>,
    alpha: f32,
    scheme: Scheme,
    out: Dims,
    blocks: Blocks,
    only: std::ops::Range<usize>,
    mut emit: impl FnMut(usize, Vec<f32>, Option<[&[f32]; 4]>) -> Result<()>,
) -> Result<()> {
    check_alpha(alpha)?;
    if only.start >= only.end || only.end > out.nt {
        return Err(Error::invalid(format!(
            "output frames {}..{} are not within the {} frames of the in-between",
            only.start + 1,
            only.end,
            out.nt
        )));
    }
    let (mut sa, mut sb) = (Source::new(a, out), Source::new(b, out));
    // How far, in frames, the block's lookups and splatted material reach, and the
    // refinement's lookups from the block's first source frame.
    let m = ab
        .reach(out, 1.0)
        .max(ba.map_or(0.0, |ba| ba.reach(out, 1.0)));
    let k = (alpha.max(1.0 - alpha) * m).ceil() as usize + 1;
    // The first frame of each take that the refinements of frames still to be made read.
    let reads_from = |ap: Option<Apply<'_>>| {
        ap.filter(|ap| ap.refine.is_some_and(|r| r.passes > 0))
            .map(|ap| ap.reads_from(out))
    };
    let (from_a, from_b) = (reads_from(Some(ab)), reads_from(ba));
    let material = scheme == Scheme::Material;
    // The material scheme gathers the far-moving sources of u12 (shift 1 − α) and u21
    // (shift α) as their frames are made.
    let (mut f12, mut f21) = if material {
        (
            FlowCache::gathering(ab, 1.0 - alpha, DENSE_REACH),
            ba.map(|ba| FlowCache::gathering(ba, alpha, DENSE_REACH)),
        )
    } else {
        (FlowCache::new(ab), ba.map(FlowCache::new))
    };
    let step = blocks.frames(out);
    for t0 in only.clone().step_by(step) {
        if crate::cancel::requested() {
            return Err(Error::Interrupted);
        }
        let t1 = (t0 + step).min(only.end);
        let (s0, s1) = (t0.saturating_sub(k), (t1 + k).min(out.nt));
        // The input frames a block reads: from `s0`, and what the refinements of the
        // frames still to be made read (each frame's flow is made once, in order).
        let next = f12.made.end.max(s0);
        let keep = |from: &Option<Vec<usize>>| match from {
            Some(f) if next < out.nt => s0.min(f[next]),
            _ => s0,
        };
        sa.drop_before(keep(&from_a));
        sb.drop_before(keep(&from_b));
        let dims = Dims { nt: t1 - t0, ..out };
        let mut carried = None;
        let made = if material {
            let (made, ua) = material_block(
                be,
                &mut sa,
                &mut sb,
                &mut f12,
                f21.as_mut(),
                alpha,
                t0..t1,
                s0..s1,
            )?;
            carried = Some(ua);
            made
        } else {
            // The scaled scheme warps along the flows of the output frames.
            let f = Frames {
                src: s0,
                out: t0,
                nt: out.nt,
            };
            let u12 = f12.block(be, &mut sa, &mut sb, t0..t1)?;
            let u21 = match f21.as_mut() {
                Some(c) => Some(c.block(be, &mut sb, &mut sa, t0..t1)?),
                None => None,
            };
            let flows = Flows {
                u12: &u12,
                u21: u21.as_ref(),
            };
            let ga = be.upload_scalar_owned(sa.block(s0..s1)?)?;
            let gb = be.upload_scalar_owned(sb.block(s0..s1)?)?;
            interpolate_block(be, &ga, &gb, BlockFlows::Scaled(flows), alpha, f, dims)?
        };
        let made = be.download_scalar_owned(made)?;
        let n = out.frame_len();
        for (k, frame) in made.data().chunks(n).enumerate() {
            let flow = carried
                .as_ref()
                .map(|u: &VecField4| [0, 1, 2, 3].map(|c| &u.comp(c)[k * n..(k + 1) * n]));
            emit(t0 + k, frame.to_vec(), flow)?;
        }
    }
    Ok(())
}

/// The list fields of `l` as [`Listed`] sources.
fn as_listed<S, V>(l: &Option<(S, V, V)>) -> Option<Listed<'_, S, V>> {
    l.as_ref().map(|(psi, at, u)| Listed { psi, at, u })
}

/// One block `block` of the material in-between: the flows of the frames its sources
/// reach (`reach`) made, those of its dense window splatted as frames and the far-moving
/// sources of the others as lists, then both ends sampled along the carried flow from the
/// frames that flow reaches.
#[allow(clippy::too_many_arguments)]
fn material_block<B: Backend>(
    be: &B,
    sa: &mut Source<'_>,
    sb: &mut Source<'_>,
    f12: &mut FlowCache<'_>,
    f21: Option<&mut FlowCache<'_>>,
    alpha: f32,
    block: std::ops::Range<usize>,
    reach: std::ops::Range<usize>,
) -> Result<(B::Scalar, VecField4)> {
    let out = sa.out;
    let two_way = f21.is_some();
    let (t0, t1) = (block.start, block.end);
    // The dense window, within the frames any source of the block can come from.
    let dense = t0.saturating_sub(DENSE_REACH).max(reach.start)
        ..(t1 + DENSE_REACH).min(out.nt).min(reach.end);
    f12.make(be, sa, sb, reach.clone(), dense.start, dense.clone())?;
    // The splat's ceiling (SplatSources::ceiling): the largest level set of its sources,
    // the dense window's frames of B (two-way A's too) and the listed ones, found on the
    // host, where they are.
    let mut ceiling = f32::NEG_INFINITY;
    let mut listed = |c: &mut FlowCache<'_>| -> Result<_> {
        match c
            .far
            .as_mut()
            .and_then(|f| f.for_block(t0, t1, dense.clone(), out))
        {
            Some((p, at, u)) => {
                ceiling = ceiling.max(p.max_value());
                Ok(Some((
                    be.upload_scalar_owned(p)?,
                    be.upload_vector_owned(at)?,
                    be.upload_vector_owned(u)?,
                )))
            }
            None => Ok(None),
        }
    };
    let l12 = listed(f12)?;
    let mut f21 = f21;
    let l21 = match f21.as_deref_mut() {
        Some(c) => {
            c.make(be, sb, sa, reach, dense.start, dense.clone())?;
            listed(c)?
        }
        None => None,
    };
    for t in dense.clone() {
        ceiling = ceiling.max(max_of(sb.frame(t)?));
        if two_way {
            ceiling = ceiling.max(max_of(sa.frame(t)?));
        }
    }
    let fallback = f12.cached(be, out, block.clone())?;
    let f = Frames {
        src: dense.start,
        out: t0,
        nt: out.nt,
    };
    let dims = Dims { nt: t1 - t0, ..out };
    // The dense window goes to the splat a frame at a time (uploaded once for each pass):
    // the backend holds one frame of it, not the window. The price: a one-frame source
    // block is too short for the CPU splat's stripes, so its corners are written with
    // atomics (measured at 128³: 564 s → 580 s, one run each, within this VM's noise).
    let mut carry = Carry::new(be, alpha, f, dims, ceiling)?;
    for pass in [Pass::Key, Pass::Accumulate] {
        for t in dense.clone() {
            let psi = be.upload_scalar_owned(sb.block(t..t + 1)?)?;
            let u = f12.cached(be, out, t..t + 1)?;
            carry.add(be, pass, Dir::U12, &psi, &u, t);
            if let Some(c) = f21.as_deref() {
                let psi = be.upload_scalar_owned(sa.block(t..t + 1)?)?;
                let u = c.cached(be, out, t..t + 1)?;
                carry.add(be, pass, Dir::U21, &psi, &u, t);
            }
        }
        if let Some(l) = as_listed(&l12) {
            carry.add_list(be, pass, Dir::U12, &l);
        }
        if let Some(l) = as_listed(&l21) {
            carry.add_list(be, pass, Dir::U21, &l);
        }
    }
    let ua = carry.finish(be, &fallback)?;
    drop((l12, l21, fallback));
    // The frames the two lookups along u_α reach: ψ1 at q − α·u_α, ψ2 at q + (1 − α)·u_α.
    let ut = be.download_vector(&ua)?;
    let (lo, hi) = ut
        .comp(3)
        .iter()
        .fold((0.0f32, 0.0f32), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let (back, ahead) = (
        (-alpha * hi).min((1.0 - alpha) * lo),
        (-alpha * lo).max((1.0 - alpha) * hi),
    );
    let look = frames_between(t0 as f32 + back, (t1 - 1) as f32 + ahead, out.nt);
    let (ga, a0) = sa.lend(be, look.clone())?;
    let (gb, b0) = sb.lend(be, look)?;
    let (fa, fb) = (Frames { src: a0, ..f }, Frames { src: b0, ..f });
    let made = sample_along(be, &ga, &gb, &ua, two_way, alpha, fa, fb, dims)?;
    Ok((made, ut))
}

/// The error (docs/method.md §6) of `W(A, u)` against `B`, at `B`'s resolution, block by block.
pub fn error_stream<B: Backend>(
    be: &B,
    a: &mut FrameReader,
    b: &mut FrameReader,
    ap: Apply<'_>,
) -> Result<f64> {
    Ok(measure_stream(be, a, b, ap, Blocks::default())?.error)
}

/// What [`measure_stream`] measures: the error (docs/method.md §6) and the separate-pieces measure.
#[derive(Clone, Debug)]
pub struct Measures {
    /// Error (docs/method.md §6), percent of the domain.
    pub error: f64,
    /// `B`'s separate liquid pieces covered by `W(A, u)`.
    pub pieces: crate::levelset::PieceMeasure,
}

impl Measures {
    /// The measures of `a` against `b` on one grid, on the host.
    pub fn of(a: &Field4, b: &Field4) -> Self {
        Measures {
            error: metric::error(a, b),
            pieces: crate::levelset::pieces(a, b),
        }
    }
}

/// [`Measures`] of `W(A, u)` against `B`, all three on one grid: the warp on `be`, the
/// measures on the host (as [`Measures::of`]).
pub fn measure_warped<B: Backend>(
    be: &B,
    a: &Field4,
    b: &Field4,
    u: &VecField4,
) -> Result<Measures> {
    let (ga, gu) = (be.upload_scalar(a)?, be.upload_vector(u)?);
    let mut w = be.scalar(u.dims())?;
    be.warp(&ga, &gu, 1.0, &mut w);
    Ok(Measures::of(&be.download_scalar_owned(w)?, b))
}

/// The error (docs/method.md §6) of `W(A, u)` against `B` and how much of `B`'s separate liquid pieces
/// it covers, at `B`'s resolution, block by block.
pub fn measure_stream<B: Backend>(
    be: &B,
    a: &mut FrameReader,
    b: &mut FrameReader,
    ap: Apply<'_>,
    blocks: Blocks,
) -> Result<Measures> {
    let out = b.dims();
    let (mut sa, mut sb) = (Source::new(a, out), Source::new(b, out));
    let k = ap.reach(out, 1.0).ceil() as usize + 1;
    let mut flows = FlowCache::new(ap);
    let step = blocks.frames(out);
    let mut sum = 0.0f64;
    let mut pieces = Vec::with_capacity(out.nt);
    for t0 in (0..out.nt).step_by(step) {
        if crate::cancel::requested() {
            return Err(Error::Interrupted);
        }
        let t1 = (t0 + step).min(out.nt);
        let (s0, s1) = (t0.saturating_sub(k), (t1 + k).min(out.nt));
        sa.drop_before(s0);
        sb.drop_before(t0);
        let f = Frames {
            src: s0,
            out: t0,
            nt: out.nt,
        };
        let u = flows.block(be, &mut sa, &mut sb, t0..t1)?;
        let (ga, a0) = sa.lend(be, s0..s1)?;
        let dims = Dims { nt: t1 - t0, ..out };
        let mut w = be.scalar(dims)?;
        be.warp_frames(&ga, &u, 1.0, Frames { src: a0, ..f }, &mut w);
        drop(ga);
        let w = be.download_scalar_owned(w)?;
        for (k, wa) in w.data().chunks(out.frame_len()).enumerate() {
            let fb = sb.frame(t0 + k)?;
            sum += frame_error(wa, fb, out.nx);
            pieces.push(crate::levelset::pieces::frame_pieces(fb, wa, out));
        }
    }
    Ok(Measures {
        error: 100.0 * sum / out.len() as f64,
        pieces: crate::levelset::PieceMeasure::from_frames(&pieces),
    })
}

/// One frame's error sum (docs/method.md §6; not yet a percentage).
fn frame_error(a: &[f32], b: &[f32], nx: usize) -> f64 {
    // Row sums in f64, added in row order: deterministic for any thread count.
    let rows: Vec<f64> = a
        .par_chunks(nx)
        .zip(b.par_chunks(nx))
        .map(|(x, y)| x.iter().zip(y).map(|(&p, &q)| metric::h(p, q) as f64).sum())
        .collect();
    rows.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::CpuBackend;
    use glam::Vec4;

    /// A frame that cannot be read fails the load that reaches it and leaves the window
    /// holding what it held.
    #[test]
    fn a_failed_read_leaves_the_window_as_it_was() {
        let d = Dims::new(4, 3, 2, 6);
        let anim = Field4::from_fn(d, |[x, y, z, t]| (x + 10 * y + 100 * z + 1000 * t) as f32);
        let dir = std::env::temp_dir().join(format!("l0flow-window-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let paths = crate::io::anim::write_uni_sequence(&dir, &anim, 1).unwrap();
        std::fs::write(&paths[4], b"not a frame").unwrap();
        let mut r = FrameReader::open(&dir, Default::default()).unwrap();
        let mut s = Source::new(&mut r, d);
        assert_eq!(
            s.block(1..3).unwrap().data(),
            &anim.data()[d.frame_len()..3 * d.frame_len()]
        );
        let e = s.block(2..6).unwrap_err().to_string();
        assert!(e.contains("0005"), "{e}");
        assert_eq!(s.held(), 1..3, "what it held before the failed load");
        assert_eq!(s.frame(3).unwrap(), anim.frame(3));
        assert_eq!(s.frame(1).unwrap(), anim.frame(1));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The frames the apply keeps for the refinements still to come cover every frame
    /// those refinements read, and are fewer than the fastest cell's reach would keep.
    #[test]
    fn the_frames_kept_cover_what_later_refinements_read() {
        let c = Dims::new(4, 3, 3, 8);
        // Slow everywhere but one fast cell in solve frame 2, moving 3 frames back.
        let u = VecField4::from_fn(c, |[x, y, z, t]| {
            let ut = if (x, y, z, t) == (1, 1, 1, 2) {
                -3.0
            } else {
                0.3 * ((x + 2 * y + 3 * z + 5 * t) as f32 * 0.7).sin()
            };
            Vec4::new(0.1, 0.0, 0.0, ut)
        });
        let ap = Apply {
            u: &u,
            refine: Some(Refine {
                passes: 2,
                max_step: 0.5,
            }),
        };
        for out in [
            Dims::new(8, 5, 6, 16),
            Dims::new(4, 3, 3, 8),
            Dims::new(5, 4, 3, 5),
        ] {
            let from = ap.reads_from(out);
            let actual: Vec<usize> = (0..out.nt)
                .map(|t| {
                    let f = frame_flow(&u, out, t);
                    let (lo, hi) = f
                        .comp(3)
                        .iter()
                        .fold((0.0f32, 0.0f32), |(lo, hi), &v| (lo.min(v), hi.max(v)));
                    frames_between(t as f32 - hi, t as f32 - lo, out.nt).start
                })
                .collect();
            for t in 0..out.nt {
                let need = actual[t..].iter().min().unwrap();
                assert!(
                    from[t] <= *need,
                    "{out}: frame {t} keeps from {}, reads {need}",
                    from[t]
                );
            }
            // After the fast cell's frames, the bound follows the slow cells (0.6 frames at
            // most at 16 frames, read with a frame to spare), not the fast cell's 6 frames.
            let last = out.nt - 1;
            assert!(from[last] + 1 >= actual[last], "{out}");
            if out.nt == 16 {
                assert!(from[last] >= last - 2, "{out}: {from:?}");
            }
        }
    }

    /// A frame's flow is the solve grid's flow sampled at the frame's cells and scaled,
    /// bit for bit as the per-cell stencil gives it, on grids finer and coarser in each axis.
    #[test]
    fn a_frame_flow_is_the_quadrilinear_sample() {
        use crate::kernels::sample_vec;
        let map = map_axis;
        let c = Dims::new(5, 4, 3, 6);
        let u = VecField4::from_fn(c, |[x, y, z, t]| {
            let v = (x * 7 + y * 13 + z * 29 + t * 31) as f32;
            Vec4::new(
                (v * 0.37).sin(),
                (v * 0.11).cos(),
                0.5 - (v * 0.05).sin(),
                v * 0.01,
            )
        });
        for out in [Dims::new(11, 7, 6, 13), Dims::new(3, 8, 2, 4)] {
            let gain = [0, 1, 2, 3].map(|k| out.as_array()[k] as f32 / c.as_array()[k] as f32);
            for t in [0, 1, out.nt / 2, out.nt - 1] {
                let f = frame_flow(&u, out, t);
                for i in 0..out.frame_len() {
                    let (x, r) = (i % out.nx, i / out.nx);
                    let (y, z) = (r % out.ny, r / out.ny);
                    let p = [
                        map(x, out.nx, c.nx),
                        map(y, out.ny, c.ny),
                        map(z, out.nz, c.nz),
                        map(t, out.nt, c.nt),
                    ];
                    let want = Vec4::from_array(gain) * sample_vec(&u, p);
                    assert_eq!(
                        f.at(i).to_array().map(f32::to_bits),
                        want.to_array().map(f32::to_bits),
                        "{out}, frame {t}, cell {i}"
                    );
                }
            }
        }
    }

    /// A source's window holds the frames asked for and those between, in any order of
    /// asking, each frame the animation's; lending it on the CPU is the window itself.
    #[test]
    fn a_source_window_holds_consecutive_frames() {
        let d = Dims::new(3, 2, 2, 12);
        let anim = Field4::from_fn(d, |[x, y, z, t]| (x + 10 * y + 100 * z + 1000 * t) as f32);
        let mut r = FrameReader::from_field(&anim, "a");
        let mut s = Source::new(&mut r, d);
        assert!(s.held().is_empty());
        assert_eq!(s.frame(5).unwrap(), anim.frame(5));
        assert_eq!(s.held(), 5..6);
        let b = s.block(7..9).unwrap();
        assert_eq!(b.data(), [anim.frame(7), anim.frame(8)].concat());
        assert_eq!(s.held(), 5..9);
        // Asked for earlier frames, it reads them in front of those it holds.
        assert_eq!(s.frame(2).unwrap(), anim.frame(2));
        assert_eq!(s.held(), 2..9);
        let (lent, first) = s.lend(&CpuBackend, 3..4).unwrap();
        assert_eq!((first, lent.dims().nt), (2, 7));
        assert_eq!(lent.frame(1), anim.frame(3));
        s.drop_before(6);
        assert_eq!(s.held(), 6..9);
        assert_eq!(s.frame(6).unwrap(), anim.frame(6));
        s.drop_before(11);
        assert!(s.held().is_empty());
        assert_eq!(s.frame(11).unwrap(), anim.frame(11));
        assert_eq!(s.held(), 11..12);
        drop(s);
        // The reader counts the window's frames as held.
        assert_eq!(r.peak_held(), 7);
    }

    /// The refinement reads only the frames its frame's flow reaches, and gives what it
    /// gives reading the whole animation, for flows moving either way in time.
    #[test]
    fn refinement_reads_the_frames_its_flow_reaches() {
        let d = Dims::new(10, 6, 5, 20);
        let blob = |c: f32| {
            Field4::from_fn(d, |[x, y, z, t]| {
                let p = [x as f32 - 5.0, y as f32 - 3.0, z as f32 - 2.5, t as f32 - c];
                p.iter().map(|v| v * v).sum::<f32>().sqrt() - 3.0
            })
        };
        let (a, b) = (blob(8.0), blob(11.0));
        let r = Refine {
            passes: 3,
            max_step: 0.5,
        };
        for ut in [4.0f32, -5.5, 0.25] {
            let u = VecField4::from_fn(d, |[x, ..]| Vec4::new(0.3, 0.0, 0.0, ut + 0.1 * x as f32));
            let (mut ra, mut rb) = (
                FrameReader::from_field(&a, "a"),
                FrameReader::from_field(&b, "b"),
            );
            let (mut sa, mut sb) = (Source::new(&mut ra, d), Source::new(&mut rb, d));
            for t in [0, 7, 12, 19] {
                let flow = frame_flow(&u, d, t);
                let got = refined_flow(&CpuBackend, &mut sa, &mut sb, flow, r, t).unwrap();
                let whole = refine_frame(
                    &CpuBackend,
                    &a,
                    Frames {
                        src: 0,
                        out: t,
                        nt: d.nt,
                    },
                    sb.frame(t).unwrap().to_vec(),
                    frame_flow(&u, d, t),
                    r,
                )
                .unwrap();
                for k in 0..4 {
                    assert_eq!(got.comp(k), whole.comp(k), "u_t {ut}, frame {t}, comp {k}");
                }
            }
        }
    }
}
