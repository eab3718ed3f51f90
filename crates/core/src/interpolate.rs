//! In-between animations (docs/method.md §7), two schemes:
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
use crate::field::{Dims, Field4, Frames, VecField4};
pub use crate::kernels::splat::NO_CEILING;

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
/// (0.5–4 measured within 1 % of each other on the droplets pair: docs/defaults.md §11).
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

/// The cross-fade `(1 − α) a + α b` on the host: the baseline an in-between is measured
/// against (docs/method.md §7's blend without a flow).
pub fn cross_fade(a: &Field4, b: &Field4, alpha: f32) -> Field4 {
    let mut out = Field4::zeros(a.dims());
    crate::kernels::blend::blend(a, b, alpha, &mut out);
    out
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

/// A flow pair on one block of frames: `u12` and, two-way, `u21`.
pub struct Flows<'a, V> {
    /// The deformation A → B (on B's grid).
    pub u12: &'a V,
    /// The deformation B → A (on A's grid), two-way.
    pub u21: Option<&'a V>,
}

impl<V> Clone for Flows<'_, V> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<V> Copy for Flows<'_, V> {}

/// Sources of the splat given as a list rather than as frames: source `i` is the cell
/// `at(i)` of the animation (x, y, z and t in its time), with level set `psi[i]` and flow
/// `u(i)` ([`crate::kernels::splat::splat_key_list`]); fields of `Dims::new(n, 1, 1, 1)`.
/// The frame-by-frame path gives a block the few far-moving sources of frames outside its
/// dense window this way.
pub struct Listed<'a, S, V> {
    /// ψ at each source.
    pub psi: &'a S,
    /// Each source's cell.
    pub at: &'a V,
    /// Each source's flow.
    pub u: &'a V,
}

/// What a block's splat carries to time α: the flows on a block of source frames
/// (`src..`) of `a` and `b`, and sources of other frames as lists, in each direction.
pub struct SplatSources<'a, S, V> {
    /// A's source frames (ψ1: the material of u21).
    pub a: &'a S,
    /// B's source frames (ψ2: the material of u12).
    pub b: &'a S,
    /// The flows on those frames.
    pub flows: Flows<'a, V>,
    /// The animation frame of the source frames' first.
    pub src: usize,
    /// Listed sources of u12 (on B's grid), from frames outside `src..`.
    pub listed12: Option<Listed<'a, S, V>>,
    /// Listed sources of u21 (on A's grid), two-way.
    pub listed21: Option<Listed<'a, S, V>>,
    /// No source's level set exceeds it: the sources at it, far air, write no key
    /// ([`crate::kernels::splat::SplatBuffers::with_ceiling`]; the result is the same for
    /// any such bound, [`NO_CEILING`] included, only its time is not).
    pub ceiling: f32,
}

/// The flow at time α, in u12's sense, on the output block (`f.out..` of `f.nt` frames,
/// `out` cells): the material of `src` splatted to where it is at α, holes filled, the
/// rest from `fallback` (u12 on the output block).
pub fn carried_flow<B: Backend>(
    be: &B,
    src: &SplatSources<'_, B::Scalar, B::Vector>,
    fallback: &B::Vector,
    alpha: f32,
    f: Frames,
    out: Dims,
) -> Result<B::Vector> {
    let mut carry = Carry::new(be, alpha, f, out, src.ceiling)?;
    for pass in [Pass::Key, Pass::Accumulate] {
        carry.add(be, pass, Dir::U12, src.b, src.flows.u12, src.src);
        if let Some(l) = &src.listed12 {
            carry.add_list(be, pass, Dir::U12, l);
        }
        if let Some(v) = src.flows.u21 {
            carry.add(be, pass, Dir::U21, src.a, v, src.src);
        }
        if let Some(l) = &src.listed21 {
            carry.add_list(be, pass, Dir::U21, l);
        }
    }
    carry.finish(be, fallback)
}

/// A pass of the splat: every source's key before any source's accumulation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pass {
    /// Each cell keeps the most liquid source that reaches it.
    Key,
    /// The sources near a cell's key add their flows there.
    Accumulate,
}

/// Whose material a splat carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dir {
    /// u12's, on ψ2's grid: shift 1 − α, gain +1.
    U12,
    /// u21's, on ψ1's grid: shift α, gain −1 (its vector in u12's sense is −u21).
    U21,
}

