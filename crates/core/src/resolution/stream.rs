//! Applying a deformation frame by frame, on any [`Backend`]: the in-between, `W(A, u)`
//! and its error, for flows solved on any grid of the inputs' domain.
//!
//! The output is made in **blocks of output frames**. A block needs the input frames its
//! lookups and splatted material reach — `max |u_t|` frames around it and one more for
//! the interpolation taps — and the flows of those frames, sampled from the solve grid at
//! full resolution and refined there ([`Refine`]). Each block is uploaded, made by the
//! same kernels as the whole-animation path ([`crate::interpolate::interpolate_block`],
//! [`SamplingOps::warp_frames`](crate::backend::SamplingOps::warp_frames): they work in the animation's time, so a block's frames are
//! those frames of the whole), downloaded and emitted; the frames no later block needs
//! are dropped. Memory: a block and its reach, whatever the length of the animation;
//! with one block for the whole animation this is the in-memory path.
//!
//! Every input is first brought onto the output grid ([`frame_on`]: a copy when the
//! grids agree), so the kernels see one grid; flows are sampled at the output's cells and
//! scaled to them.

use std::collections::BTreeMap;
use std::sync::Arc;

use rayon::prelude::*;

use super::grid::map_axis;
use super::resample::frame_on;
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::field::{Dims, Field4, Frames, VecField4};
use crate::interpolate::{check_alpha, interpolate_block, BlockFlows, Flows, Scheme};
use crate::io::FrameReader;
use crate::kernels::{metric, sample_vec};

/// The band of the per-frame projection, as the registration's own projection uses it.
pub use crate::pipeline::PROJECT_BAND;

/// The full-resolution projection (SPEC §5) a coarse-grid flow gets when it is applied:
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

    /// The most frames, on grid `out`, that a point moved by `shift·u` travels in time,
    /// refinement included.
    fn reach(&self, out: Dims, shift: f32) -> f32 {
        let gain = out.nt as f32 / self.u.dims().nt as f32;
        let m = self.u.comp(3).iter().fold(0.0f32, |m, v| m.max(v.abs())) * gain;
        let r = self.refine.map_or(0.0, |r| r.passes as f32 * r.max_step);
        shift * (m + r)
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
/// later block needs them.
struct Source<'r> {
    reader: &'r mut FrameReader,
    out: Dims,
    /// Resampled frames, when the input's grid is not the output's.
    resampled: BTreeMap<usize, Arc<Vec<f32>>>,
}

impl<'r> Source<'r> {
    fn new(reader: &'r mut FrameReader, out: Dims) -> Self {
        Source {
            reader,
            out,
            resampled: BTreeMap::new(),
        }
    }

    fn frame(&mut self, t: usize) -> Result<Arc<Vec<f32>>> {
        if self.reader.dims() == self.out {
            return self.reader.frame(t);
        }
        if let Some(f) = self.resampled.get(&t) {
            return Ok(f.clone());
        }
        let f = frame_on(self.reader, self.out, t)?;
        self.resampled.insert(t, f.clone());
        Ok(f)
    }

    /// Drops the frames before output frame `first`.
    fn drop_before(&mut self, first: usize) {
        self.resampled.retain(|&t, _| t >= first);
        let s = self.reader.dims();
        let keep = if s == self.out {
            first
        } else {
            map_axis(first, self.out.nt, s.nt).floor().max(0.0) as usize
        };
        self.reader.keep(keep, usize::MAX);
    }

    /// Frames `range` as one field.
    fn block(&mut self, range: std::ops::Range<usize>) -> Result<Field4> {
        let n = self.out.frame_len();
        let mut data = Vec::with_capacity(range.len() * n);
        for t in range.clone() {
            data.extend_from_slice(&self.frame(t)?);
        }
        Field4::from_vec(
            Dims {
                nt: range.len(),
                ..self.out
            },
            data,
        )
    }
}

