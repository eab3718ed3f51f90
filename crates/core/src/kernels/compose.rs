//! Composition of backward maps (SPEC §5, the paper's alignVelocity). Twin of
//! `shaders/compose.wgsl`.

use super::{par_planes4, sample_vec};
use crate::field::VecField4;

/// `out(p) = du(p) + u1(p − du(p))`, so that `W(W(ψ, u1), du) = W(ψ, out)`.
pub fn compose(u1: &VecField4, du: &VecField4, out: &mut VecField4) {
    let d = u1.dims();
    assert_eq!(du.dims(), d);
    assert_eq!(out.dims(), d);
    par_planes4(d, out, |t, z, base, mut outs| {
        for y in 0..d.ny {
            for x in 0..d.nx {
                let j = y * d.nx + x;
                let v = du.at(base + j);
                let pos = [
                    x as f32 - v.x,
                    y as f32 - v.y,
                    z as f32 - v.z,
                    t as f32 - v.w,
                ];
                let r = (v + sample_vec(u1, pos)).to_array();
                for (c, o) in outs.iter_mut().enumerate() {
                    o[j] = r[c];
                }
            }
        }
    });
}
