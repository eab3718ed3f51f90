//! Keeping each drop's volume: an in-between's separate pieces (its drops) should hold the
//! weighted volume of the takes' drops, as its frames hold the weighted volume of the
//! takes' liquid ([`super::volume`]).
//!
//! Why: a frame's volume is mostly its pool, so keeping it leaves a drop that blending has
//! made small as it is (a drop at two places in two takes blends to a smaller one where
//! they overlap). Measured on the droplets parameter space at 32³ (docs/spaces.md): the
//! in-betweens' drops held 85 % of the simulated drops' volume with the frames' volumes
//! kept, and 78–85 % of the simulated drops' cells.
//!
//! A frame's **drops** are its 3D connected components of `ψ < 0` (face neighbours) but the
//! largest, of at least [`MIN_DROP_CELLS`] cells. A drop's **region** is the drop and the
//! cells within [`REACH`] steps (face neighbours) of it that are nearer to it than to any
//! other liquid, and its **volume** is the region's sub-cell volume
//! (`Σ clamp(½ − ψ, 0, 1)`, as [`super::volume::volume_of`]), so a drop and its surface's
//! partial cells count as they do in the frame's volume.
//!
//! Drops are matched by rank of volume: at a frame where a take of weight has `m` drops
//! and so has the in-between, drop `j` (the `j`-th largest) should hold `Σ_i w_i V_ij`. A
//! take with another count there (its drop landed a frame or two earlier, or has not
//! broken off yet) lends its drops' volumes from its nearest frame with `m` of them, at
//! most [`NEAREST_FRAMES`] away: a drop in flight keeps its volume. Where a take has no
//! such frame, or the in-between has another count, nothing is changed. A drop
//! is kept by one offset of its region's level set (`ψ − c`, at most [`DROP_MAX_SHIFT`]
//! cells), so its shape is kept and nothing outside its region moves; a drop already
//! within half a cell's worth of its target is left as it is. Frame by frame, so the
//! frame-by-frame path makes the same frames as the whole-animation one.

use std::collections::VecDeque;

use rayon::prelude::*;

use crate::field::{Dims, Field4};

/// The smallest piece counted as a drop, in cells (the separate-pieces measure's smallest
/// class, docs/method.md §6): smaller pieces are spray, matched by nothing.
pub const MIN_DROP_CELLS: usize = 8;

/// How far a drop's region reaches beyond the drop, in face steps: past the surface's
/// partial cells, and past the largest offset, so that an offset moves the surface
/// inside the region only.
pub const REACH: u32 = 3;

/// The largest offset a drop is kept by, in cells: a drop short of a fifth of its volume
/// (radius 3) needs about a quarter of a cell.
pub const DROP_MAX_SHIFT: f32 = 1.0;

const NONE: u32 = u32::MAX;

/// One frame's liquid pieces and the regions around them.
struct Regions {
    /// Each cell's piece (liquid) or nearest piece within [`REACH`] steps, else `NONE`.
    owner: Vec<u32>,
    /// The drops' piece ids, largest volume first.
    drops: Vec<u32>,
    /// Each drop's volume, in `drops`' order.
    volumes: Vec<f64>,
}

/// Labels the face-connected components of `ψ < 0` in one frame (`nx·ny·nz` values, x
/// fastest): each cell's component (`NONE` for air) and each component's cell count.
pub(crate) fn label_liquid(frame: &[f32], d: Dims) -> (Vec<u32>, Vec<u32>) {
    let n = d.nx * d.ny * d.nz;
    assert_eq!(frame.len(), n, "label_liquid: frame size");
    let mut label = vec![NONE; n];
    let mut cells: Vec<u32> = Vec::new();
    let mut stack = Vec::new();
    for start in 0..n {
        if label[start] != NONE || !(frame[start] < 0.0) {
            continue;
        }
        let id = cells.len() as u32;
        let mut count = 0u32;
        label[start] = id;
        stack.push(start);
        while let Some(i) = stack.pop() {
            count += 1;
            for j in face_neighbours(i, d) {
                if label[j] == NONE && frame[j] < 0.0 {
                    label[j] = id;
                    stack.push(j);
                }
            }
        }
        cells.push(count);
    }
    (label, cells)
}

/// The face neighbours of cell `i` of a frame of `d` (x, y, z; − before +).
fn face_neighbours(i: usize, d: Dims) -> impl Iterator<Item = usize> {
    let (sy, sz) = (d.nx, d.nx * d.ny);
    let (x, y, z) = (i % d.nx, (i / d.nx) % d.ny, i / sz);
    [
        (x > 0).then(|| i - 1),
        (x + 1 < d.nx).then(|| i + 1),
        (y > 0).then(|| i - sy),
        (y + 1 < d.ny).then(|| i + sy),
        (z > 0).then(|| i - sz),
        (z + 1 < d.nz).then(|| i + sz),
    ]
    .into_iter()
    .flatten()
}