/// The deformation at the cells of output frame `t` (grid `out`), in the output's cells:
/// `u` sampled quadrilinearly and scaled from its solve grid. A one-frame field.
fn frame_flow(u: &VecField4, out: Dims, t: usize) -> VecField4 {
    let c = u.dims();
    let gain = [0, 1, 2, 3].map(|k| out.as_array()[k] as f32 / c.as_array()[k] as f32);
    let tc = map_axis(t, out.nt, c.nt);
    let mx: Vec<f32> = (0..out.nx).map(|x| map_axis(x, out.nx, c.nx)).collect();
    let my: Vec<f32> = (0..out.ny).map(|y| map_axis(y, out.ny, c.ny)).collect();
    let mz: Vec<f32> = (0..out.nz).map(|z| map_axis(z, out.nz, c.nz)).collect();
    let d = Dims::new(out.nx, out.ny, out.nz, 1);
    let vs: Vec<glam::Vec4> = (0..d.len())
        .into_par_iter()
        .map(|i| {
            let (x, r) = (i % out.nx, i / out.nx);
            let (y, z) = (r % out.ny, r / out.ny);
            glam::Vec4::from_array(gain) * sample_vec(u, [mx[x], my[y], mz[z], tc])
        })
        .collect();
    let comp = |k: usize| vs.iter().map(|v| v[k]).collect::<Vec<f32>>();
    VecField4::from_components(d, [comp(0), comp(1), comp(2), comp(3)])
        .expect("four components of the frame's size")
}

/// The deformation of output frame `t` as applied: [`frame_flow`], refined against
/// `target`'s frame `t` when `ap.refine` is set, on the backend.
fn applied_flow<B: Backend>(
    be: &B,
    src: &mut Source<'_>,
    target: &mut Source<'_>,
    ap: Apply<'_>,
    t: usize,
) -> Result<VecField4> {
    let out = src.out;
    let flow = frame_flow(ap.u, out, t);
    let Some(r) = ap.refine.filter(|r| r.passes > 0) else {
        return Ok(flow);
    };
    let reach = ap.reach(out, 1.0).ceil() as usize + 1;
    let range = t.saturating_sub(reach)..(t + reach + 1).min(out.nt);
    let f = Frames {
        src: range.start,
        out: t,
        nt: out.nt,
    };
    let d = flow.dims();
    let slab = be.upload_scalar_owned(src.block(range)?)?;
    let tgt = be.upload_scalar_owned(Field4::from_vec(d, target.frame(t)?.to_vec())?)?;
    let mut u = be.upload_vector_owned(flow)?;
    let (mut w, mut w_next) = (be.scalar(d)?, be.scalar(d)?);
    let (mut delta, mut next) = (be.vector(d)?, be.vector(d)?);
    be.warp_frames(&slab, &u, 1.0, f, &mut w);
    let mut err = be.error(&w, &tgt);
    for _ in 0..r.passes {
        if err == 0.0 {
            break;
        }
        be.project_step(&w, &tgt, PROJECT_BAND, r.max_step, &mut delta);
        be.compose(&u, &delta, &mut next);
        be.warp_frames(&slab, &next, 1.0, f, &mut w_next);
        let e = be.error(&w_next, &tgt);
        if e >= err {
            break;
        }
        std::mem::swap(&mut u, &mut next);
        std::mem::swap(&mut w, &mut w_next);
        err = e;
    }
    be.download_vector(&u)
}

/// The applied flows of the frames one block needs, by frame, computed once each.
struct FlowCache<'a> {
    ap: Apply<'a>,
    frames: BTreeMap<usize, VecField4>,
}

impl<'a> FlowCache<'a> {
    fn new(ap: Apply<'a>) -> Self {
        FlowCache {
            ap,
            frames: BTreeMap::new(),
        }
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
        self.frames.retain(|&t, _| t >= range.start);
        for t in range.clone() {
            if !self.frames.contains_key(&t) {
                let f = applied_flow(be, src, target, self.ap, t)?;
                self.frames.insert(t, f);
            }
        }
        self.cached(be, src.out, range)
    }

    /// The flows of frames `range`, computed by [`FlowCache::block`] before, one field,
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
                v.extend_from_slice(self.frames[&t].comp(a));
            }
            v
        };
        let u = VecField4::from_components(d, [comp(0), comp(1), comp(2), comp(3)])?;
        be.upload_vector_owned(u)
    }
}

