//! Production resolution: solve on a coarse 4D grid, apply at full resolution, frame by
//! frame.
//!
//! A 256³ × 200-frame cache is 3.4 G cells — far more than a 4D solve can hold — so, as
//! the paper's reference implementation does, the deformation is computed on a
//! downsampled space-time grid ([`downsample`]) and applied, upsampled, to the
//! full-resolution inputs ([`warp_frame`], [`interpolate_frames`], [`error_frames`]).
//!
//! **Grids and domains.** Every grid covers the same space-time box; cell centres map
//! between a grid of `n` cells and one of `m` cells on an axis as
//! `x_m = (x_n + 0.5)·m/n − 0.5` (the pyramid's convention, so that solving on a grid of
//! half the size is exactly the pyramid without its finest level). A displacement of `δ`
//! cells on the first is `δ·m/n` cells on the second. Level sets are in cells, so
//! downsampling divides them by the spatial ratio. Two animations are on the *same
//! domain* when their spatial sizes are proportional (a 96³ and a 128³ take of one
//! domain; frame counts may differ: both span the same time) — see [`check_same_domain`].
//!
//! **Streaming.** An output frame `t` needs only the input frames its deformed lookups
//! reach: at most `2·(max |u_t| + 1)` of them around `t`. [`FrameReader`] reads them on
//! demand and [`FrameReader::keep`] drops the rest, so memory is a few full-resolution
//! frames whatever the length of the sequence.

use std::path::Path;

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::field::{Dims, Field4, VecField4};
use crate::io::FrameReader;
use crate::kernels::{self, metric, sample_vec, taps, Stencil};

/// The longest axis a grid given on the command line may have.
pub const MAX_GRID_AXIS: usize = 8192;
/// The most cells a grid may have: the GPU kernels index cells with u32.
pub const MAX_GRID_CELLS: u64 = 1 << 32;

/// Parses a solve grid `XxYxZxT` (e.g. `64x64x64x64`; `×` also accepted).
pub fn parse_grid(s: &str) -> std::result::Result<Dims, String> {
    let parts: Vec<&str> = s.split(['x', 'X', '×']).map(str::trim).collect();
    let bad = || format!("grid {s:?} is not XxYxZxT (four cell counts, e.g. 64x64x64x64)");
    if parts.len() != 4 {
        return Err(bad());
    }
    let mut n = [0usize; 4];
    for (k, p) in parts.iter().enumerate() {
        n[k] = p.parse().map_err(|_| bad())?;
        if n[k] == 0 {
            return Err(format!("grid {s:?} has an empty axis"));
        }
        if n[k] > MAX_GRID_AXIS {
            return Err(format!(
                "grid {s:?}: an axis of {} cells is past the {MAX_GRID_AXIS} l0flow accepts",
                n[k]
            ));
        }
    }
    let cells = n.iter().try_fold(1u64, |a, &v| a.checked_mul(v as u64));
    if !matches!(cells, Some(c) if c <= MAX_GRID_CELLS) {
        return Err(format!(
            "grid {s:?} has more than {MAX_GRID_CELLS} cells (2³²: the indexing limit of the kernels)"
        ));
    }
    Ok(Dims::from_array(n))
}

