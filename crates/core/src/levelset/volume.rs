//! Liquid volume per frame, and keeping it: an in-between should hold about
//! `(1 − α)·V_A + α·V_B` of liquid in every frame (mantaflow users notice lost liquid
//! first).
//!
//! Volume is measured below the cell: a cell whose centre lies at signed distance ψ from
//! the surface holds `clamp(½ − ψ, 0, 1)` of liquid (exact for a surface parallel to a
//! cell face), so a surface that moves by a tenth of a cell changes the volume by a tenth
//! of a cell's worth per surface cell, as a mesher of the zero level set sees it. Counting
//! the cells with ψ < 0 instead sees only whole cells: matching that count raised the
//! droplets pair's pool surface by 0.21 cells and left the meshed in-between 2–3 % above
//! both takes.

use rayon::prelude::*;

use super::drops;
use crate::field::Field4;

/// The liquid volume of one frame's level set, in cells (sub-cell: `Σ clamp(½ − ψ, 0, 1)`).
pub fn volume_of(frame: &[f32]) -> f64 {
    shifted_volume(frame, 0.0)
}

/// The volume of `ψ − c`.
fn shifted_volume(frame: &[f32], c: f32) -> f64 {
    frame
        .chunks(4096)
        .map(|ch| {
            ch.iter()
                .map(|&v| (0.5 - (v - c)).clamp(0.0, 1.0))
                .sum::<f32>() as f64
        })
        .sum()
}

/// The liquid volume of every frame, in cells ([`volume_of`]).
pub fn frame_volumes(psi: &Field4) -> Vec<f64> {
    let d = psi.dims();
    (0..d.nt)
        .into_par_iter()
        .map(|t| volume_of(psi.frame(t)))
        .collect()
}

/// The volume an in-between at `alpha` should have per frame: `(1 − α)·V_A + α·V_B`.
pub fn blended_volumes(va: &[f64], vb: &[f64], alpha: f32) -> Vec<f64> {
    va.iter()
        .zip(vb)
        .map(|(&a, &b)| (1.0 - alpha as f64) * a + alpha as f64 * b)
        .collect()
}

/// How far per-frame volumes are from their targets: (mean, worst |·|) of `got / want − 1`
/// over the frames with a target (frames without liquid to match count as on target).
pub fn deviation(got: &[f64], want: &[f64]) -> (f64, f64) {
    let dev: Vec<f64> = got
        .iter()
        .zip(want)
        .map(|(&g, &w)| if w > 0.0 { g / w - 1.0 } else { 0.0 })
        .collect();
    let worst = dev.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    (dev.iter().sum::<f64>() / dev.len().max(1) as f64, worst)
}

/// The largest level-set offset [`keep_blended_volume`] applies, in cells: enough for the
/// 1–7 % a frame the in-betweens lose or gain (docs/defaults.md §11), too little to grow liquid
/// where a frame has none nearby.
pub const MAX_SHIFT: f32 = 2.0;

/// Keeps an in-between at `alpha` at the volume it should have: its drops at the blended
/// volume of the takes' drops ([`super::drops`]), then `(1 − α)·V_A + α·V_B` per frame
/// ([`keep_volume`], at most [`MAX_SHIFT`] cells): what `l0flow interpolate`, the demo and
/// the experiment do by default. Returns the frames' offsets.
///
/// ```
/// use l0flow_core::{levelset::volume, Dims, Field4};
/// let d = Dims::new(16, 1, 1, 1);
/// let a = Field4::from_fn(d, |[x, ..]| x as f32 - 4.5); // 5 cells of liquid
/// let b = Field4::from_fn(d, |[x, ..]| x as f32 - 8.5); // 9
/// let mut half = Field4::from_fn(d, |[x, ..]| x as f32 - 5.5); // 6: lost a cell
/// let offsets = volume::keep_blended_volume(&mut half, &a, &b, 0.5);
/// assert!((volume::frame_volumes(&half)[0] - 7.0).abs() < 1e-3);
/// assert!((offsets[0] - 1.0).abs() < 1e-3); // the surface moved out by one cell
/// ```
pub fn keep_blended_volume(psi: &mut Field4, a: &Field4, b: &Field4, alpha: f32) -> Vec<f32> {
    let (da, db) = (drops::frame_drop_volumes(a), drops::frame_drop_volumes(b));
    drops::keep_drop_volumes(
        psi,
        &drops::blended_drop_volumes(&[&da, &db], &[1.0 - alpha, alpha]),
    );
    let want = blended_volumes(&frame_volumes(a), &frame_volumes(b), alpha);
    keep_volume(psi, &want, MAX_SHIFT)
}

