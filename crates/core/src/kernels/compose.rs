//! Composition of backward maps (docs/method.md §5, the paper's alignVelocity). Twin of
//! `shaders/compose.wgsl`.

use std::sync::{Mutex, TryLockError};

use glam::Vec4;
use multiversion::multiversion;

use super::gather::{interleave, Gather, RowTaps};
use super::par_planes4_init;
use crate::field::VecField4;

/// The copy of `u1` that [`compose`] samples, its four components side by side (16 bytes
/// a cell: `Gather::sample_cells` says why), kept between calls: made afresh each call its
/// pages were faulted in again, measured at 64⁴ 190 ms a call, more than the composition.
/// [`release_scratch`] frees it; the CPU backend does at the end of each pyramid level.
/// The copy is made on every call, so it costs where few rows gather (measured at 64⁴,
/// `|du| ≤ 0.5` on one row in k: 147–154 / 98–102 / 78–79 / 64–69 ms for k = 1 / 4 / 10 /
/// 30, against 221–242 / 111–125 / 82–93 / 53–57 ms through the four fields one tap-row
/// pass at a time; reading the four fields one sample pass each where few rows gather
/// was slower still, 73 ms at k = 30).
static CELLS: Mutex<Vec<Vec4>> = Mutex::new(Vec::new());

/// Frees the copy [`compose`] keeps between calls (the next call makes it again).
pub fn release_scratch() {
    let mut c = CELLS.lock().unwrap_or_else(|p| p.into_inner());
    *c = Vec::new();
}

/// `out(p) = du(p) + u1(p − du(p))`, so that `W(W(ψ, u1), du) = W(ψ, out)`.
///
/// Where `du(p)` is zero the lookup is at the cell itself and `out(p) = u1(p) + du(p)` is
/// written without it (the same number; only a zero's sign can differ): a row with no
/// increment costs a copy, not a gather. Why: the per-frame refinement's increments are
/// zero away from the surface, most of each frame.
pub fn compose(u1: &VecField4, du: &VecField4, out: &mut VecField4) {
    let d = u1.dims();
    assert_eq!(du.dims(), d);
    assert_eq!(out.dims(), d);
    let gather = Gather::new(d);
    let c = u1.comps();
    let u1c = [&c[0][..], &c[1][..], &c[2][..], &c[3][..]];
    // Another compose at the same time (two registrations in one process) makes its own.
    let mut held = match CELLS.try_lock() {
        Ok(c) => Some(c),
        // A panic mid-call leaves only scratch behind: every call overwrites it.
        Err(TryLockError::Poisoned(p)) => Some(p.into_inner()),
        Err(TryLockError::WouldBlock) => None,
    };
    let mut own = Vec::new();
    let cells = held.as_deref_mut().unwrap_or(&mut own);
    interleave(u1, cells);
    let cells = &cells[..];
    par_planes4_init(
        d,
        out,
        || RowTaps::new(d.nx),
        |t, z, base, mut outs, taps| {
            for y in 0..d.ny {
                let (j0, nx) = (y * d.nx, d.nx);
                let v: [&[f32]; 4] =
                    std::array::from_fn(|c| &du.comp(c)[base + j0..base + j0 + nx]);
                let o = outs.each_mut().map(|o| &mut o[j0..j0 + nx]);
                if v.iter().all(|v| v.iter().all(|&v| v == 0.0)) {
                    for ((o, u), v) in o.into_iter().zip(u1c).zip(v) {
                        let u = &u[base + j0..base + j0 + nx];
                        for ((o, u), v) in o.iter_mut().zip(u).zip(v) {
                            *o = u + v;
                        }
                    }
                    continue;
                }
                compose_row(&gather, [y, z, t], cells, v, taps, o);
            }
        },
    );
}

