//! The error metric of docs/method.md §6 (paper eq. 14–15). Twin of `shaders/metric.wgsl`.

use multiversion::multiversion;

use super::par_plane_sum;
use crate::field::Field4;

/// `h(s1, s2) = 0` when `sign(s1) == sign(s2)` (numpy's sign: −1, 0, +1), else
/// `min(1, |s1 − s2|)` (Δx = 1 with ψ in cells).
#[inline(always)]
pub fn h(s1: f32, s2: f32) -> f32 {
    let sign = |v: f32| (v > 0.0) as i32 - (v < 0.0) as i32;
    if sign(s1) == sign(s2) {
        0.0
    } else {
        (s1 - s2).abs().min(1.0)
    }
}

/// `error(ψ1, ψ2) = 100 / N · Σ_p h(ψ1(p), ψ2(p))`: the percentage of the 4D domain that
/// is misaligned. Summed in f64, in plane order (deterministic).
pub fn error(a: &Field4, b: &Field4) -> f64 {
    let d = a.dims();
    assert_eq!(b.dims(), d, "error: dims");
    let n = d.nx * d.ny;
    let [s] = par_plane_sum(d, |p| {
        let (pa, pb) = (&a.data()[p * n..(p + 1) * n], &b.data()[p * n..(p + 1) * n]);
        [plane_sum(pa, pb)]
    });
    100.0 * s / d.len() as f64
}

/// `Σ h(a_j, b_j)` in f64, in order: the sum of `h(x, y) as f64` over the cells, bit for
/// bit, without its serial chain of f64 additions where `h` is 0 (most cells: both sides
/// of the surface agree). Blocks of sixteen cells make their `h` side by side (a vector
/// loop, multiversioned: the same operations, so the same bits on every CPU), and only a
/// block with a non-zero `h` is added, all of it: adding `+0` to a sum that starts at
/// `+0` changes nothing, so skipping a zero block does not either. Measured at 64⁴
/// (`l0flow bench`), 17–22 ms a call cell by cell, 7–10 ms so.
#[multiversion(targets("x86_64+avx2+avx", "x86_64+sse4.1"))]
fn plane_sum(a: &[f32], b: &[f32]) -> f64 {
    const B: usize = 16;
    let mut s = 0.0f64;
    for (ca, cb) in a.chunks(B).zip(b.chunks(B)) {
        let mut hs = [0.0f32; B];
        for ((h_j, &x), &y) in hs.iter_mut().zip(ca).zip(cb) {
            *h_j = h(x, y);
        }
        if hs.iter().any(|&v| v != 0.0) {
            for &v in &hs[..ca.len()] {
                s += v as f64;
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Dims;

    #[test]
    fn hand_made_cases() {
        assert_eq!(h(-1.0, -0.2), 0.0);
        assert_eq!(h(0.3, 2.0), 0.0);
        assert_eq!(h(-0.25, 0.25), 0.5);
        assert_eq!(h(-3.0, 2.0), 1.0);
        assert_eq!(h(0.0, 0.5), 0.5);
        assert_eq!(h(0.0, 0.0), 0.0);
        let d = Dims::new(4, 1, 1, 1);
        let a = Field4::from_vec(d, vec![-1.0, -0.25, 1.0, 2.0]).unwrap();
        let b = Field4::from_vec(d, vec![-1.0, 0.25, -1.0, 2.0]).unwrap();
        // (0 + 0.5 + 1 + 0) / 4 cells = 37.5 %
        assert!((error(&a, &b) - 37.5).abs() < 1e-12);
        assert_eq!(error(&a, &a), 0.0);
    }

    /// The block sum is the cell-by-cell f64 sum bit for bit: on rows of partial blocks,
    /// with zero blocks, tiny and NaN values, and on all-zero planes (`+0`).
    #[test]
    fn block_sum_is_the_cell_by_cell_sum_bit_for_bit() {
        let mut seed = 7u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32
        };
        for n in [1, 15, 16, 17, 40, 333] {
            for p_flip in [0.0, 0.02, 0.5] {
                let a: Vec<f32> = (0..n).map(|_| rnd() * 4.0 - 2.0).collect();
                let mut b: Vec<f32> = a
                    .iter()
                    .map(|&x| if rnd() < p_flip { -x * rnd() * 1e-3 } else { x })
                    .collect();
                if n > 20 {
                    b[3] = f32::NAN;
                    b[19] = -a[19] * 1e-30;
                }
                let want: f64 = a.iter().zip(&b).map(|(&x, &y)| h(x, y) as f64).sum();
                let got = plane_sum(&a, &b);
                assert_eq!(got.to_bits(), want.to_bits(), "n {n} flips {p_flip}");
            }
        }
    }
}
