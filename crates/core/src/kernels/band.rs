//! Narrow-band clamp of a level set (docs/method.md §1). Twin of `shaders/band.wgsl`.

use rayon::prelude::*;

use crate::field::Field4;

/// `out = clamp(ψ, −b, b)`.
pub fn clamp_band(psi: &Field4, band: f32, out: &mut Field4) {
    assert_eq!(psi.dims(), out.dims());
    out.data_mut()
        .par_iter_mut()
        .zip(psi.data().par_iter())
        .for_each(|(o, &v)| *o = v.clamp(-band, band));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Dims;

    #[test]
    fn clamps() {
        let f = Field4::from_vec(Dims::new(4, 1, 1, 1), vec![-7.0, -1.0, 2.5, 5.0]).unwrap();
        let mut o = Field4::zeros(f.dims());
        clamp_band(&f, 3.0, &mut o);
        assert_eq!(o.data(), &[-3.0, -1.0, 2.5, 3.0]);
    }
}