/// The in-between animation of SPEC §7 on grid `out` by `scheme`, block by block:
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
    let refined = ab.refine.is_some() || ba.is_some_and(|ba| ba.refine.is_some());
    let margin = if refined { m.ceil() as usize + 1 } else { 0 };
    let (mut f12, mut f21) = (FlowCache::new(ab), ba.map(FlowCache::new));
    let material = scheme == Scheme::Material;
    let step = blocks.frames(out);
    for t0 in only.clone().step_by(step) {
        if crate::cancel::requested() {
            return Err(Error::Interrupted);
        }
        let t1 = (t0 + step).min(only.end);
        let (s0, s1) = (t0.saturating_sub(k), (t1 + k).min(out.nt));
        sa.drop_before(s0.saturating_sub(margin));
        sb.drop_before(s0.saturating_sub(margin));
        let f = Frames {
            src: s0,
            out: t0,
            nt: out.nt,
        };
        let dims = Dims { nt: t1 - t0, ..out };
        // The material scheme splats the flows of the source frames; the scaled scheme
        // warps along those of the output frames.
        let flows_at = if material { s0..s1 } else { t0..t1 };
        let u12 = f12.block(be, &mut sa, &mut sb, flows_at.clone())?;
        let u21 = match f21.as_mut() {
            Some(c) => Some(c.block(be, &mut sb, &mut sa, flows_at)?),
            None => None,
        };
        let flows = Flows {
            u12: &u12,
            u21: u21.as_ref(),
        };
        let ga = be.upload_scalar_owned(sa.block(s0..s1)?)?;
        let gb = be.upload_scalar_owned(sb.block(s0..s1)?)?;
        let made = if material {
            let fallback = f12.cached(be, out, t0..t1)?;
            let how = BlockFlows::Material {
                at_src: flows,
                fallback: &fallback,
            };
            interpolate_block(be, &ga, &gb, how, alpha, f, dims)?
        } else {
            interpolate_block(be, &ga, &gb, BlockFlows::Scaled(flows), alpha, f, dims)?
        };
        let made = be.download_scalar(&made)?;
        for (k, frame) in made.data().chunks(out.frame_len()).enumerate() {
            emit(t0 + k, frame.to_vec())?;
        }
    }
    Ok(())
}

/// SPEC §6's error of `W(A, u)` against `B`, at `B`'s resolution, block by block.
pub fn error_stream<B: Backend>(
    be: &B,
    a: &mut FrameReader,
    b: &mut FrameReader,
    ap: Apply<'_>,
) -> Result<f64> {
    Ok(measure_stream(be, a, b, ap, Blocks::default())?.error)
}

/// What [`measure_stream`] measures: the SPEC §6 error and the separate-pieces measure.
#[derive(Clone, Debug)]
pub struct Measures {
    /// SPEC §6 error, percent of the domain.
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
    Ok(Measures::of(&be.download_scalar(&w)?, b))
}

/// SPEC §6's error of `W(A, u)` against `B` and how much of `B`'s separate liquid pieces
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
        let ga = be.upload_scalar_owned(sa.block(s0..s1)?)?;
        let u = flows.block(be, &mut sa, &mut sb, t0..t1)?;
        let dims = Dims { nt: t1 - t0, ..out };
        let mut w = be.scalar(dims)?;
        be.warp_frames(&ga, &u, 1.0, f, &mut w);
        let w = be.download_scalar(&w)?;
        for (k, wa) in w.data().chunks(out.frame_len()).enumerate() {
            let fb = sb.frame(t0 + k)?;
            sum += frame_error(wa, &fb, out.nx);
            pieces.push(crate::levelset::pieces::frame_pieces(&fb, wa, out));
        }
    }
    Ok(Measures {
        error: 100.0 * sum / out.len() as f64,
        pieces: crate::levelset::PieceMeasure::from_frames(&pieces),
    })
}

/// One frame's SPEC §6 sum (not yet a percentage).
fn frame_error(a: &[f32], b: &[f32], nx: usize) -> f64 {
    // Row sums in f64, added in row order: deterministic for any thread count.
    let rows: Vec<f64> = a
        .par_chunks(nx)
        .zip(b.par_chunks(nx))
        .map(|(x, y)| x.iter().zip(y).map(|(&p, &q)| metric::h(p, q) as f64).sum())
        .collect();
    rows.iter().sum()
}