/// One row of [`compose`] (multiversioned as `warp_row` is: the same bits on every CPU).
#[multiversion(targets("x86_64+avx2+avx", "x86_64+sse4.1"))]
fn compose_row(
    gather: &Gather,
    row: [usize; 3],
    u1: &[Vec4],
    du: [&[f32]; 4],
    taps: &mut RowTaps,
    mut out: [&mut [f32]; 4],
) {
    gather.taps(row, 1.0, du, taps);
    gather.sample_cells(taps, u1, out.each_mut().map(|o| &mut **o));
    for (o, v) in out.iter_mut().zip(du) {
        for (o, v) in o.iter_mut().zip(v) {
            *o += v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Dims;
    use glam::Vec4;

    fn smooth_u1(d: Dims) -> VecField4 {
        VecField4::from_fn(d, |[x, y, z, t]| {
            Vec4::new(
                (y as f32 * 0.9).cos() * 1.7,
                0.4 * x as f32 - 1.0,
                (t as f32 * 0.5).sin(),
                0.3 * z as f32 - 0.6,
            )
        })
    }

    /// The row traversal gives, bit for bit, the per-cell formula `du + u1(p − du)` with
    /// the one-cell stencil (positions past the border clamped).
    #[test]
    fn compose_is_the_per_cell_formula_bit_for_bit() {
        let d = Dims::new(7, 5, 4, 3);
        let u1 = smooth_u1(d);
        let du = VecField4::from_fn(d, |[x, y, z, t]| {
            Vec4::new(
                3.0 * (t as f32 + y as f32).sin(),
                -(x as f32 * 0.3).sin() * 4.0,
                0.5 - z as f32,
                0.1 * y as f32 - 0.9 * z as f32,
            )
        });
        let mut got = VecField4::zeros(d);
        compose(&u1, &du, &mut got);
        for i in 0..d.len() {
            let [x, y, z, t] = d.coords(i);
            let v = du.at(i);
            let pos = [
                x as f32 - v.x,
                y as f32 - v.y,
                z as f32 - v.z,
                t as f32 - v.w,
            ];
            let want = v + crate::kernels::sample_vec(&u1, pos);
            let g = got.at(i);
            for c in 0..4 {
                assert_eq!(g[c].to_bits(), want[c].to_bits(), "cell {i} component {c}");
            }
        }
    }

    /// Rows with no increment are copied, and equal what the lookup gives there; rows with
    /// one are composed as before, whatever the other rows hold.
    #[test]
    fn rows_without_an_increment_keep_the_first_map() {
        let d = Dims::new(7, 5, 4, 3);
        let u1 = smooth_u1(d);
        let step = |[x, _, z, t]: [usize; 4]| {
            Vec4::new(
                0.7 * (x as f32).sin(),
                0.4,
                -0.3 * z as f32,
                0.2 * t as f32 - 0.1,
            )
        };
        // Increments on the rows of odd y only.
        let du = VecField4::from_fn(d, |c| if c[1] % 2 == 1 { step(c) } else { Vec4::ZERO });
        let every = VecField4::from_fn(d, step);
        let (mut got, mut all) = (VecField4::zeros(d), VecField4::zeros(d));
        compose(&u1, &du, &mut got);
        compose(&u1, &every, &mut all);
        for i in 0..d.len() {
            let y = d.coords(i)[1];
            let want = if y % 2 == 1 { all.at(i) } else { u1.at(i) };
            assert_eq!(got.at(i), want, "cell {i}");
        }
    }

    /// The kept copy is only scratch: a compose that finds it held elsewhere (another
    /// registration at the same time), one after it was released, and one after a smaller
    /// grid's all give the same bits.
    #[test]
    fn the_kept_copy_changes_no_result() {
        let d = Dims::new(7, 5, 4, 3);
        let u1 = smooth_u1(d);
        let du = VecField4::from_fn(d, |[x, y, z, t]| {
            Vec4::new(
                0.6 * (x as f32).cos(),
                -0.3 * y as f32,
                0.25,
                0.4 - 0.2 * (z + t) as f32,
            )
        });
        let bits = |v: &VecField4| {
            v.comps()
                .iter()
                .flat_map(|c| c.iter().map(|x| x.to_bits()))
                .collect::<Vec<_>>()
        };
        let mut want = VecField4::zeros(d);
        compose(&u1, &du, &mut want);
        let mut got = VecField4::zeros(d);
        {
            let _held = CELLS.lock().unwrap_or_else(|p| p.into_inner());
            compose(&u1, &du, &mut got);
        }
        assert_eq!(bits(&got), bits(&want), "with the copy held elsewhere");
        release_scratch();
        compose(&u1, &du, &mut got);
        assert_eq!(bits(&got), bits(&want), "after a release");
        let small = Dims::new(3, 2, 2, 2);
        let mut o = VecField4::zeros(small);
        compose(&smooth_u1(small), &VecField4::zeros(small), &mut o);
        compose(&u1, &du, &mut got);
        assert_eq!(bits(&got), bits(&want), "after a smaller grid's");
    }
}
