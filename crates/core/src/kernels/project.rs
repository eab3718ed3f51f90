//! The projection step (SPEC §5, `--project`): a per-cell, unregularised correction that
//! moves the warped source's surface onto the target's. Twin of `shaders/project.wgsl`.
//!
//! At a cell near either surface (`min(|w|, |t|) < band`), with `w` the warped source,
//! `t` the target and `∇w` the spatial gradient of `w`, the linearised condition
//! `w(p − δ) = t` has the minimal-norm solution `δ = (w − t) ∇w / |∇w|²`. Each spatial
//! component is clamped to `±max_step` cells; the time component stays 0 (the surface is
//! moved within its frame). The driver composes `δ` with the deformation.

use super::grad::diff1;
use super::par_planes4;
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
    let n = d.nx * d.ny;
    par_planes4(d, out, |_t, z, base, [ox, oy, oz, ot]| {
        for j in 0..n {
            let i = base + j;
            let (x, y) = (j % d.nx, j / d.nx);
            let (wi, ti) = (w[i], tg[i]);
            ot[j] = 0.0;
            let near = wi.abs().min(ti.abs()) < band;
            let g = [
                diff1(x, d.nx, || w[i - s[0]], wi, || w[i + s[0]]),
                diff1(y, d.ny, || w[i - s[1]], wi, || w[i + s[1]]),
                diff1(z, d.nz, || w[i - s[2]], wi, || w[i + s[2]]),
            ];
            let g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
            let k = if near && g2 > 0.04 {
                (wi - ti) / g2
            } else {
                0.0
            };
            ox[j] = (k * g[0]).clamp(-max_step, max_step);
            oy[j] = (k * g[1]).clamp(-max_step, max_step);
            oz[j] = (k * g[2]).clamp(-max_step, max_step);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Dims;
    use crate::kernels::warp::warp;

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
