//! The projection step (docs/method.md §5, `--project`): a per-cell, unregularised correction that
//! moves the warped source's surface onto the target's. Twin of `shaders/project.wgsl`.
//!
//! At a cell near either surface (`min(|w|, |t|) < band`), with `w` the warped source,
//! `t` the target and `∇w` the spatial gradient of `w`, the linearised condition
//! `w(p − δ) = t` has the minimal-norm solution `δ = (w − t) ∇w / |∇w|²`. Each spatial
//! component is clamped to `±max_step` cells; the time component stays 0 (the surface is
//! moved within its frame). The driver composes `δ` with the deformation.

use super::grad::{diff_across, diff_x};
use super::par_planes4_init;
use crate::field::{Field4, VecField4};

/// Writes the bounded correction `δ` (see the module docs) into `out`.
pub fn project_step(
    warped: &Field4,
    target: &Field4,
    band: f32,
    max_step: f32,
    out: &mut VecField4,
) {
    let d = warped.dims();
    assert_eq!(target.dims(), d);
    let (w, tg) = (warped.data(), target.data());
    let s = d.strides();
    let nx = d.nx;
    // Row by row, the spatial gradient of a row made first (`grad`'s row kernels, the
    // numbers of `diff1`), so that the per-cell formula runs in a straight loop.
    par_planes4_init(
        d,
        out,
        || [vec![0.0f32; nx], vec![0.0f32; nx], vec![0.0f32; nx]],
        |_t, z, base, [ox, oy, oz, ot], [gx, gy, gz]| {
            for y in 0..d.ny {
                let (j0, i0) = (y * nx, base + y * nx);
                diff_x(&w[i0..i0 + nx], gx);
                diff_across(w, i0, [y, d.ny, s[1]], gy);
                diff_across(w, i0, [z, d.nz, s[2]], gz);
                let (ws, ts) = (&w[i0..i0 + nx], &tg[i0..i0 + nx]);
                let o = j0..j0 + nx;
                let (ox, oy, oz) = (&mut ox[o.clone()], &mut oy[o.clone()], &mut oz[o.clone()]);
                ot[o].fill(0.0);
                for x in 0..nx {
                    let (wi, ti) = (ws[x], ts[x]);
                    let near = wi.abs().min(ti.abs()) < band;
                    let g = [gx[x], gy[x], gz[x]];
                    let g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
                    let k = if near && g2 > 0.04 {
                        (wi - ti) / g2
                    } else {
                        0.0
                    };
                    ox[x] = (k * g[0]).clamp(-max_step, max_step);
                    oy[x] = (k * g[1]).clamp(-max_step, max_step);
                    oz[x] = (k * g[2]).clamp(-max_step, max_step);
                }
            }
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Dims;
    use crate::kernels::warp::warp;

    /// The row traversal is the per-cell formula with `diff1`'s gradient, bit for bit.
    #[test]
    fn step_is_the_per_cell_formula_bit_for_bit() {
        use crate::kernels::grad::diff1;
        for d in [
            Dims::new(9, 5, 4, 3),
            Dims::new(1, 6, 2, 2),
            Dims::new(5, 1, 3, 1),
        ] {
            let w = Field4::from_fn(d, |[x, y, z, t]| {
                ((x * 13 + y * 7 + z * 5 + t) as f32 * 0.41).sin() * 3.0
            });
            let tg = Field4::from_fn(d, |[x, y, z, t]| {
                ((x * 11 + y * 3 + z * 7 + t * 2) as f32 * 0.29).cos() * 2.5
            });
            let (band, max_step) = (1.5, 0.5);
            let mut got = VecField4::zeros(d);
            project_step(&w, &tg, band, max_step, &mut got);
            let (v, s) = (w.data(), d.strides());
            for i in 0..d.len() {
                let [x, y, z, _] = d.coords(i);
                let (wi, ti) = (v[i], tg.data()[i]);
                let g = [
                    diff1(x, d.nx, || v[i - s[0]], wi, || v[i + s[0]]),
                    diff1(y, d.ny, || v[i - s[1]], wi, || v[i + s[1]]),
                    diff1(z, d.nz, || v[i - s[2]], wi, || v[i + s[2]]),
                ];
                let g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
                let near = wi.abs().min(ti.abs()) < band;
                let k = if near && g2 > 0.04 {
                    (wi - ti) / g2
                } else {
                    0.0
                };
                for c in 0..3 {
                    let want = (k * g[c]).clamp(-max_step, max_step);
                    assert_eq!(
                        got.comp(c)[i].to_bits(),
                        want.to_bits(),
                        "{d} c{c} cell {i}"
                    );
                }
                assert_eq!(got.comp(3)[i], 0.0);
            }
        }
    }

    #[test]
    fn step_moves_a_plane_onto_the_target() {
        let d = Dims::new(12, 4, 4, 2);
        let w = Field4::from_fn(d, |[x, ..]| x as f32 - 5.0);
        let t = Field4::from_fn(d, |[x, ..]| x as f32 - 5.3);
        let mut delta = VecField4::zeros(d);
        project_step(&w, &t, 3.0, 0.5, &mut delta);
        let mut moved = Field4::zeros(d);
        warp(&w, &delta, 1.0, &mut moved);
        assert!((moved.get(5, 1, 1, 1) - t.get(5, 1, 1, 1)).abs() < 1e-5);
        assert!((delta.comp(0)[d.idx(5, 1, 1, 1)] - 0.3).abs() < 1e-6);
        assert_eq!(delta.comp(0)[d.idx(11, 1, 1, 1)], 0.0); // far from both surfaces
    }
}
