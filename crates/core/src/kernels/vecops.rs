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

/// `y += α x` (the drivers' linear combinations of flows, [`crate::space`]).
pub fn axpy(alpha: f32, x: &VecField4, y: &mut VecField4) {
    assert_eq!(x.dims(), y.dims(), "axpy: dims");
    for c in 0..4 {
        y.comp_mut(c)
            .par_chunks_mut(1 << 14)
            .zip(x.comp(c).par_chunks(1 << 14))
            .for_each(|(y, x)| y.iter_mut().zip(x).for_each(|(y, x)| *y += alpha * x));
    }
}

/// True when every value of `v` is finite.
///
/// Chunk by chunk, each chunk tested without an early exit (a branch-free fold the
/// compiler vectorises): rayon's `all` item by item tested its stop flag every element,
/// measured 33 % of the copy bandwidth at 64⁴. A non-finite value is rare and stops the
/// solve, so skipping the rest of its chunk would save nothing.
pub fn all_finite(v: &VecField4) -> bool {
    v.comps().iter().all(|c| {
        c.par_chunks(1 << 14)
            .all(|c| c.iter().fold(true, |ok, x| ok & x.is_finite()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Dims;

    /// One NaN or infinity anywhere — the first or last cell of a chunk or a component —
    /// makes the field not finite; the largest finite values do not.
    #[test]
    fn all_finite_finds_any_non_finite_value() {
        // 40 000 cells a component: more than two chunks, the last one partial.
        let d = Dims::new(25, 40, 8, 5);
        let mut v = VecField4::from_fn(d, |[x, y, z, t]| {
            glam::Vec4::new(x as f32, -(y as f32), z as f32 * 1e-3, t as f32)
        });
        v.comp_mut(1)[7] = f32::MAX;
        v.comp_mut(2)[9] = -f32::MAX;
        assert!(all_finite(&v));
        let n = d.len();
        for (c, i) in [
            (0, 0),
            (3, n - 1),
            (2, (1 << 14) - 1),
            (1, 1 << 14),
            (0, n / 2),
        ] {
            for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
                let mut w = v.clone();
                w.comp_mut(c)[i] = bad;
                assert!(!all_finite(&w), "{bad} at component {c} cell {i}");
            }
        }
    }
}