/// [`carried_flow`]'s splat for a caller that gives its sources a block at a time, in any
/// order and blocks of any length: the result depends only on which sources were added in
/// each pass (the sums are integers), so the frame-by-frame in-between adds its window one
/// frame at a time rather than holding it as one block.
pub struct Carry<B: Backend> {
    splat: B::Splat,
    alpha: f32,
    f: Frames,
    out: Dims,
}

impl<B: Backend> Carry<B> {
    /// An empty splat onto the output block `f.out..` (`out` cells) of sources whose
    /// level set is at most `ceiling` ([`SplatSources::ceiling`]).
    pub fn new(be: &B, alpha: f32, f: Frames, out: Dims, ceiling: f32) -> Result<Self> {
        Ok(Carry {
            splat: be.splat(out, ceiling)?,
            alpha,
            f,
            out,
        })
    }

    fn shift_gain(&self, dir: Dir) -> (f32, f32) {
        match dir {
            Dir::U12 => (1.0 - self.alpha, 1.0),
            Dir::U21 => (self.alpha, -1.0),
        }
    }

    /// Adds, in `pass`, the sources of frames `src..` with level set `psi` and flow `u`.
    pub fn add(
        &mut self,
        be: &B,
        pass: Pass,
        dir: Dir,
        psi: &B::Scalar,
        u: &B::Vector,
        src: usize,
    ) {
        let (shift, gain) = self.shift_gain(dir);
        let fs = Frames { src, ..self.f };
        match pass {
            Pass::Key => be.splat_key(&mut self.splat, psi, u, shift, fs),
            Pass::Accumulate => {
                be.splat_accumulate(&mut self.splat, psi, u, shift, gain, ACCEPT, fs)
            }
        }
    }

    /// Adds, in `pass`, listed sources.
    pub fn add_list(&mut self, be: &B, pass: Pass, dir: Dir, l: &Listed<'_, B::Scalar, B::Vector>) {
        let (shift, gain) = self.shift_gain(dir);
        let (s, f) = (&mut self.splat, self.f);
        match pass {
            Pass::Key => be.splat_key_list(s, l.psi, l.at, l.u, shift, f),
            Pass::Accumulate => {
                be.splat_accumulate_list(s, l.psi, l.at, l.u, shift, gain, ACCEPT, f)
            }
        }
    }

    /// The carried flow: the splat resolved, holes filled, the rest from `fallback`.
    pub fn finish(self, be: &B, fallback: &B::Vector) -> Result<B::Vector> {
        let mut ua = be.vector(self.out)?;
        be.splat_resolve(&self.splat, &mut ua);
        drop(self.splat);
        be.fill_holes_passes(&mut ua, FILL_PASSES, fallback)?;
        Ok(ua)
    }
}

/// The flows an in-between block is made from, by scheme.
pub enum BlockFlows<'a, S, V> {
    /// The scaled scheme warps along the flows on the output block.
    Scaled(Flows<'a, V>),
    /// The material scheme splats its sources, and falls back to `u12` on the output
    /// block where no material lands.
    Material {
        /// What the splat carries.
        sources: SplatSources<'a, S, V>,
        /// `u12` on the output block.
        fallback: &'a V,
    },
}

/// The in-between frames of one output block (`f.out..`, `out` cells) from blocks of the
/// inputs: the one place an in-between is made. The whole-animation path
/// ([`interpolate_with`]) calls it once with every frame ([`Frames::whole`]); the
/// frame-by-frame path ([`crate::resolution::interpolate_stream`]) once per block of
/// output frames, with the source frames their lookups reach. `a` and `b` hold the
/// source frames `f.src..` the warps sample (the splat's sources are their own blocks,
/// [`SplatSources`]). Two-way when the flows hold `u21`.
pub fn interpolate_block<B: Backend>(
    be: &B,
    a: &B::Scalar,
    b: &B::Scalar,
    flows: BlockFlows<'_, B::Scalar, B::Vector>,
    alpha: f32,
    f: Frames,
    out: Dims,
) -> Result<B::Scalar> {
    check_alpha(alpha)?;
    match flows {
        BlockFlows::Scaled(at_out) => {
            let mut wa = be.scalar(out)?;
            be.warp_frames(a, at_out.u12, alpha, f, &mut wa);
            let Some(u21) = at_out.u21 else { return Ok(wa) };
            let mut wb = be.scalar(out)?;
            be.warp_frames(b, u21, 1.0 - alpha, f, &mut wb);
            let mut blended = be.scalar(out)?;
            be.blend(&wa, &wb, alpha, &mut blended);
            Ok(blended)
        }
        BlockFlows::Material { sources, fallback } => {
            let ua = carried_flow(be, &sources, fallback, alpha, f, out)?;
            let two_way = sources.flows.u21.is_some();
            sample_along(be, a, b, &ua, two_way, alpha, f, f, out)
        }
    }
}