/// Sub-cell liquid of a cell at `ψ − c`.
#[inline]
fn liquid(v: f32, c: f32) -> f64 {
    (0.5 - (v - c)).clamp(0.0, 1.0) as f64
}

impl Regions {
    fn of(frame: &[f32], d: Dims) -> Self {
        let (mut owner, cells) = label_liquid(frame, d);
        let Some(pool) = (0..cells.len()).max_by_key(|&k| (cells[k], usize::MAX - k)) else {
            return Regions {
                owner,
                drops: Vec::new(),
                volumes: Vec::new(),
            };
        };
        let is_drop = |k: usize| k != pool && cells[k] as usize >= MIN_DROP_CELLS;
        if !(0..cells.len()).any(is_drop) {
            // Most frames of a take have no drop (before it forms, after it lands).
            return Regions {
                owner,
                drops: Vec::new(),
                volumes: Vec::new(),
            };
        }
        // Every piece grows into the air around it, one step a round: a cell goes to the
        // piece that reaches it first (the first of the queue on a tie: deterministic).
        // Only liquid cells with air beside them start: an inner cell reaches no air
        // before them, so leaving it out changes no owner, and the pool's inside is most
        // of a frame's liquid.
        let mut queue: VecDeque<(usize, u32)> = (0..owner.len())
            .filter(|&i| owner[i] != NONE && face_neighbours(i, d).any(|j| owner[j] == NONE))
            .map(|i| (i, 0))
            .collect();
        while let Some((i, step)) = queue.pop_front() {
            if step == REACH {
                continue;
            }
            let id = owner[i];
            for j in face_neighbours(i, d) {
                if owner[j] == NONE {
                    owner[j] = id;
                    queue.push_back((j, step + 1));
                }
            }
        }
        let mut volume = vec![0.0f64; cells.len()];
        for (i, &o) in owner.iter().enumerate() {
            if o != NONE {
                volume[o as usize] += liquid(frame[i], 0.0);
            }
        }
        let mut drops: Vec<u32> = (0..cells.len())
            .filter(|&k| is_drop(k))
            .map(|k| k as u32)
            .collect();
        drops.sort_by(|&a, &b| {
            volume[b as usize]
                .total_cmp(&volume[a as usize])
                .then(a.cmp(&b))
        });
        let volumes = drops.iter().map(|&k| volume[k as usize]).collect();
        Regions {
            owner,
            drops,
            volumes,
        }
    }
}

/// The volumes of one frame's drops, largest first (`nx·ny·nz` values, x fastest; `d`'s
/// `nt` is not read).
pub fn drop_volumes(frame: &[f32], d: Dims) -> Vec<f64> {
    Regions::of(frame, d).volumes
}

/// [`drop_volumes`] of every frame.
pub fn frame_drop_volumes(psi: &Field4) -> Vec<Vec<f64>> {
    let d = psi.dims();
    (0..d.nt)
        .into_par_iter()
        .map(|t| drop_volumes(psi.frame(t), d))
        .collect()
}

/// How many frames away a take's drops may be read when at a frame it has not as many as
/// the heaviest take (its drop has landed a frame or two earlier, or not yet broken
/// off): a drop in flight keeps its volume, so its last frames apart say what it held.
pub const NEAREST_FRAMES: usize = 3;

