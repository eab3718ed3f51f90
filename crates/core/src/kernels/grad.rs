//! 4D gradient by central differences (one-sided at borders). Twin of `shaders/grad.wgsl`.

use multiversion::multiversion;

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
///
/// Row by row: along y, z and t a row's neighbours are whole rows, so the border cases
/// of [`diff1`] are decided once a row and the differences run in straight loops the
/// compiler vectorises (cell by cell, with the cases per cell, the gradient ran at a
/// tenth of the copy bandwidth at 64⁴). The numbers are [`diff1`]'s.
pub fn gradient(psi: &Field4, out: &mut VecField4) {
    let d = psi.dims();
    assert_eq!(out.dims(), d, "gradient: output dims");
    let f = psi.data();
    let s = d.strides();
    let nx = d.nx;
    par_planes4(d, out, |t, z, base, [gx, gy, gz, gt]| {
        for y in 0..d.ny {
            let (j, i) = (y * nx, base + y * nx);
            let o = j..j + nx;
            diff_x(&f[i..i + nx], &mut gx[o.clone()]);
            diff_across(f, i, [y, d.ny, s[1]], &mut gy[o.clone()]);
            diff_across(f, i, [z, d.nz, s[2]], &mut gz[o.clone()]);
            diff_across(f, i, [t, d.nt, s[3]], &mut gt[o]);
        }
    });
}

/// `diff1` along an axis other than x for the row of `out.len()` cells starting at cell
/// `i` of `f`, at coordinate `c` of that axis of `n` cells and stride `stride`: the
/// neighbours are whole rows, so the case is chosen once for the row.
pub(super) fn diff_across(f: &[f32], i: usize, [c, n, stride]: [usize; 3], out: &mut [f32]) {
    let row = |i: usize| &f[i..i + out.len()];
    if n <= 1 {
        out.fill(0.0);
    } else if c == 0 {
        diff_rows(row(i + stride), row(i), 1.0, out);
    } else if c == n - 1 {
        diff_rows(row(i), row(i - stride), 1.0, out);
    } else {
        diff_rows(row(i + stride), row(i - stride), 0.5, out);
    }
}

/// `out = k·(next − prev)`: `diff1`'s inside case at `k = 0.5`, its one-sided border cases
/// at `k = 1` (a multiplication by one is exact, so the same bits).
#[multiversion(targets("x86_64+avx2+avx", "x86_64+sse4.1"))]
fn diff_rows(next: &[f32], prev: &[f32], k: f32, out: &mut [f32]) {
    for ((o, a), b) in out.iter_mut().zip(next).zip(prev) {
        *o = k * (a - b);
    }
}

/// `∂x` of one row, `diff1` along x.
#[multiversion(targets("x86_64+avx2+avx", "x86_64+sse4.1"))]
pub(super) fn diff_x(f: &[f32], out: &mut [f32]) {
    let n = f.len();
    if n <= 1 {
        out.fill(0.0);
        return;
    }
    out[0] = f[1] - f[0];
    out[n - 1] = f[n - 1] - f[n - 2];
    for ((o, a), b) in out[1..n - 1].iter_mut().zip(&f[2..]).zip(&f[..n - 2]) {
        *o = 0.5 * (a - b);
    }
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

    /// The row traversal is `diff1` cell by cell, bit for bit, on grids with axes of one,
    /// two and more cells.
    #[test]
    fn gradient_is_diff1_per_cell_bit_for_bit() {
        for d in [
            Dims::new(7, 5, 4, 3),
            Dims::new(1, 6, 2, 4),
            Dims::new(2, 1, 1, 5),
            Dims::new(9, 3, 1, 1),
        ] {
            let f = Field4::from_fn(d, |[x, y, z, t]| {
                ((x * 31 + y * 17 + z * 7 + t * 3) as f32 * 0.37).sin() * 5.0
            });
            let mut g = VecField4::zeros(d);
            gradient(&f, &mut g);
            let (v, s) = (f.data(), d.strides());
            for t in 0..d.nt {
                for z in 0..d.nz {
                    for y in 0..d.ny {
                        for x in 0..d.nx {
                            let i = d.idx(x, y, z, t);
                            let h = v[i];
                            let want = [
                                diff1(x, d.nx, || v[i - s[0]], h, || v[i + s[0]]),
                                diff1(y, d.ny, || v[i - s[1]], h, || v[i + s[1]]),
                                diff1(z, d.nz, || v[i - s[2]], h, || v[i + s[2]]),
                                diff1(t, d.nt, || v[i - s[3]], h, || v[i + s[3]]),
                            ];
                            for (c, w) in want.iter().enumerate() {
                                assert_eq!(
                                    g.comp(c)[i].to_bits(),
                                    w.to_bits(),
                                    "{d} c{c} {x} {y} {z} {t}"
                                );
                            }
                        }
                    }
                }
            }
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
