//! The error metric of SPEC §6 (paper eq. 14–15). Twin of `shaders/metric.wgsl`.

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
        [pa.iter().zip(pb).map(|(&x, &y)| h(x, y) as f64).sum()]
    });
    100.0 * s / d.len() as f64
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
}