/// The drops' volumes an in-between at weights `w` may be kept at, per frame, given each
/// take's [`frame_drop_volumes`]: for each count `m` of drops a take of weight has at
/// that frame, `Σ_i w_i V_ij` for the `j`-th largest drop, where a take with another count
/// lends the volumes of its nearest frame (within [`NEAREST_FRAMES`]) with `m` drops; a
/// count some take has no such frame for gives nothing. [`keep_drop_volumes_frame`] uses
/// the one with the in-between's own count. Takes of weight 0 are not read.
pub fn blended_drop_volumes(takes: &[&[Vec<f64>]], w: &[f32]) -> Vec<Vec<Vec<f64>>> {
    assert_eq!(
        takes.len(),
        w.len(),
        "blended_drop_volumes: one weight a take"
    );
    let live: Vec<usize> = (0..w.len()).filter(|&i| w[i] > 0.0).collect();
    let Some(&first) = live.first() else {
        return Vec::new();
    };
    let total: f64 = live.iter().map(|&i| w[i] as f64).sum();
    // Take i's drops at frame t, or at its nearest frame with m of them (earlier first).
    let drops_near = |i: usize, t: usize, m: usize| -> Option<&Vec<f64>> {
        let at = |f: usize| takes[i].get(f).filter(|v| v.len() == m);
        at(t).or_else(|| {
            (1..=NEAREST_FRAMES).find_map(|k| t.checked_sub(k).and_then(at).or_else(|| at(t + k)))
        })
    };
    (0..takes[first].len())
        .map(|t| {
            let mut counts: Vec<usize> = live
                .iter()
                .filter_map(|&i| takes[i].get(t).map(Vec::len))
                .filter(|&m| m > 0)
                .collect();
            counts.sort_unstable();
            counts.dedup();
            counts
                .into_iter()
                .filter_map(|m| {
                    let per_take: Vec<&Vec<f64>> = live
                        .iter()
                        .map(|&i| drops_near(i, t, m))
                        .collect::<Option<_>>()?;
                    Some(
                        (0..m)
                            .map(|j| {
                                live.iter()
                                    .zip(&per_take)
                                    .map(|(&i, v)| w[i] as f64 * v[j])
                                    .sum::<f64>()
                                    / total
                            })
                            .collect(),
                    )
                })
                .collect()
        })
        .collect()
}

/// Keeps one frame's drops at the one of `targets` (each largest first,
/// [`blended_drop_volumes`]) with as many volumes as the frame has drops; returns each
/// drop's offset (empty when none has). See the module's documentation.
pub fn keep_drop_volumes_frame(frame: &mut [f32], d: Dims, targets: &[Vec<f64>]) -> Vec<f32> {
    let r = Regions::of(frame, d);
    let Some(target) = targets.iter().find(|t| t.len() == r.drops.len()) else {
        return Vec::new();
    };
    let mut offsets = Vec::with_capacity(target.len());
    for (&id, &want) in r.drops.iter().zip(target) {
        let cells: Vec<usize> = (0..frame.len()).filter(|&i| r.owner[i] == id).collect();
        let vol = |c: f32| cells.iter().map(|&i| liquid(frame[i], c)).sum::<f64>();
        let c = super::volume::offset_to(vol, want, DROP_MAX_SHIFT);
        for &i in &cells {
            frame[i] -= c;
        }
        offsets.push(c);
    }
    offsets
}

