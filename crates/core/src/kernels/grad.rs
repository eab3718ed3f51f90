//! 4D gradient by central differences (one-sided at borders). Twin of `shaders/grad.wgsl`.

use super::par_planes4;
use crate::field::{Field4, VecField4};

/// Derivative along one axis at coordinate `c` of an axis of `n` cells, given the values
/// at c−1, c, c+1 (`prev`/`next` are only read where they exist):
/// `(f[c+1] − f[c−1]) / 2` inside, `f[1] − f[0]` and `f[n−1] − f[n−2]` at the borders,
/// 0 on an axis of one cell.
#[inline(always)]
pub fn diff1(c: usize, n: usize, prev: impl Fn() -> f32, here: f32, next: impl Fn() -> f32) -> f32 {
    if n <= 1 {
        0.0
    } else if c == 0 {
        next() - here
    } else if c == n - 1 {
        here - prev()
    } else {
        0.5 * (next() - prev())
    }
}

/// `out = ∇ψ = (∂x ψ, ∂y ψ, ∂z ψ, ∂t ψ)` in units of ψ per cell / per frame.
pub fn gradient(psi: &Field4, out: &mut VecField4) {
    let d = psi.dims();
    assert_eq!(out.dims(), d, "gradient: output dims");
    let f = psi.data();
    let s = d.strides();
    par_planes4(d, out, |t, z, base, [gx, gy, gz, gt]| {
        for y in 0..d.ny {
            for x in 0..d.nx {
                let j = y * d.nx + x;
                let i = base + j;
                let h = f[i];
                gx[j] = diff1(x, d.nx, || f[i - s[0]], h, || f[i + s[0]]);
                gy[j] = diff1(y, d.ny, || f[i - s[1]], h, || f[i + s[1]]);
                gz[j] = diff1(z, d.nz, || f[i - s[2]], h, || f[i + s[2]]);
                gt[j] = diff1(t, d.nt, || f[i - s[3]], h, || f[i + s[3]]);
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Dims;

    #[test]
    fn gradient_of_linear_field_is_exact() {
        let d = Dims::new(5, 4, 3, 6);
        let f = Field4::from_fn(d, |[x, y, z, t]| {
            2.0 * x as f32 - 3.0 * y as f32 + 0.5 * z as f32 + t as f32
        });
        let mut g = VecField4::zeros(d);
        gradient(&f, &mut g);
        for i in 0..d.len() {
            let v = g.at(i);
            assert_eq!((v.x, v.y, v.z, v.w), (2.0, -3.0, 0.5, 1.0));
        }
    }

    #[test]
    fn gradient_of_quadratic_inside_and_at_borders() {
        let d = Dims::new(5, 1, 1, 1);
        let f = Field4::from_fn(d, |[x, ..]| (x * x) as f32);
        let mut g = VecField4::zeros(d);
        gradient(&f, &mut g);
        assert_eq!(g.comp(0), &[1.0, 2.0, 4.0, 6.0, 7.0]);
        assert!(g.comp(1).iter().all(|&v| v == 0.0));
    }
}
