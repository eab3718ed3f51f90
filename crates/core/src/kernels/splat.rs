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
    (x * FIX + 0.5).floor() as i32
}

/// The splat's accumulators over one grid: a key, four flow sums and a weight sum per
/// cell, all integers.
pub struct SplatBuffers {
    dims: Dims,
    key: Vec<AtomicU32>,
    acc: [Vec<AtomicI32>; 4],
    weight: Vec<AtomicI32>,
}

impl SplatBuffers {
    /// Cleared buffers for `dims`.
    pub fn new(dims: Dims) -> Self {
        let n = dims.len();
        let ints = || (0..n).map(|_| AtomicI32::new(0)).collect::<Vec<_>>();
        SplatBuffers {
            dims,
            key: (0..n).map(|_| AtomicU32::new(NO_KEY)).collect(),
            acc: [ints(), ints(), ints(), ints()],
            weight: ints(),
        }
    }

    /// The grid.
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// Back to no source.
    pub fn clear(&mut self) {
        self.key.par_iter_mut().for_each(|k| *k.get_mut() = NO_KEY);
        for a in self.acc.iter_mut().chain(std::iter::once(&mut self.weight)) {
            a.par_iter_mut().for_each(|v| *v.get_mut() = 0);
        }
    }
}

/// The 2⁴ corners a source at `pos` reaches on grid `d`: linear index and weight, corners
/// outside the grid left out (weight 0). Axes of one cell take the one cell, weight 1.
/// The weight is `wt·wz·wy·wx` in that order, as the shader multiplies it.
#[inline(always)]
fn corners(pos: [f32; 4], d: Dims) -> [(usize, f32); 16] {
    let n = [d.nx, d.ny, d.nz, d.nt];
    let mut lo = [0i64; 4];
    let mut f = [0f32; 4];
    for a in 0..4 {
        if n[a] > 1 {
            // Clamped so that the shader's i32 conversion stays in range; no corner of a
            // point beyond [−1, n] is inside either way.
            let p = pos[a].clamp(-2.0, n[a] as f32 + 1.0);
            let fl = p.floor();
            lo[a] = fl as i64;
            f[a] = p - fl;
        }
    }
    let mut out = [(0usize, 0f32); 16];
    for (k, o) in out.iter_mut().enumerate() {
        let mut idx = 0usize;
        let mut w = 1.0f32;
        let mut inside = true;
        // t, then z, y, x: strides from the slowest axis.
        for a in (0..4).rev() {
            let bit = (k >> a) & 1;
            let (c, wa) = if n[a] > 1 {
                (lo[a] + bit as i64, if bit == 1 { f[a] } else { 1.0 - f[a] })
            } else {
                (0, if bit == 1 { 0.0 } else { 1.0 })
            };
            inside &= c >= 0 && c < n[a] as i64;
            w *= wa;
            idx = idx * n[a] + c.clamp(0, n[a] as i64 - 1) as usize;
        }
        *o = if inside && w > 0.0 {
            (idx, w)
        } else {
            (0, 0.0)
        };
    }
    out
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
    for_corners(s, psi, u, shift, f, |c, _w, v, _i| {
        s.key[c].fetch_min(ordered(v), Relaxed);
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
    for_corners(s, psi, u, shift, f, |c, w, v, i| {
        if v <= unordered(s.key[c].load(Relaxed)) + accept {
            for a in 0..4 {
                s.acc[a][c].fetch_add(fix(w * (gain * u.comp(a)[i])), Relaxed);
            }
            s.weight[c].fetch_add(fix(w), Relaxed);
        }
    });
}

/// Calls `f(cell of the output block, weight, ψ, source index)` for every corner in the
/// output block of every source of the source block.
fn for_corners(
    s: &SplatBuffers,
    psi: &Field4,
    u: &VecField4,
    shift: f32,
    f: Frames,
    visit: impl Fn(usize, f32, f32, usize) + Sync,
) {
    let (ds, d) = (psi.dims(), s.dims);
    assert!(
        u.dims() == ds && (ds.nx, ds.ny, ds.nz) == (d.nx, d.ny, d.nz) && f.fits(ds.nt, d.nt),
        "splat: source block {ds} from frame {} into {d} from frame {} of {}",
        f.src,
        f.out,
        f.nt
    );
    // Corners in the animation's grid; the output block is a run of its cells.
    let whole = Dims { nt: f.nt, ..d };
    let n3 = d.frame_len();
    let (lo, hi) = (f.out * n3, (f.out + d.nt) * n3);
    let (first, last) = (f.out as f32, (f.out + d.nt) as f32 - 1.0);
    (0..ds.len()).into_par_iter().for_each(|i| {
        let [x, y, z, t] = ds.coords(i);
        let pos = landing([x, y, z, f.src + t], u, i, shift);
        // A source a frame or more outside the output block has no weighted corner in it
        // (most sources of a window): skip its corners.
        if f.nt > 1 && (pos[3] < first - 1.0 || pos[3] > last + 1.0) {
            return;
        }
        for (c, w) in corners(pos, whole) {
            if w > 0.0 && (lo..hi).contains(&c) {
                visit(c - lo, w, psi.data()[i], i);
            }
        }
    });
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
            let w = s.weight[i].load(Relaxed);
            let v = |a: usize| {
                if w > 0 {
                    s.acc[a][i].load(Relaxed) as f32 / w as f32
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
}