/// [`keep_drop_volumes_frame`] on every frame; returns each frame's offsets.
///
/// ```
/// use l0flow_core::{levelset::drops, Dims, Field4};
/// let d = Dims::new(24, 1, 24, 1);
/// // A pool (z < 6) and a ball of radius `r` at (12, 16).
/// let ball = |r: f32| Field4::from_fn(d, |[x, _, z, _]| {
///     let b = ((x as f32 - 12.0).powi(2) + (z as f32 - 16.0).powi(2)).sqrt() - r;
///     b.min(z as f32 - 5.5)
/// });
/// let want = drops::frame_drop_volumes(&ball(4.0));
/// let mut small = ball(3.5);
/// drops::keep_drop_volumes(&mut small, &drops::blended_drop_volumes(&[&want], &[1.0]));
/// let got = drops::frame_drop_volumes(&small);
/// assert!((got[0][0] - want[0][0]).abs() < 0.5);
/// ```
pub fn keep_drop_volumes(psi: &mut Field4, targets: &[Vec<Vec<f64>>]) -> Vec<Vec<f32>> {
    let d = psi.dims();
    assert_eq!(targets.len(), d.nt, "keep_drop_volumes: one target a frame");
    let n = d.frame_len();
    psi.data_mut()
        .par_chunks_mut(n)
        .zip(targets.par_iter())
        .map(|(frame, want)| keep_drop_volumes_frame(frame, d, want))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(d: Dims, balls: &[([f32; 3], f32)]) -> Field4 {
        Field4::from_fn(d, |[x, y, z, _]| {
            let p = [x as f32, y as f32, z as f32];
            balls
                .iter()
                .map(|(c, r)| {
                    ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt()
                        - r
                })
                .fold(z as f32 - 3.5, f32::min)
        })
    }

    #[test]
    fn a_shrunk_drop_gets_its_volume_back_and_the_pool_stays() {
        let d = Dims::new(20, 20, 24, 1);
        let whole = scene(d, &[([10.0, 10.0, 15.0], 3.5)]);
        let want = frame_drop_volumes(&whole);
        assert_eq!(want[0].len(), 1);
        let mut small = scene(d, &[([10.0, 10.0, 15.0], 2.8)]);
        let before = small.clone();
        let offsets = keep_drop_volumes(&mut small, &blended_drop_volumes(&[&want], &[1.0]));
        assert!(
            offsets[0][0] > 0.3 && offsets[0][0] <= DROP_MAX_SHIFT,
            "{offsets:?}"
        );
        let got = frame_drop_volumes(&small);
        assert!((got[0][0] - want[0][0]).abs() <= 0.5, "{got:?} vs {want:?}");
        // The pool's cells (z < 8, far from the drop's region) are untouched.
        for (i, (a, b)) in small.data().iter().zip(before.data()).enumerate() {
            if i / (d.nx * d.ny) < 8 {
                assert_eq!(a, b);
            }
        }
    }

    #[test]
    fn two_takes_blend_their_drops_by_weight_and_unmatched_frames_stay() {
        let d = Dims::new(20, 20, 24, 1);
        let a = frame_drop_volumes(&scene(d, &[([10.0, 10.0, 15.0], 3.0)]));
        let b = frame_drop_volumes(&scene(d, &[([8.0, 10.0, 16.0], 4.0)]));
        let w = blended_drop_volumes(&[&a, &b], &[0.25, 0.75]);
        let expect = 0.25 * a[0][0] + 0.75 * b[0][0];
        assert!((w[0][0][0] - expect).abs() < 1e-9);
        // A take of as much weight with no drop at the frame, nor at any other: no target.
        let none = frame_drop_volumes(&scene(d, &[]));
        assert!(blended_drop_volumes(&[&a, &none], &[0.5, 0.5])[0].is_empty());
        // ... unless it weighs nothing.
        assert_eq!(
            blended_drop_volumes(&[&a, &none], &[1.0, 0.0])[0],
            vec![a[0].clone()]
        );
        // An in-between with two drops where the takes have one is left as it is.
        let mut two = scene(d, &[([5.0, 10.0, 15.0], 2.5), ([15.0, 10.0, 15.0], 2.5)]);
        let before = two.clone();
        let offsets = keep_drop_volumes(&mut two, &w);
        assert!(offsets[0].is_empty());
        assert_eq!(two.data(), before.data());
    }

    #[test]
    fn a_take_whose_drop_has_landed_lends_its_last_frames_volume() {
        // a's drop falls through six frames; b's lands after frame 1 (none from 2 on).
        let a: Vec<Vec<f64>> = (0..6).map(|t| vec![100.0 + t as f64]).collect();
        let b: Vec<Vec<f64>> = (0..6)
            .map(|t| if t < 2 { vec![60.0] } else { vec![] })
            .collect();
        let w = blended_drop_volumes(&[&a, &b], &[0.75, 0.25]);
        assert_eq!(w[1], vec![vec![0.75 * 101.0 + 0.25 * 60.0]]);
        // Frames 2..=4 read b's frame 1 (at most NEAREST_FRAMES away), frame 5 nothing.
        for t in 2..=4 {
            assert_eq!(
                w[t],
                vec![vec![0.75 * (100.0 + t as f64) + 0.25 * 60.0]],
                "{t}"
            );
        }
        assert!(w[5].is_empty());
        // The same weighed the other way: an in-between that still has its drop there
        // (the in-between's own count decides) gets the same blend.
        let w = blended_drop_volumes(&[&a, &b], &[0.25, 0.75]);
        assert_eq!(w[3], vec![vec![0.25 * 103.0 + 0.75 * 60.0]]);
    }

    #[test]
    fn regions_split_the_air_between_pieces_and_reach_three_steps() {
        // A line: a pool at x 0..=9, a drop at 17..=24; the air between goes to the piece
        // that reaches it first, up to REACH steps (13 is four from both).
        let d = Dims::new(32, 1, 1, 1);
        let f: Vec<f32> = (0..32)
            .map(|x| {
                let x = x as f32;
                (x - 9.5).min((x - 20.5).abs() - 4.0)
            })
            .collect();
        let (_, cells) = label_liquid(&f, d);
        assert_eq!(cells, vec![10, 8]);
        let r = Regions::of(&f, d);
        assert_eq!(r.drops, vec![1]);
        assert_eq!((r.owner[12], r.owner[13], r.owner[14]), (0, NONE, 1));
        assert_eq!((r.owner[27], r.owner[28]), (1, NONE));
        let volume: f64 = (14..=27).map(|x| liquid(f[x], 0.0)).sum();
        assert!((r.volumes[0] - volume).abs() < 1e-9 && (volume - 8.0).abs() < 1e-6);
    }
}