/// The material scheme's in-between on the output block (`f.out..`, `out` cells) along
/// the carried flow `ua`: `(1 − α)·ψ1(q − α·u_α(q)) + α·ψ2(q + (1 − α)·u_α(q))`, or
/// one-way `ψ1(q − α·u_α(q))`; `a` holds frames `fa.src..` and `b` frames `fb.src..`
/// (the same output block, `fa.out..`).
#[allow(clippy::too_many_arguments)]
pub fn sample_along<B: Backend>(
    be: &B,
    a: &B::Scalar,
    b: &B::Scalar,
    ua: &B::Vector,
    two_way: bool,
    alpha: f32,
    fa: Frames,
    fb: Frames,
    out: Dims,
) -> Result<B::Scalar> {
    let mut wa = be.scalar(out)?;
    be.warp_frames(a, ua, alpha, fa, &mut wa);
    if !two_way {
        return Ok(wa);
    }
    // ψ2 sampled forward along the same flow: ψ2(q + (1 − α)·u_α(q)).
    let mut wb = be.scalar(out)?;
    be.warp_frames(b, ua, alpha - 1.0, fb, &mut wb);
    let mut blended = be.scalar(out)?;
    be.blend(&wa, &wb, alpha, &mut blended);
    Ok(blended)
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
    Ok(whole(be, a, b, u12, u21, alpha, scheme, false)?.0)
}

/// The material in-between at `alpha` and the flow at time α it was sampled along, `u_α`
/// (in u12's sense: at `q`, A's material came from `q − α·u_α(q)` and B's from
/// `q + (1 − α)·u_α(q)`): what carries the rest of a take — particles, velocities — to the
/// in-between the way its level set went ([`crate::blender`]).
pub fn interpolate_carried<B: Backend>(
    be: &B,
    a: &Field4,
    b: &Field4,
    u12: &VecField4,
    u21: Option<&VecField4>,
    alpha: f32,
) -> Result<(Field4, VecField4)> {
    let (psi, ua) = whole(be, a, b, u12, u21, alpha, Scheme::Material, true)?;
    Ok((
        psi,
        ua.expect("the material scheme keeps its flow when asked"),
    ))
}

/// The whole-animation in-between, and the carried flow when `keep_flow` (material).
#[allow(clippy::too_many_arguments)]
fn whole<B: Backend>(
    be: &B,
    a: &Field4,
    b: &Field4,
    u12: &VecField4,
    u21: Option<&VecField4>,
    alpha: f32,
    scheme: Scheme,
    keep_flow: bool,
) -> Result<(Field4, Option<VecField4>)> {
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
    // Lent, not copied, where the backend can read the host's fields (the CPU: 670 MB of
    // fresh copies at 64⁴ two-way, each α, before).
    let (ga, _) = be.lend_frames(a, 0..d.nt)?;
    let (gb, _) = be.lend_frames(b, 0..d.nt)?;
    let gu = be.lend_vector(u12)?;
    let gv = u21.map(|v| be.lend_vector(v)).transpose()?;
    let (ga, gb, gu) = (&*ga, &*gb, &*gu);
    // One block: the whole animation is its own source and output.
    let at = Flows {
        u12: gu,
        u21: gv.as_deref(),
    };
    let flows = match scheme {
        Scheme::Scaled => BlockFlows::Scaled(at),
        Scheme::Material => BlockFlows::Material {
            sources: SplatSources {
                a: ga,
                b: gb,
                flows: at,
                src: 0,
                listed12: None,
                listed21: None,
                // The splat's sources are B's cells, and two-way A's too.
                ceiling: if u21.is_some() {
                    a.max_value().max(b.max_value())
                } else {
                    b.max_value()
                },
            },
            fallback: gu,
        },
    };
    let f = Frames::whole(d.nt);
    if let (true, BlockFlows::Material { sources, fallback }) = (keep_flow, &flows) {
        // interpolate_block's material branch, with its flow kept.
        let ua = carried_flow(be, sources, fallback, alpha, f, d)?;
        let out = sample_along(be, ga, gb, &ua, gv.is_some(), alpha, f, f, d)?;
        return Ok((
            be.download_scalar_owned(out)?,
            Some(be.download_vector_owned(ua)?),
        ));
    }
    let out = interpolate_block(be, ga, gb, flows, alpha, f, d)?;
    Ok((be.download_scalar_owned(out)?, None))
}
