//! The interpolation blend of docs/method.md §7: `out = (1 − α)·a + α·b`. Twin of `shaders/blend.wgsl`.

use rayon::prelude::*;

use crate::field::Field4;

/// `out = (1 − α)·a + α·b`.
pub fn blend(a: &Field4, b: &Field4, alpha: f32, out: &mut Field4) {
    assert_eq!(a.dims(), b.dims());
    assert_eq!(a.dims(), out.dims());
    out.data_mut()
        .par_iter_mut()
        .zip(a.data().par_iter().zip(b.data().par_iter()))
        .for_each(|(o, (&x, &y))| *o = (1.0 - alpha) * x + alpha * y);
}
