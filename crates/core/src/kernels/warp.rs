//! Semi-Lagrangian warp `W(ψ, u, α)(p) = ψ(p − α·u(p))`, quadrilinear, coordinates
//! clamped to the grid (SPEC §2). Twin of `shaders/warp.wgsl`.

use super::{par_planes, sample};
use crate::field::{Field4, VecField4};

/// `out(p) = ψ(p − α·u(p))`.
pub fn warp(psi: &Field4, u: &VecField4, alpha: f32, out: &mut Field4) {
    let d = psi.dims();
    assert_eq!(u.dims(), d, "warp: u dims");
    assert_eq!(out.dims(), d, "warp: output dims");
    let src = psi.data();
    par_planes(d, out.data_mut(), |t, z, plane| {
        let base = d.idx(0, 0, z, t);
        for y in 0..d.ny {
            for x in 0..d.nx {
                let i = base + y * d.nx + x;
                let v = u.at(i);
                let pos = [
                    x as f32 - alpha * v.x,
                    y as f32 - alpha * v.y,
                    z as f32 - alpha * v.z,
                    t as f32 - alpha * v.w,
                ];
                plane[y * d.nx + x] = sample(src, d, pos);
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
    fn warp_of_linear_field_is_exact_inside() {
        let d = Dims::new(8, 7, 6, 5);
        let lin = |x: f32, y: f32, z: f32, t: f32| 1.0 + 0.5 * x - 0.25 * y + 2.0 * z + 0.75 * t;
        let f = Field4::from_fn(d, |[x, y, z, t]| {
            lin(x as f32, y as f32, z as f32, t as f32)
        });
        let u = VecField4::from_fn(d, |_| Vec4::new(0.3, -0.6, 0.2, 0.45));
        let mut o = Field4::zeros(d);
        warp(&f, &u, 1.0, &mut o);
        for x in 1..7 {
            for y in 0..6 {
                for z in 1..5 {
                    for t in 1..4 {
                        let want = lin(
                            x as f32 - 0.3,
                            y as f32 + 0.6,
                            z as f32 - 0.2,
                            t as f32 - 0.45,
                        );
                        assert!((o.get(x, y, z, t) - want).abs() < 1e-4);
                    }
                }
            }
        }
    }

    #[test]
    #[should_panic(expected = "stencil")]
    fn a_stencil_on_an_empty_grid_refuses_to_read() {
        // Dims with an empty axis: every tap is index 0, which an empty field lacks.
        crate::kernels::sample(&[], Dims::new(0, 1, 1, 1), [0.0; 4]);
    }

    #[test]
    #[should_panic(expected = "stencil")]
    fn a_stencil_refuses_a_field_smaller_than_its_grid() {
        crate::kernels::sample(&[1.0; 7], Dims::new(2, 2, 2, 1), [0.6, 0.6, 0.6, 0.0]);
    }

    #[test]
    fn integer_shift_and_alpha_zero() {
        let d = Dims::new(6, 2, 2, 2);
        let f = Field4::from_fn(d, |[x, y, z, t]| (x * x + y + z + t) as f32);
        let u = VecField4::from_fn(d, |_| Vec4::new(2.0, 0.0, 0.0, 0.0));
        let mut o = Field4::zeros(d);
        warp(&f, &u, 1.0, &mut o);
        assert_eq!(o.get(4, 1, 1, 1), f.get(2, 1, 1, 1));
        assert_eq!(o.get(0, 1, 1, 1), f.get(0, 1, 1, 1)); // clamped at the border
        warp(&f, &u, 0.0, &mut o);
        assert_eq!(o, f);
    }
}