/// The largest grid of at most `max_cells` cells with the proportions of `full` (every
/// axis scaled by one factor, never above its full size, at least 1).
pub fn grid_for_max_cells(full: Dims, max_cells: usize) -> Dims {
    if full.len() <= max_cells {
        return full;
    }
    let fit = |s: f64| {
        Dims::from_array(
            full.as_array()
                .map(|n| ((n as f64 * s).floor() as usize).clamp(1, n)),
        )
    };
    // The largest factor whose grid fits, by bisection (the rounding makes it stepwise).
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if fit(mid).len() <= max_cells {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    fit(lo)
}

/// Refuses two animations whose spatial sizes are not proportional (to one cell of
/// rounding): they cannot cover the same domain. Frame counts may differ.
pub fn check_same_domain(a: Dims, path_a: &Path, b: Dims, path_b: &Path) -> Result<()> {
    let (fa, fb) = ([a.nx, a.ny, a.nz], [b.nx, b.ny, b.nz]);
    // The ratio of the longest axis (an axis of one cell says nothing).
    let r = (0..3).max_by_key(|&k| fa[k]).unwrap();
    let ratio = fb[r] as f64 / fa[r] as f64;
    for k in 0..3 {
        // b_k predicted from a_k by that ratio, within a cell of rounding on either side.
        let want = fa[k] as f64 * ratio;
        let slack = 1.0 + ratio;
        if (fb[k] as f64 - want).abs() > slack {
            return Err(Error::file(
                path_b,
                format!(
                    "is {}x{}x{} cells but {} is {}x{}x{}: the proportions differ, so they \
                     cannot be the same domain (resample one, or crop both to a common box)",
                    b.nx,
                    b.ny,
                    b.nz,
                    path_a.display(),
                    a.nx,
                    a.ny,
                    a.nz
                ),
            ));
        }
    }
    Ok(())
}

/// The cell-centre map from index `i` on an axis of `from` cells to a coordinate on an
/// axis of `to` cells.
#[inline(always)]
pub fn map_axis(i: usize, from: usize, to: usize) -> f32 {
    ((i as f64 + 0.5) * to as f64 / from as f64 - 0.5) as f32
}

/// Per coarse cell, the fine cells it averages and their weights (summing to 1): the
/// overlap of the cells' intervals where the axis shrinks (a box filter), linear
/// interpolation where it grows.
fn axis_weights(fine: usize, coarse: usize) -> Vec<Vec<(usize, f32)>> {
    (0..coarse)
        .map(|c| {
            if coarse >= fine {
                let (i0, i1, f) = taps(map_axis(c, coarse, fine), fine);
                let mut w = vec![(i0, 1.0 - f)];
                if f > 0.0 && i1 != i0 {
                    w.push((i1, f));
                }
                return w;
            }
            let r = fine as f64 / coarse as f64;
            let (a, b) = (c as f64 * r, (c + 1) as f64 * r);
            let mut w = Vec::new();
            for i in a.floor() as usize..(b.ceil() as usize).min(fine) {
                let overlap = (b.min(i as f64 + 1.0) - a.max(i as f64)).max(0.0);
                if overlap > 0.0 {
                    w.push((i, (overlap / r) as f32));
                }
            }
            w
        })
        .collect()
}

/// The factor that turns a level set in cells of `fine` into one in cells of `coarse`:
/// the inverse of the mean spatial ratio (geometric mean over the axes of more than one
/// cell).
pub fn sdf_scale(fine: Dims, coarse: Dims) -> f32 {
    let mut log = 0.0f64;
    let mut k = 0;
    for (f, c) in [
        (fine.nx, coarse.nx),
        (fine.ny, coarse.ny),
        (fine.nz, coarse.nz),
    ] {
        if f > 1 {
            log += (c as f64 / f as f64).ln();
            k += 1;
        }
    }
    if k == 0 {
        1.0
    } else {
        (log / k as f64).exp() as f32
    }
}

/// One 3D frame filtered from `from` to `to` (spatial axes only), separably.
fn filter_frame(src: &[f32], from: Dims, to: Dims, w: &[Vec<Vec<(usize, f32)>>; 3]) -> Vec<f32> {
    // x: (from.nx → to.nx) on every (y, z) row.
    let mut a = vec![0.0f32; to.nx * from.ny * from.nz];
    a.par_chunks_mut(to.nx).enumerate().for_each(|(row, out)| {
        let s = &src[row * from.nx..(row + 1) * from.nx];
        for (o, ws) in out.iter_mut().zip(&w[0]) {
            *o = ws.iter().map(|&(i, wi)| wi * s[i]).sum();
        }
    });
    // y: on every z plane.
    let mut b = vec![0.0f32; to.nx * to.ny * from.nz];
    b.par_chunks_mut(to.nx * to.ny)
        .enumerate()
        .for_each(|(z, out)| {
            let plane = &a[z * to.nx * from.ny..(z + 1) * to.nx * from.ny];
            for (y, ws) in w[1].iter().enumerate() {
                let o = &mut out[y * to.nx..(y + 1) * to.nx];
                for &(i, wi) in ws {
                    for (ov, &v) in o.iter_mut().zip(&plane[i * to.nx..(i + 1) * to.nx]) {
                        *ov += wi * v;
                    }
                }
            }
        });
    // z.
    let plane = to.nx * to.ny;
    let mut c = vec![0.0f32; plane * to.nz];
    c.par_chunks_mut(plane).enumerate().for_each(|(z, out)| {
        for &(i, wi) in &w[2][z] {
            for (ov, &v) in out.iter_mut().zip(&b[i * plane..(i + 1) * plane]) {
                *ov += wi * v;
            }
        }
    });
    c
}

/// Resamples an animation onto grid `to`, one output frame at a time: a box filter in
/// space and time where an axis shrinks (linear where it grows), level-set values
/// rescaled to the new cells ([`sdf_scale`]). Memory: the input frames one output frame
/// needs (two when halving the frame rate). `emit` receives each frame `(t, values)`.
pub fn resample_frames(
    src: &mut FrameReader,
    to: Dims,
    mut emit: impl FnMut(usize, Vec<f32>) -> Result<()>,
) -> Result<()> {
    let from = src.dims();
    let w = [
        axis_weights(from.nx, to.nx),
        axis_weights(from.ny, to.ny),
        axis_weights(from.nz, to.nz),
    ];
    let scale = sdf_scale(from, to);
    for (tc, ws) in axis_weights(from.nt, to.nt).iter().enumerate() {
        if crate::cancel::requested() {
            return Err(Error::Interrupted);
        }
        src.keep(ws[0].0, ws[ws.len() - 1].0);
        let mut acc = vec![0.0f32; to.frame_len()];
        for &(tf, wi) in ws {
            let small = filter_frame(&src.frame(tf)?, from, to, &w);
            for (a, &v) in acc.iter_mut().zip(&small) {
                *a += wi * scale * v;
            }
        }
        emit(tc, acc)?;
    }
    Ok(())
}

/// [`resample_frames`] into one field: how `register --grid` makes its solve grid.
///
/// ```
/// use l0flow_core::{io::FrameReader, resolution::downsample, Dims, Field4};
/// // A plane x = 4.5 in cells of an 8-cell axis is x = 2 in cells of a 4-cell axis.
/// let fine = Field4::from_fn(Dims::new(8, 2, 2, 4), |[x, ..]| x as f32 - 4.5);
/// let coarse = downsample(&mut FrameReader::from_field(&fine, "fine"), Dims::new(4, 1, 1, 2)).unwrap();
/// assert_eq!(coarse.dims(), Dims::new(4, 1, 1, 2));
/// assert!((coarse.get(2, 0, 0, 0) - 0.0).abs() < 1e-6); // centre of coarse cell 2 is the surface
/// ```
pub fn downsample(src: &mut FrameReader, to: Dims) -> Result<Field4> {
    let mut out = Field4::zeros(to);
    let n = to.frame_len();
    resample_frames(src, to, |t, f| {
        out.data_mut()[t * n..(t + 1) * n].copy_from_slice(&f);
        Ok(())
    })?;
    Ok(out)
}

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
}