/// Shifts each frame's level set by one offset (`ψ − c`, at most `max_shift` cells either
/// way) so that its liquid volume ([`volume_of`]) meets `target[t]`: the smallest change
/// that restores a frame's volume, with the surface's shape kept; a frame already within
/// half a cell's worth of its target is left as it is (offset 0). Returns the offsets.
/// Bisection on the offset (volume is continuous and monotone in it).
pub fn keep_volume(psi: &mut Field4, target: &[f64], max_shift: f32) -> Vec<f32> {
    let d = psi.dims();
    assert_eq!(target.len(), d.nt, "keep_volume: one target per frame");
    let n = d.frame_len();
    psi.data_mut()
        .par_chunks_mut(n)
        .zip(target.par_iter())
        .map(|(frame, &want)| {
            // Only the cells within `max_shift + ½` of the surface change with an offset
            // of at most `max_shift`; the rest are whole liquid or air for every one the
            // bisection tries (a frame's band is a few per cent of its cells).
            let reach = max_shift + 0.5;
            let band: Vec<f32> = frame.iter().copied().filter(|v| v.abs() < reach).collect();
            let inside = frame.iter().filter(|&&v| v <= -reach).count() as f64;
            let vol = |c: f32| inside + shifted_volume(&band, c);
            let c = offset_to(vol, want, max_shift);
            if c != 0.0 {
                for v in frame.iter_mut() {
                    *v -= c;
                }
            }
            c
        })
        .collect()
}

/// The offset `c` in `[−max_shift, max_shift]` at which `vol(c)` (continuous, growing with
/// `c`) is nearest `want`, by bisection; 0 when `vol(0)` is already within half a cell's
/// worth of it. What [`keep_volume`] shifts a frame by and `drops` a drop's region.
pub(crate) fn offset_to(vol: impl Fn(f32) -> f64, want: f64, max_shift: f32) -> f32 {
    if (vol(0.0) - want).abs() <= 0.5 {
        return 0.0;
    }
    let (mut lo, mut hi) = (-max_shift, max_shift);
    if vol(lo) >= want {
        hi = lo;
    } else if vol(hi) <= want {
        lo = hi;
    }
    for _ in 0..32 {
        if hi - lo < 1e-4 {
            break;
        }
        let mid = 0.5 * (lo + hi);
        if vol(mid) < want {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    if (vol(lo) - want).abs() <= (vol(hi) - want).abs() {
        lo
    } else {
        hi
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Dims;

    #[test]
    fn keep_volume_restores_a_shrunk_ball() {
        let d = Dims::new(24, 24, 24, 2);
        let ball = |r: f32| {
            Field4::from_fn(d, |[x, y, z, _]| {
                ((x as f32 - 11.5).powi(2) + (y as f32 - 11.5).powi(2) + (z as f32 - 11.5).powi(2))
                    .sqrt()
                    - r
            })
        };
        let want = frame_volumes(&ball(6.0));
        let mut small = ball(5.0);
        assert!(frame_volumes(&small)[0] < want[0] * 0.9);
        let target = want.clone();
        let c = keep_volume(&mut small, &target, 3.0);
        assert!((c[0] - 1.0).abs() < 0.3, "offset {}", c[0]);
        let got = frame_volumes(&small);
        assert!(
            (got[0] - target[0]).abs() <= 1e-3 * target[0],
            "{got:?} vs {target:?}"
        );
        // The sub-cell measure of a ball of radius r is about 4/3·π·r³.
        let ideal = 4.0 / 3.0 * std::f64::consts::PI * 216.0;
        assert!(
            (want[0] / ideal - 1.0).abs() < 0.01,
            "{} vs {ideal}",
            want[0]
        );
        // A frame already at its volume is left bit for bit (α = 0 gives A back).
        let mut same = ball(5.0);
        let own = frame_volumes(&same);
        assert_eq!(keep_volume(&mut same, &own, 3.0), vec![0.0, 0.0]);
        assert_eq!(same, ball(5.0));
        assert_eq!(
            blended_volumes(&[10.0, 20.0], &[30.0, 40.0], 0.5),
            vec![20.0, 30.0]
        );
        let (mean, worst) = deviation(&[11.0, 18.0, 0.0], &[10.0, 20.0, 0.0]);
        assert!(
            mean.abs() < 1e-12 && (worst - 0.1).abs() < 1e-12,
            "{mean} {worst}"
        );
    }
}
