//! In-between animations (SPEC §7):
//! `ψ_α = (1 − α)·W(ψ1, u12, α) + α·W(ψ2, u21, 1 − α)`, or one-way `W(ψ1, u12, α)`.

use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::field::{Field4, VecField4};

/// The in-between animation at weight `alpha` ∈ [0, 1]; two-way when `u21` is given.
///
/// ```
/// use l0flow_core::{cpu::CpuBackend, interpolate::interpolate, Dims, Field4, VecField4};
/// let d = Dims::new(8, 1, 1, 1);
/// let a = Field4::from_fn(d, |[x, ..]| x as f32 - 3.0);
/// let b = Field4::from_fn(d, |[x, ..]| x as f32 - 5.0);
/// let mut u = VecField4::zeros(d);
/// u.comp_mut(0).fill(2.0); // a moves +2 cells onto b
/// let half = interpolate(&CpuBackend, &a, &b, &u, None, 0.5).unwrap();
/// assert!((half.get(4, 0, 0, 0) - 0.0).abs() < 1e-6); // surface half-way, at x = 4
/// ```
pub fn interpolate<B: Backend>(
    be: &B,
    a: &Field4,
    b: &Field4,
    u12: &VecField4,
    u21: Option<&VecField4>,
    alpha: f32,
) -> Result<Field4> {
    let d = a.dims();
    if !(0.0..=1.0).contains(&alpha) {
        return Err(Error::invalid(format!(
            "alpha must be in [0, 1], got {alpha}"
        )));
    }
    if b.dims() != d || u12.dims() != d || u21.is_some_and(|u| u.dims() != d) {
        return Err(Error::invalid(format!(
            "interpolate: A is {d}, B is {}, flow(s) {}{} — all must match",
            b.dims(),
            u12.dims(),
            u21.map(|u| format!(" and {}", u.dims()))
                .unwrap_or_default()
        )));
    }
    let (ga, gu) = (be.upload_scalar(a)?, be.upload_vector(u12)?);
    let mut wa = be.scalar(d)?;
    be.warp(&ga, &gu, alpha, &mut wa);
    let Some(u21) = u21 else {
        return be.download_scalar(&wa);
    };
    let (gb, gv) = (be.upload_scalar(b)?, be.upload_vector(u21)?);
    let mut wb = be.scalar(d)?;
    be.warp(&gb, &gv, 1.0 - alpha, &mut wb);
    let mut out = be.scalar(d)?;
    be.blend(&wa, &wb, alpha, &mut out);
    be.download_scalar(&out)
}
