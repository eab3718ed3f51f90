//! The dot product of two vector fields, summed in f64 in plane order (deterministic for
//! any thread count). Twin of `shaders/dot.wgsl` (per-workgroup partials, which
//! `shaders/reduce.wgsl` sums).

use super::par_plane_sum;
use super::rows::rows4;
use crate::field::VecField4;

/// `Σ_p a_p·b_p` over all four components, in f64, plane order.
pub fn dot(a: &VecField4, b: &VecField4) -> f64 {
    let d = a.dims();
    let n = d.nx * d.ny;
    par_plane_sum(d, |pl| {
        let (ar, br) = (
            rows4(a, pl * n..(pl + 1) * n),
            rows4(b, pl * n..(pl + 1) * n),
        );
        let mut s = 0.0;
        for j in 0..n {
            s += (ar[0][j] * br[0][j]
                + ar[1][j] * br[1][j]
                + ar[2][j] * br[2][j]
                + ar[3][j] * br[3][j]) as f64;
        }
        [s]
    })[0]
}
