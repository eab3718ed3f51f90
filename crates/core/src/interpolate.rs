//! In-between animations (SPEC §7), two schemes:
//!
//! - [`Scheme::Material`] (the default) follows the material. `u12` lives on ψ2's grid: the
//!   material of ψ2's `p` came from `p − u12(p)` and sits at `q = p − (1 − α)·u12(p)` at
//!   time α. The flow is carried there by a forward splat ([`crate::kernels::splat`]:
//!   collisions resolved by the material — liquid before air — holes filled from their
//!   neighbours), giving `u_α`, and both ends are sampled along it:
//!   `ψ_α(q) = (1 − α)·ψ1(q − α·u_α(q)) + α·ψ2(q + (1 − α)·u_α(q))`. Two-way, `u21`'s
//!   material (ψ1's `p`, at `p − α·u21(p)`, vector `−u21`) is splatted into the same
//!   `u_α`: one flow for both ends, so two slightly misplaced drops are not averaged into
//!   a smaller one. One-way: `ψ1(q − α·u_α(q))`. The t component is carried like the
//!   others (the registration is 4D: material also moves in time).
//! - [`Scheme::Scaled`], the paper's: `(1 − α)·W(ψ1, u12, α) + α·W(ψ2, u21, 1 − α)`, or
//!   one-way `W(ψ1, u12, α)`. It reads `u12` at `p`, the flow of whatever is at `p` in ψ2,
//!   so a drop half-way along its path shrinks or vanishes.

use serde::{Deserialize, Serialize};

use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::field::{Dims, Field4, VecField4};

/// How an in-between is made.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scheme {
    /// Follow the material: the flow carried to time α, both ends sampled along it.
    #[default]
    Material,
    /// The paper's scaled backward warp.
    Scaled,
}

impl std::str::FromStr for Scheme {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "material" => Ok(Scheme::Material),
            "scaled" => Ok(Scheme::Scaled),
            _ => Err(format!(
                "unknown scheme {s:?} (expected material or scaled)"
            )),
        }
    }
}

impl std::fmt::Display for Scheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Scheme::Material => "material",
            Scheme::Scaled => "scaled",
        })
    }
}

/// Sources within this many cells (in ψ) of a cell's most liquid one are averaged there
/// (0.5–4 measured within 1 % of each other on the droplets pair: docs/tuning.md §11).
pub const ACCEPT: f32 = 1.0;
/// Hole-filling passes; what is left takes `u12` at the cell.
pub const FILL_PASSES: usize = 4;

/// `alpha` is a weight of an in-between: in [0, 1].
pub fn check_alpha(alpha: f32) -> Result<()> {
    if (0.0..=1.0).contains(&alpha) {
        Ok(())
    } else {
        Err(Error::invalid(format!(
            "alpha must be in [0, 1], got {alpha}"
        )))
    }
}

/// The in-between animation at weight `alpha` ∈ [0, 1] with the default
/// ([`Scheme::Material`]) scheme; two-way when `u21` is given.
pub fn interpolate<B: Backend>(
    be: &B,
    a: &Field4,
    b: &Field4,
    u12: &VecField4,
    u21: Option<&VecField4>,
    alpha: f32,
) -> Result<Field4> {
    interpolate_with(be, a, b, u12, u21, alpha, Scheme::default())
}

/// The flow at time α, in u12's sense, on the common grid: `u12`'s material (and `u21`'s,
/// two-way) splatted to where it is at α, holes filled, the rest from `u12`.
pub fn carried_flow<B: Backend>(
    be: &B,
    a: &B::Scalar,
    b: &B::Scalar,
    u12: &B::Vector,
    u21: Option<&B::Vector>,
    alpha: f32,
    dims: Dims,
) -> Result<B::Vector> {
    let mut s = be.splat(dims)?;
    be.splat_key(&mut s, b, u12, 1.0 - alpha);
    if let Some(v) = u21 {
        be.splat_key(&mut s, a, v, alpha);
    }
    be.splat_accumulate(&mut s, b, u12, 1.0 - alpha, 1.0, ACCEPT);
    if let Some(v) = u21 {
        be.splat_accumulate(&mut s, a, v, alpha, -1.0, ACCEPT);
    }
    let mut ua = be.vector(dims)?;
    be.splat_resolve(&s, &mut ua);
    drop(s);
    let mut tmp = be.vector(dims)?;
    for k in 0..FILL_PASSES {
        let last = k + 1 == FILL_PASSES;
        be.fill_holes(&ua, last.then_some(u12), &mut tmp);
        std::mem::swap(&mut ua, &mut tmp);
    }
    Ok(ua)
}

/// The in-between animation at weight `alpha` ∈ [0, 1] by `scheme`; two-way when `u21`
/// is given.
///
/// ```
/// use l0flow_core::{cpu::CpuBackend, interpolate::{interpolate_with, Scheme}, Dims, Field4, VecField4};
/// let d = Dims::new(8, 1, 1, 1);
/// let a = Field4::from_fn(d, |[x, ..]| x as f32 - 3.0);
/// let b = Field4::from_fn(d, |[x, ..]| x as f32 - 5.0);
/// let mut u = VecField4::zeros(d);
/// u.comp_mut(0).fill(2.0); // a moves +2 cells onto b
/// for scheme in [Scheme::Material, Scheme::Scaled] {
///     let half = interpolate_with(&CpuBackend, &a, &b, &u, None, 0.5, scheme).unwrap();
///     assert!(half.get(4, 0, 0, 0).abs() < 1e-3); // surface half-way, at x = 4
/// }
/// ```
pub fn interpolate_with<B: Backend>(
    be: &B,
    a: &Field4,
    b: &Field4,
    u12: &VecField4,
    u21: Option<&VecField4>,
    alpha: f32,
    scheme: Scheme,
) -> Result<Field4> {
    let d = a.dims();
    check_alpha(alpha)?;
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
    if scheme == Scheme::Scaled {
        be.warp(&ga, &gu, alpha, &mut wa);
        let Some(u21) = u21 else {
            return be.download_scalar(&wa);
        };
        let (gb, gv) = (be.upload_scalar(b)?, be.upload_vector(u21)?);
        let mut wb = be.scalar(d)?;
        be.warp(&gb, &gv, 1.0 - alpha, &mut wb);
        let mut out = be.scalar(d)?;
        be.blend(&wa, &wb, alpha, &mut out);
        return be.download_scalar(&out);
    }
    let gb = be.upload_scalar(b)?;
    let gv = u21.map(|v| be.upload_vector(v)).transpose()?;
    let ua = carried_flow(be, &ga, &gb, &gu, gv.as_ref(), alpha, d)?;
    drop((gu, gv));
    be.warp(&ga, &ua, alpha, &mut wa);
    if u21.is_none() {
        return be.download_scalar(&wa);
    }
    // ψ2 sampled forward along the same flow: ψ2(q + (1 − α)·u_α(q)).
    let mut wb = be.scalar(d)?;
    be.warp(&gb, &ua, alpha - 1.0, &mut wb);
    let mut out = be.scalar(d)?;
    be.blend(&wa, &wb, alpha, &mut out);
    be.download_scalar(&out)
}
