//! Composition of backward maps (SPEC §5, the paper's alignVelocity). Twin of
//! `shaders/compose.wgsl`.

use super::{par_planes, par_planes4, sample, sample_vec};
use crate::field::{Field4, VecField4};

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

/// `out(p) = ψ(p − w(p))` with `w(p) = du(p) + u1(p − du(p))`: `W(ψ, compose(u1, du))`
/// without storing the composed map — what the L0 loop measures for every trial step,
/// composing for real only the steps it keeps. Equal, bit for bit, to [`compose`]
/// followed by [`super::warp::warp`] with α = 1.
pub fn warp_composed(psi: &Field4, u1: &VecField4, du: &VecField4, out: &mut Field4) {
    let d = u1.dims();
    assert_eq!(du.dims(), d);
    assert_eq!(psi.dims(), d);
    assert_eq!(out.dims(), d);
    let src = psi.data();
    par_planes(d, out.data_mut(), |t, z, plane| {
        let base = d.idx(0, 0, z, t);
        for y in 0..d.ny {
            for x in 0..d.nx {
                let j = y * d.nx + x;
                let v = du.at(base + j);
                let c = [x as f32, y as f32, z as f32, t as f32];
                let w = v + sample_vec(u1, [c[0] - v.x, c[1] - v.y, c[2] - v.z, c[3] - v.w]);
                plane[j] = sample(src, d, [c[0] - w.x, c[1] - w.y, c[2] - w.z, c[3] - w.w]);
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Dims;
    use glam::Vec4;

    #[test]
    fn warp_composed_is_compose_then_warp() {
        let d = Dims::new(7, 6, 5, 4);
        let psi = Field4::from_fn(d, |[x, y, z, t]| {
            (x as f32 * 0.7).sin() * 3.0 + y as f32 - 0.5 * z as f32 + 0.25 * t as f32
        });
        let u1 = VecField4::from_fn(d, |[x, y, z, t]| {
            Vec4::new(
                (y as f32 * 0.9).cos() * 1.7,
                0.4 * x as f32 - 1.0,
                (t as f32 * 0.5).sin(),
                0.3 * z as f32 - 0.6,
            )
        });
        let du = VecField4::from_fn(d, |[x, y, z, t]| {
            Vec4::new(
                0.2 * t as f32,
                -(x as f32 * 0.3).sin(),
                0.5,
                0.1 * y as f32 - 0.2 * z as f32,
            )
        });
        let mut u = VecField4::zeros(d);
        compose(&u1, &du, &mut u);
        let (mut want, mut got) = (Field4::zeros(d), Field4::zeros(d));
        crate::kernels::warp::warp(&psi, &u, 1.0, &mut want);
        warp_composed(&psi, &u1, &du, &mut got);
        assert_eq!(got, want);
    }
}
