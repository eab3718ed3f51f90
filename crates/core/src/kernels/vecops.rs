//! Element-wise vector-field operations of the drivers and of CG. Twin of
//! `shaders/vecops.wgsl` (whose `axpy` is the x/r part of [`super::ustep::cg_update`]);
//! `all_finite` runs as a dot product on the GPU (`|v|²` is finite exactly when every
//! component is).

use rayon::prelude::*;

use crate::field::VecField4;

/// `out = (a + b) / 2` (the mean gradient).
pub fn mean_vector(a: &VecField4, b: &VecField4, out: &mut VecField4) {
    for c in 0..4 {
        out.comp_mut(c)
            .par_iter_mut()
            .zip(a.comp(c).par_iter().zip(b.comp(c).par_iter()))
            .for_each(|(o, (x, y))| *o = 0.5 * (x + y));
    }
}

/// `p = z + β p` (the CG direction update).
pub fn xpay(z: &VecField4, beta: f32, p: &mut VecField4) {
    for c in 0..4 {
        p.comp_mut(c)
            .par_chunks_mut(1 << 14)
            .zip(z.comp(c).par_chunks(1 << 14))
            .for_each(|(p, z)| p.iter_mut().zip(z).for_each(|(p, z)| *p = z + beta * *p));
    }
}

/// True when every value of `v` is finite.
pub fn all_finite(v: &VecField4) -> bool {
    (0..4).all(|c| v.comp(c).par_iter().all(|x| x.is_finite()))
}