/// The deformation at the cells of output frame `t` (grid `out`), in cells of a source
/// grid `s`: `u` sampled quadrilinearly and scaled from its solve grid. A one-frame field.
fn frame_flow(u: &VecField4, s: Dims, out: Dims, t: usize) -> VecField4 {
    let c = u.dims();
    let gain = [0, 1, 2, 3].map(|k| s.as_array()[k] as f32 / c.as_array()[k] as f32);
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

/// Output frame `t` of grid `out` of `W(src, α·flow)`, `flow` being a [`frame_flow`] in
/// `src`'s cells; values rescaled to the output's cells. Reads only the frames the
/// lookups reach and drops the others from `src`'s cache.
fn sample_frame(
    src: &mut FrameReader,
    flow: &VecField4,
    alpha: f32,
    out: Dims,
    t: usize,
) -> Result<Vec<f32>> {
    let s = src.dims();
    let ts = map_axis(t, out.nt, s.nt);
    let mx: Vec<f32> = (0..out.nx).map(|x| map_axis(x, out.nx, s.nx)).collect();
    let my: Vec<f32> = (0..out.ny).map(|y| map_axis(y, out.ny, s.ny)).collect();
    let mz: Vec<f32> = (0..out.nz).map(|z| map_axis(z, out.nz, s.nz)).collect();
    let pos = |i: usize| {
        let (x, r) = (i % out.nx, i / out.nx);
        let (y, z) = (r % out.ny, r / out.ny);
        let v = flow.at(i);
        [
            mx[x] - alpha * v.x,
            my[y] - alpha * v.y,
            mz[z] - alpha * v.z,
            ts - alpha * v.w,
        ]
    };
    let n = out.frame_len();
    let (lo, hi) = (0..n)
        .into_par_iter()
        .map(|i| {
            let (t0, t1, f) = taps(pos(i)[3], s.nt);
            (t0, if f > 0.0 { t1 } else { t0 })
        })
        .reduce(|| (usize::MAX, 0), |a, b| (a.0.min(b.0), a.1.max(b.1)));
    src.keep(lo, hi);
    let frames = (lo..=hi)
        .map(|k| src.frame(k))
        .collect::<Result<Vec<_>>>()?;
    let d3 = Dims::new(s.nx, s.ny, s.nz, 1);
    // Level-set values come in source cells; the output is in its own cells.
    let k = sdf_scale(s, out);
    Ok((0..n)
        .into_par_iter()
        .map(|i| {
            let p = pos(i);
            let st = Stencil::new(d3, [p[0], p[1], p[2], 0.0]);
            let (t0, t1, f) = taps(p[3], s.nt);
            let v0 = st.apply(&frames[t0 - lo]);
            k * if f > 0.0 {
                (1.0 - f) * v0 + f * st.apply(&frames[t1 - lo])
            } else {
                v0
            }
        })
        .collect())
}

/// Output frame `t` of grid `out` of `W(src, α·u)` (SPEC §2) at `src`'s resolution:
/// `u`, solved on its own grid, is sampled quadrilinearly at each output cell and scaled to
/// `src`'s cells; `src` is sampled at the deformed point and its values rescaled to the
/// output's cells. Reads only the frames the lookups reach.
pub fn warp_frame(
    src: &mut FrameReader,
    u: &VecField4,
    alpha: f32,
    out: Dims,
    t: usize,
) -> Result<Vec<f32>> {
    let flow = frame_flow(u, src.dims(), out, t);
    sample_frame(src, &flow, alpha, out, t)
}

/// Frame `t` of `anim` on grid `out` (resampled when the grids differ).
fn frame_on(anim: &mut FrameReader, out: Dims, t: usize) -> Result<Vec<f32>> {
    if anim.dims() == out {
        let f = anim.frame(t)?;
        return Ok(f.to_vec());
    }
    warp_frame(anim, &VecField4::zeros(Dims::new(1, 1, 1, 1)), 0.0, out, t)
}

/// The first frame of an animation of `dims` that output frame `t + 1` of `out` may read.
fn next_frame(t: usize, out: Dims, dims: Dims) -> usize {
    map_axis(t + 1, out.nt, dims.nt).floor().max(0.0) as usize
}

/// `a = (1 − α)·a + α·b`, the two ends of an in-between frame (as `kernels::blend`).
fn blend_frames(a: &mut [f32], b: &[f32], alpha: f32) {
    a.par_iter_mut()
        .zip(b.par_iter())
        .for_each(|(x, &y)| *x = (1.0 - alpha) * *x + alpha * y);
}

fn frame_error(a: &[f32], b: &[f32], nx: usize) -> f64 {
    // Row sums in f64, added in row order: deterministic for any thread count.
    let rows: Vec<f64> = a
        .par_chunks(nx)
        .zip(b.par_chunks(nx))
        .map(|(x, y)| x.iter().zip(y).map(|(&p, &q)| metric::h(p, q) as f64).sum())
        .collect();
    rows.iter().sum()
}

/// The deformation of output frame `t` in `src`'s cells, refined against `target`'s frame
/// when `ap.refine` is set and `src` has the output's spatial grid (the correction is per
/// cell of that grid; otherwise it is skipped).
fn applied_flow(
    src: &mut FrameReader,
    ap: Apply<'_>,
    target: &mut FrameReader,
    out: Dims,
    t: usize,
) -> Result<VecField4> {
    let mut flow = frame_flow(ap.u, src.dims(), out, t);
    let s = src.dims();
    let Some(r) = ap.refine else { return Ok(flow) };
    if (s.nx, s.ny, s.nz) != (out.nx, out.ny, out.nz) || r.passes == 0 {
        return Ok(flow);
    }
    let d = flow.dims();
    let tgt = Field4::from_vec(d, frame_on(target, out, t)?)?;
    let mut w = Field4::from_vec(d, sample_frame(src, &flow, 1.0, out, t)?)?;
    let mut err = frame_error(w.data(), tgt.data(), out.nx);
    let (mut delta, mut next) = (VecField4::zeros(d), VecField4::zeros(d));
    for _ in 0..r.passes {
        if err == 0.0 {
            break;
        }
        kernels::project::project_step(&w, &tgt, 1.5, r.max_step, &mut delta);
        kernels::compose::compose(&flow, &delta, &mut next);
        let w_next = Field4::from_vec(d, sample_frame(src, &next, 1.0, out, t)?)?;
        let e = frame_error(w_next.data(), tgt.data(), out.nx);
        if e >= err {
            break;
        }
        std::mem::swap(&mut flow, &mut next);
        (w, err) = (w_next, e);
    }
    Ok(flow)
}

/// The in-between animation of SPEC §7 on grid `out`, one frame at a time:
/// `(1 − α)·W(A, α·u_ab) + α·W(B, (1 − α)·u_ba)`, or one-way `W(A, α·u_ab)`; each
/// deformation refined against the other animation when asked ([`Refine`]). `emit`
/// receives each frame `(t, values)` as soon as it is computed.
pub fn interpolate_frames(
    a: &mut FrameReader,
    b: &mut FrameReader,
    ab: Apply<'_>,
    ba: Option<Apply<'_>>,
    alpha: f32,
    out: Dims,
    mut emit: impl FnMut(usize, Vec<f32>) -> Result<()>,
) -> Result<()> {
    crate::interpolate::check_alpha(alpha)?;
    for t in 0..out.nt {
        if crate::cancel::requested() {
            return Err(Error::Interrupted);
        }
        let flow = applied_flow(a, ab, b, out, t)?;
        let mut wa = sample_frame(a, &flow, alpha, out, t)?;
        if let Some(ba) = ba {
            let flow = applied_flow(b, ba, a, out, t)?;
            let wb = sample_frame(b, &flow, 1.0 - alpha, out, t)?;
            blend_frames(&mut wa, &wb, alpha);
        } else {
            // B served only as the refinement's target: drop the frames before the next.
            b.keep(next_frame(t, out, b.dims()), usize::MAX);
        }
        emit(t, wa)?;
    }
    Ok(())
}

/// The material-following in-between (SPEC §7, [`crate::interpolate::Scheme::Material`]) on
/// grid `out`, one frame at a time: for output frame `t`, the sources of every frame whose
/// material can land in `t` (as far as the flows' t components reach) are splatted into
/// that frame alone ([`kernels::splat::splat_key_frame`]), with the whole-animation splat's
/// corners and weights, holes filled within the frame, and A (and B, two-way) sampled along
/// the carried flow. A and B must be on `out`'s grid (full-resolution takes of one size; the
/// flows may come from any solve grid). Memory: the flows of the frames in reach, and the
/// input frames the lookups need. `emit` receives each frame `(t, values)`.
pub fn interpolate_frames_material(
    a: &mut FrameReader,
    b: &mut FrameReader,
    ab: Apply<'_>,
    ba: Option<Apply<'_>>,
    alpha: f32,
    out: Dims,
    mut emit: impl FnMut(usize, Vec<f32>) -> Result<()>,
) -> Result<()> {
    use crate::interpolate::{ACCEPT, FILL_PASSES};
    use crate::kernels::splat;
    crate::interpolate::check_alpha(alpha)?;
    if a.dims() != out || b.dims() != out {
        return Err(Error::invalid(format!(
            "the material-following in-between needs A and B on the output grid ({out}); A is {}, B is {}",
            a.dims(),
            b.dims()
        )));
    }
    let d3 = Dims::new(out.nx, out.ny, out.nz, 1);
    // How many frames away a source can be and still land in frame t: its t displacement,
    // in output frames, times the shift, plus the one-frame reach of the corners.
    let reach = |u: &VecField4, shift: f32| {
        let gain = out.nt as f32 / u.dims().nt as f32;
        let m = u.comp(3).iter().fold(0.0f32, |m, v| m.max(v.abs())) * gain;
        (shift * m).ceil() as usize + 1
    };
    let k = reach(ab.u, 1.0 - alpha).max(ba.map_or(0, |ba| reach(ba.u, alpha)));
    let mut flows12: std::collections::BTreeMap<usize, VecField4> = Default::default();
    let mut flows21: std::collections::BTreeMap<usize, VecField4> = Default::default();
    let mut acc = splat::SplatBuffers::new(d3);
    for t in 0..out.nt {
        if crate::cancel::requested() {
            return Err(Error::Interrupted);
        }
        let (lo, hi) = (t.saturating_sub(k), (t + k).min(out.nt - 1));
        flows12.retain(|&s, _| s >= lo);
        flows21.retain(|&s, _| s >= lo);
        for s in lo..=hi {
            if !flows12.contains_key(&s) {
                let f = applied_flow(a, ab, b, out, s)?;
                flows12.insert(s, f);
            }
            if let Some(ba) = ba {
                if !flows21.contains_key(&s) {
                    let f = applied_flow(b, ba, a, out, s)?;
                    flows21.insert(s, f);
                }
            }
        }
        acc.clear();
        for pass in 0..2 {
            for s in lo..=hi {
                let frames = (s, t, out.nt);
                let psi2 = b.frame(s)?;
                let f12 = &flows12[&s];
                if pass == 0 {
                    splat::splat_key_frame(&acc, &psi2, f12, frames, 1.0 - alpha);
                } else {
                    splat::splat_accumulate_frame(
                        &acc,
                        &psi2,
                        f12,
                        frames,
                        1.0 - alpha,
                        1.0,
                        ACCEPT,
                    );
                }
                if ba.is_some() {
                    let psi1 = a.frame(s)?;
                    let f21 = &flows21[&s];
                    if pass == 0 {
                        splat::splat_key_frame(&acc, &psi1, f21, frames, alpha);
                    } else {
                        splat::splat_accumulate_frame(
                            &acc, &psi1, f21, frames, alpha, -1.0, ACCEPT,
                        );
                    }
                }
            }
        }
        let mut ua = VecField4::zeros(d3);
        splat::splat_resolve(&acc, &mut ua);
        let mut tmp = VecField4::zeros(d3);
        for pass in 0..FILL_PASSES {
            let last = pass + 1 == FILL_PASSES;
            splat::fill_holes(&ua, last.then(|| &flows12[&t]), &mut tmp);
            std::mem::swap(&mut ua, &mut tmp);
        }
        let mut wa = sample_frame(a, &ua, alpha, out, t)?;
        if ba.is_some() {
            let wb = sample_frame(b, &ua, alpha - 1.0, out, t)?;
            blend_frames(&mut wa, &wb, alpha);
        }
        emit(t, wa)?;
    }
    Ok(())
}

/// SPEC §6's error of `W(A, u)` against `B`, at `B`'s resolution, one frame at a time.
pub fn error_frames(a: &mut FrameReader, b: &mut FrameReader, ap: Apply<'_>) -> Result<f64> {
    Ok(measure_frames(a, b, ap)?.error)
}

/// What [`measure_frames`] measures: the SPEC §6 error and the separate-pieces measure.
#[derive(Clone, Debug)]
pub struct Measures {
    /// SPEC §6 error, percent of the domain.
    pub error: f64,
    /// `B`'s separate liquid pieces covered by `W(A, u)`.
    pub pieces: crate::levelset::PieceMeasure,
}

/// SPEC §6's error of `W(A, u)` against `B` and how much of `B`'s separate liquid pieces
/// it covers, at `B`'s resolution, one frame at a time.
pub fn measure_frames(a: &mut FrameReader, b: &mut FrameReader, ap: Apply<'_>) -> Result<Measures> {
    let out = b.dims();
    let mut sum = 0.0f64;
    let mut pieces = Vec::with_capacity(out.nt);
    for t in 0..out.nt {
        if crate::cancel::requested() {
            return Err(Error::Interrupted);
        }
        let flow = applied_flow(a, ap, b, out, t)?;
        let wa = sample_frame(a, &flow, 1.0, out, t)?;
        let fb = b.frame(t)?;
        b.keep(next_frame(t, out, b.dims()), usize::MAX);
        sum += frame_error(&wa, &fb, out.nx);
        pieces.push(crate::levelset::pieces::frame_pieces(&fb, &wa, out));
    }
    Ok(Measures {
        error: 100.0 * sum / out.len() as f64,
        pieces: crate::levelset::PieceMeasure::from_frames(&pieces),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::{resample, warp};
    use glam::Vec4;

    fn blob(d: Dims, c: [f32; 4], r: f32) -> Field4 {
        Field4::from_fn(d, |[x, y, z, t]| {
            let p = [x as f32, y as f32, z as f32, t as f32];
            let q: f32 = (0..4).map(|k| (p[k] - c[k]).powi(2)).sum();
            q.sqrt() - r
        })
    }

    #[test]
    fn grids_parse_and_fit() {
        assert_eq!(parse_grid("64x32x16x8").unwrap(), Dims::new(64, 32, 16, 8));
        assert_eq!(parse_grid("8×8×8×8").unwrap(), Dims::cube(8));
        assert!(parse_grid("64x64x64").is_err());
        assert!(parse_grid("64x0x64x64").is_err());
        assert!(parse_grid("100000x1x1x1").unwrap_err().contains("axis"));
        assert!(parse_grid("8192x8192x8192x8192")
            .unwrap_err()
            .contains("cells"));
        let g = grid_for_max_cells(Dims::new(128, 128, 64, 100), 1 << 20);
        assert!(g.len() <= 1 << 20 && g.len() > (1 << 20) * 6 / 10, "{g}");
        assert_eq!(grid_for_max_cells(Dims::cube(16), 1 << 20), Dims::cube(16));
    }

    #[test]
    fn domains_must_be_proportional() {
        let (p, q) = (Path::new("a"), Path::new("b"));
        assert!(
            check_same_domain(Dims::new(128, 128, 64, 10), p, Dims::new(96, 96, 48, 7), q).is_ok()
        );
        assert!(
            check_same_domain(Dims::new(128, 128, 64, 10), p, Dims::new(97, 96, 48, 7), q).is_ok()
        );
        let e = check_same_domain(Dims::new(128, 128, 64, 10), p, Dims::new(96, 96, 96, 7), q);
        assert!(e.unwrap_err().to_string().contains("proportions"));
    }

    #[test]
    fn box_weights_sum_to_one_and_halving_is_the_pyramid_restriction() {
        for (f, c) in [(8, 4), (7, 3), (64, 32), (5, 5), (3, 7), (100, 33)] {
            for ws in axis_weights(f, c) {
                let s: f32 = ws.iter().map(|w| w.1).sum();
                assert!((s - 1.0).abs() < 1e-6, "{f}->{c}: {ws:?}");
            }
        }
        let d = Dims::new(8, 6, 4, 6);
        let a = blob(d, [3.0, 2.5, 1.5, 2.0], 2.0);
        let mut want = Field4::zeros(d.halved());
        resample::restrict(&a, 0.5, &mut want);
        let got = downsample(&mut FrameReader::from_field(&a, "a"), d.halved()).unwrap();
        for (x, y) in got.data().iter().zip(want.data()) {
            assert!((x - y).abs() < 1e-5, "{x} vs {y}");
        }
    }

    #[test]
    fn warp_frame_at_the_same_resolution_is_the_warp() {
        let d = Dims::new(9, 7, 6, 8);
        let a = blob(d, [4.0, 3.0, 2.5, 3.0], 2.5);
        let u = VecField4::from_fn(d, |[x, y, _, t]| {
            Vec4::new(
                0.7 + 0.05 * y as f32,
                -0.4,
                0.3 * (x % 2) as f32,
                1.3 - 0.1 * t as f32,
            )
        });
        let mut want = Field4::zeros(d);
        warp::warp(&a, &u, 0.8, &mut want);
        let mut r = FrameReader::from_field(&a, "a");
        for t in 0..d.nt {
            let got = warp_frame(&mut r, &u, 0.8, d, t).unwrap();
            for (x, y) in got.iter().zip(want.frame(t)) {
                assert!((x - y).abs() < 1e-5, "frame {t}: {x} vs {y}");
            }
        }
    }

    #[test]
    fn a_coarse_flow_applied_at_full_resolution_is_its_prolongation() {
        let fine = Dims::new(10, 8, 6, 8);
        let coarse = fine.halved();
        let a = blob(fine, [4.0, 3.0, 2.5, 3.0], 2.5);
        let u = VecField4::from_fn(coarse, |[x, y, z, t]| {
            Vec4::new(
                0.3 * x as f32 - 0.5,
                0.2 * y as f32,
                -0.1 * z as f32,
                0.25 * t as f32 - 0.3,
            )
        });
        let mut up = VecField4::zeros(fine);
        resample::prolong(&u, &mut up);
        let mut want = Field4::zeros(fine);
        warp::warp(&a, &up, 1.0, &mut want);
        let mut r = FrameReader::from_field(&a, "a");
        for t in 0..fine.nt {
            let got = warp_frame(&mut r, &u, 1.0, fine, t).unwrap();
            for (x, y) in got.iter().zip(want.frame(t)) {
                assert!((x - y).abs() < 1e-4, "frame {t}: {x} vs {y}");
            }
        }
        // And the streamed error equals the in-memory one.
        let b = blob(fine, [5.0, 3.5, 2.0, 3.5], 2.5);
        let e_mem = metric::error(&want, &b);
        let e_stream = error_frames(
            &mut FrameReader::from_field(&a, "a"),
            &mut FrameReader::from_field(&b, "b"),
            Apply::plain(&u),
        )
        .unwrap();
        assert!(
            (e_mem - e_stream).abs() <= 1e-4 * e_mem.max(1e-3),
            "{e_mem} vs {e_stream}"
        );
    }

    #[test]
    fn streaming_holds_a_bounded_number_of_frames_whatever_the_length() {
        // |u_t| ≤ 1.5 frames: a lookup reaches at most floor(t ± 1.5) and the frame after,
        // so each output frame needs at most 4 input frames — for 12 frames as for 48.
        let mut peaks = Vec::new();
        for nt in [12, 48] {
            let d = Dims::new(6, 5, 4, nt);
            let a = blob(d, [2.5, 2.0, 1.5, nt as f32 / 2.0], 2.0);
            let b = blob(d, [3.0, 2.0, 1.5, nt as f32 / 2.0 + 1.0], 2.0);
            let cd = Dims::new(3, 3, 2, nt / 2);
            let u = VecField4::from_fn(cd, |[x, ..]| {
                Vec4::new(0.2, 0.0, 0.0, if x % 2 == 0 { 0.75 } else { -0.75 })
            });
            let (mut ra, mut rb) = (
                FrameReader::from_field(&a, "a"),
                FrameReader::from_field(&b, "b"),
            );
            let mut frames = 0;
            interpolate_frames(
                &mut ra,
                &mut rb,
                Apply::plain(&u),
                Some(Apply::plain(&u)),
                0.5,
                d,
                |t, f| {
                    assert_eq!((t, f.len()), (frames, d.frame_len()));
                    frames += 1;
                    Ok(())
                },
            )
            .unwrap();
            assert_eq!(frames, nt);
            peaks.push((ra.peak_held(), rb.peak_held()));
        }
        assert_eq!(peaks[0], peaks[1], "peak frames held depends on the length");
        assert!(peaks[1].0 <= 4 && peaks[1].1 <= 4, "{peaks:?}");
    }

    #[test]
    fn different_resolutions_of_one_domain_interpolate_onto_the_first() {
        // B is A at 3/4 of the resolution (same domain): at α = 1 with u = 0 the
        // in-between is B resampled onto A's grid, so its surface is A's.
        let da = Dims::new(16, 12, 8, 8);
        let db = Dims::new(12, 9, 6, 6);
        let a = blob(da, [7.5, 5.5, 3.5, 3.5], 3.0);
        let s = 0.75f32;
        let b = Field4::from_fn(db, |[x, y, z, t]| {
            let p = [
                (x as f32 + 0.5) / s - 0.5,
                (y as f32 + 0.5) / s - 0.5,
                (z as f32 + 0.5) / s - 0.5,
                (t as f32 + 0.5) / s - 0.5,
            ];
            let c = [7.5f32, 5.5, 3.5, 3.5];
            s * ((0..4).map(|k| (p[k] - c[k]).powi(2)).sum::<f32>().sqrt() - 3.0)
        });
        let u = VecField4::zeros(Dims::new(8, 6, 4, 4));
        let (mut ra, mut rb) = (
            FrameReader::from_field(&a, "a"),
            FrameReader::from_field(&b, "b"),
        );
        let mut out = Field4::zeros(da);
        let n = da.frame_len();
        interpolate_frames(
            &mut ra,
            &mut rb,
            Apply::plain(&u),
            Some(Apply::plain(&u)),
            1.0,
            da,
            |t, f| {
                out.data_mut()[t * n..(t + 1) * n].copy_from_slice(&f);
                Ok(())
            },
        )
        .unwrap();
        // B's values, rescaled to A's cells, and A's surface agree.
        let e = metric::error(&out, &a);
        assert!(e < 0.5, "{e}");
    }

    #[test]
    fn refinement_at_full_resolution_recovers_what_the_solve_grid_missed() {
        // B is A moved by 0.6 cells in x at full resolution; the coarse flow says 0.25
        // coarse cells (0.5 full cells). The per-frame projection closes most of the gap,
        // and streamed frames stay bounded with it.
        let fine = Dims::new(16, 12, 10, 6);
        let a = blob(fine, [7.0, 5.5, 4.5, 2.5], 3.0);
        let b = blob(fine, [7.6, 5.5, 4.5, 2.5], 3.0);
        let u = VecField4::from_fn(fine.halved(), |_| Vec4::new(0.25, 0.0, 0.0, 0.0));
        let err = |refine| {
            let (mut ra, mut rb) = (
                FrameReader::from_field(&a, "a"),
                FrameReader::from_field(&b, "b"),
            );
            let e = error_frames(&mut ra, &mut rb, Apply { u: &u, refine }).unwrap();
            (e, ra.peak_held().max(rb.peak_held()))
        };
        let (plain, _) = err(None);
        let (refined, held) = err(Some(Refine {
            passes: 3,
            max_step: 0.5,
        }));
        assert!(refined < 0.5 * plain, "plain {plain}, refined {refined}");
        assert!(held <= 3, "{held} frames held");
    }

    #[test]
    fn frame_by_frame_material_in_between_matches_the_whole_animation() {
        use crate::interpolate::{interpolate_with, Scheme};
        use crate::io::FrameReader;
        let d = Dims::new(20, 12, 10, 9);
        let a = blob(d, [6.0, 6.0, 5.0, 4.0], 3.5);
        let b = blob(d, [13.0, 5.5, 5.0, 5.0], 3.5);
        // Piecewise flows with a t component (the window must reach other frames).
        let flow = |psi: &Field4, v: Vec4| {
            VecField4::from_fn(d, |[x, y, z, t]| {
                if psi.get(x, y, z, t) < 1.0 {
                    v
                } else {
                    Vec4::ZERO
                }
            })
        };
        let (u12, u21) = (
            flow(&b, Vec4::new(7.0, -0.5, 0.0, 1.0)),
            flow(&a, Vec4::new(-7.0, 0.5, 0.0, -1.0)),
        );
        for (alpha, two_way) in [(0.5, true), (0.3, false), (0.8, true)] {
            let whole = interpolate_with(
                &crate::cpu::CpuBackend,
                &a,
                &b,
                &u12,
                two_way.then_some(&u21),
                alpha,
                Scheme::Material,
            )
            .unwrap();
            let (mut ra, mut rb) = (
                FrameReader::from_field(&a, "a"),
                FrameReader::from_field(&b, "b"),
            );
            let mut frames = Field4::zeros(d);
            let n = d.frame_len();
            interpolate_frames_material(
                &mut ra,
                &mut rb,
                Apply::plain(&u12),
                two_way.then(|| Apply::plain(&u21)),
                alpha,
                d,
                |t, f| {
                    frames.data_mut()[t * n..(t + 1) * n].copy_from_slice(&f);
                    Ok(())
                },
            )
            .unwrap();
            let worst = whole
                .data()
                .iter()
                .zip(frames.data())
                .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
            assert!(
                worst < 1e-4,
                "α = {alpha}, two-way {two_way}: frames differ by {worst}"
            );
            assert!(whole.data().iter().any(|&v| v < 0.0));
        }
    }
}
