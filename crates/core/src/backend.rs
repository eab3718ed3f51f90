//! The [`Backend`] trait: the kernels the drivers need, as operations on buffers the
//! backend owns. The drivers (solvers, pyramid, interpolation) are written once over it;
//! [`crate::cpu::CpuBackend`] is the reference implementation and `l0flow-gpu`'s
//! `GpuBackend` the second one.
//!
//! The operations come in families, one trait each over the shared buffer types of
//! [`Buffers`]: [`MemoryOps`] (allocation, transfers, copies, the device's housekeeping),
//! [`SamplingOps`] (gradient, warps, composition, the pyramid's resampling), [`LinearOps`]
//! (the u-step's operator and CG's vector algebra), [`VStepOps`] (the L0 v-step) and
//! [`LevelSetOps`] (band, error, blend, projection and the forward splat). [`Backend`] is
//! all five, with a blanket impl, so generic code names one bound. No family method has a
//! default: a wrapper backend (`profile::Profiled`) that forgot one would not compile,
//! instead of running the default in place of the wrapped backend's own.
//!
//! Each operation is documented by its CPU twin in [`crate::kernels`]; on the GPU an
//! operation is one or more WGSL entry points (`l0flow_gpu::registry` lists them: a
//! reduction's second pass, `cg_update`'s three dispatches, `restrict_vector` once per
//! component). Reductions return f64 scalars; they are the only values read back during a
//! solve.

use crate::error::Result;
use crate::field::{Dims, Field4, Frames, VecField4};
use crate::kernels::ustep::OpParams;
use crate::solve::PcgWork;

/// The scalars PCG carries from one iteration to the next.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CgState {
    /// `r·z` (z = M⁻¹ r).
    pub rz: f64,
    /// `r·r`.
    pub rr: f64,
}

/// What one batch of [`LinearOps::cg_iterations`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CgBatch {
    /// Iterations completed (a breakdown's iteration is not counted).
    pub iterations: usize,
    /// The state after them.
    pub state: CgState,
    /// `Some(d·Ad)` when the batch stopped at a breakdown.
    pub breakdown: Option<f64>,
}

/// A backend field made from host data for a while: the host field itself, lent (the CPU
/// backend, whose fields are host fields), or a copy on the device.
pub enum Lent<'a, S> {
    /// The host field, borrowed.
    Borrowed(&'a S),
    /// A copy the backend made.
    Owned(S),
}

impl<S> std::ops::Deref for Lent<'_, S> {
    type Target = S;
    fn deref(&self) -> &S {
        match self {
            Lent::Borrowed(s) => s,
            Lent::Owned(s) => s,
        }
    }
}

/// The buffer types of a backend, which every family of operations shares.
pub trait Buffers {
    /// A scalar field on the backend.
    type Scalar;
    /// A 4-component field on the backend (one buffer per component).
    type Vector;
    /// One flag per cell (the v-step's kept cells).
    type Mask;
    /// The forward splat's integer accumulators ([`crate::kernels::splat`]).
    type Splat;
    /// A 4-component field stored in 16-bit floats, one buffer per component: PCG's
    /// vectors (`r`, `z`, `d`, `q`), which carry a scale ([`crate::kernels::half_cg`]).
    type HalfVector;
}

/// Memory: buffers made once per level and reused across iterations, transfers, copies,
/// and the device's housekeeping.
pub trait MemoryOps: Buffers {
    /// A short description, e.g. `cpu (rayon, 2 threads)`.
    fn describe(&self) -> String;

    /// A zeroed scalar field.
    fn scalar(&self, dims: Dims) -> Result<Self::Scalar>;
    /// A zeroed vector field.
    fn vector(&self, dims: Dims) -> Result<Self::Vector>;
    /// A cleared mask.
    fn mask(&self, dims: Dims) -> Result<Self::Mask>;
    /// A zeroed 16-bit vector field.
    fn half_vector(&self, dims: Dims) -> Result<Self::HalfVector>;

    /// The grid of a scalar field.
    fn scalar_dims(&self, s: &Self::Scalar) -> Dims;
    /// The grid of a vector field.
    fn vector_dims(&self, v: &Self::Vector) -> Dims;
    /// The grid of a 16-bit vector field.
    fn half_dims(&self, v: &Self::HalfVector) -> Dims;

    /// Copies a host field to the backend.
    fn upload_scalar(&self, f: &Field4) -> Result<Self::Scalar>;
    /// Moves a host field to the backend: a device backend copies it and drops the host
    /// copy; the CPU backend keeps it as it is (no copy: at 64⁴ that is 67 MB per input).
    fn upload_scalar_owned(&self, f: Field4) -> Result<Self::Scalar>;
    /// Copies a host vector field to the backend.
    fn upload_vector(&self, f: &VecField4) -> Result<Self::Vector>;
    /// Moves a host vector field to the backend, as [`MemoryOps::upload_scalar_owned`]
    /// (the frame-by-frame apply hands over a block of flows each block: 1.7 GB at 128³
    /// with the droplets' reach in time).
    fn upload_vector_owned(&self, f: VecField4) -> Result<Self::Vector>;
    /// The host vector field `f` for kernels: the CPU backend lends `f` itself (no copy:
    /// 268 MB a flow at 64⁴), a device backend uploads it.
    fn lend_vector<'a>(&self, f: &'a VecField4) -> Result<Lent<'a, Self::Vector>>
    where
        Self::Vector: 'a,
    {
        Ok(Lent::Owned(self.upload_vector(f)?))
    }
    /// Frames `range` of the host field `f`, for kernels reading frames from
    /// [`Frames::src`], and the frame of `f` the result begins at. The CPU backend lends
    /// `f` itself, whole (at 0): no copy, as the frame-by-frame apply's lookups read 20 to
    /// 75 held frames a frame at 128³; a device backend uploads the frames `range` (at
    /// `range.start`).
    fn lend_frames<'a>(
        &self,
        f: &'a Field4,
        range: std::ops::Range<usize>,
    ) -> Result<(Lent<'a, Self::Scalar>, usize)>
    where
        Self::Scalar: 'a;
    /// Copies a scalar field back to the host.
    fn download_scalar(&self, s: &Self::Scalar) -> Result<Field4>;
    /// Copies a vector field back to the host.
    fn download_vector(&self, v: &Self::Vector) -> Result<VecField4>;
    /// Moves a scalar field back to the host: the CPU backend hands over the field itself
    /// (the frame-by-frame apply gives back every output block and every refined frame's
    /// flow, each copy of which was a fresh 8–32 MiB block paged in at 128³).
    fn download_scalar_owned(&self, s: Self::Scalar) -> Result<Field4> {
        self.download_scalar(&s)
    }
    /// Moves a vector field back to the host, as [`MemoryOps::download_scalar_owned`].
    fn download_vector_owned(&self, v: Self::Vector) -> Result<VecField4> {
        self.download_vector(&v)
    }

    /// `dst = src`.
    fn copy_vector(&self, src: &Self::Vector, dst: &mut Self::Vector);
    /// `dst = 0`.
    fn zero_vector(&self, dst: &mut Self::Vector);

    /// Called by the drivers when a pyramid level's buffers are about to be dropped
    /// (the GPU backend drops its cached bind groups, the CPU backend the composition's
    /// scratch).
    fn end_level(&self);
    /// Refuses, with a message naming the need and the limit, a run that would need
    /// `bytes` of backend memory.
    fn check_memory(&self, bytes: u64) -> Result<()>;
    /// Bytes one mask cell takes on this backend.
    fn mask_bytes(&self) -> u64;
    /// Waits until every operation submitted so far has finished (a device backend queues
    /// kernels without waiting for them). Only timing needs it: reductions and downloads
    /// wait for the work they depend on anyway.
    fn finish(&self);
    /// Fails with the first asynchronous backend error (GPU validation, lost device).
    fn check(&self) -> Result<()>;
}

/// Sampling: the gradient, the warps and compositions of deformations, and the pyramid's
/// resampling.
pub trait SamplingOps: Buffers {
    /// `out = ∇ψ` ([`crate::kernels::grad`]).
    fn gradient(&self, psi: &Self::Scalar, out: &mut Self::Vector);
    /// `out(p) = ψ(p − α u(p))` ([`crate::kernels::warp`]).
    fn warp(&self, psi: &Self::Scalar, u: &Self::Vector, alpha: f32, out: &mut Self::Scalar);
    /// The warp between blocks of one animation: `psi` holds frames `f.src..`, `u` and
    /// `out` frames `f.out..` ([`crate::kernels::warp::warp_frames`]).
    fn warp_frames(
        &self,
        psi: &Self::Scalar,
        u: &Self::Vector,
        alpha: f32,
        f: Frames,
        out: &mut Self::Scalar,
    );
    /// [`SamplingOps::warp_frames`] again at the cells where `moved` is non-zero, `out`
    /// kept elsewhere ([`crate::kernels::warp::rewarp_frames`]).
    fn rewarp_frames(
        &self,
        psi: &Self::Scalar,
        u: &Self::Vector,
        moved: &Self::Vector,
        alpha: f32,
        f: Frames,
        out: &mut Self::Scalar,
    );
    /// `coarse = scale · mean of children` ([`crate::kernels::resample::restrict`]).
    fn restrict(&self, fine: &Self::Scalar, scale: f32, coarse: &mut Self::Scalar);
    /// `coarse = scale · mean of children`, per component
    /// ([`crate::kernels::resample::restrict_vector`]).
    fn restrict_vector(&self, fine: &Self::Vector, scale: f32, coarse: &mut Self::Vector);
    /// `fine = 2 · quadrilinear(coarse)` ([`crate::kernels::resample::prolong`]).
    fn prolong(&self, coarse: &Self::Vector, fine: &mut Self::Vector);
    /// `out(p) = du(p) + u1(p − du(p))` ([`crate::kernels::compose`]).
    fn compose(&self, u1: &Self::Vector, du: &Self::Vector, out: &mut Self::Vector);
}

/// Linear algebra: the u-step's matrix-free operator, its preconditioner and smoother,
/// and the vector operations of CG ([`crate::kernels::ustep`], [`crate::kernels::vecops`],
/// [`crate::kernels::dot`]).
pub trait LinearOps: Buffers {
    /// `b = g (ψs − ψt)` ([`crate::kernels::rhs::data_rhs`]).
    fn data_rhs(
        &self,
        g: &Self::Vector,
        psi_s: &Self::Scalar,
        psi_t: &Self::Scalar,
        b: &mut Self::Vector,
    );
    /// `out = A x`; returns `x·out`.
    fn apply(&self, g: &Self::Vector, p: OpParams, x: &Self::Vector, out: &mut Self::Vector)
        -> f64;
    /// `r = b − A x`; returns `r·r`.
    fn residual(
        &self,
        g: &Self::Vector,
        p: OpParams,
        b: &Self::Vector,
        x: &Self::Vector,
        r: &mut Self::Vector,
    ) -> f64;
    /// `z = M⁻¹ r`; returns `[r·z, r·r]`.
    fn precondition(
        &self,
        g: &Self::Vector,
        p: OpParams,
        r: &Self::Vector,
        z: &mut Self::Vector,
    ) -> [f64; 2];
    /// `x += α d`, `r −= α q`, `z = M⁻¹ r`; returns `[r·z, r·r]`.
    #[allow(clippy::too_many_arguments)]
    fn cg_update(
        &self,
        g: &Self::Vector,
        p: OpParams,
        alpha: f32,
        d: &Self::Vector,
        q: &Self::Vector,
        x: &mut Self::Vector,
        r: &mut Self::Vector,
        z: &mut Self::Vector,
    ) -> [f64; 2];
    /// Runs up to `n` PCG iterations from the state `s` (docs/method.md §4.3) on the 16-bit vectors
    /// of `w` (scaled by `w.scale`, so `x += α·scale·d`), stopping after the iteration
    /// that brings `r·r` to `target` or below, or at a breakdown (`d·Ad ≤ 0` or not
    /// finite, which leaves `x` as it was before that iteration).
    ///
    /// [`crate::solve::pcg::cg_iterations_on_host`] runs them with the scalars on the
    /// host (the CPU backend's); a device backend keeps α and β on the device and reads
    /// the scalars back once per batch, not twice per iteration; both stop after exactly
    /// the same iteration.
    #[allow(clippy::too_many_arguments)]
    fn cg_iterations(
        &self,
        g: &Self::Vector,
        p: OpParams,
        s: CgState,
        target: f64,
        n: usize,
        x: &mut Self::Vector,
        w: &mut PcgWork<Self::HalfVector>,
    ) -> CgBatch
    where
        Self: Sized;
    /// `dst = inv_scale · src` in 16 bits; returns `dst·dst` of the stored values
    /// ([`crate::kernels::half_cg::to_half`]).
    fn to_half(&self, src: &Self::Vector, inv_scale: f32, dst: &mut Self::HalfVector) -> f64;
    /// `dst = scale · src` ([`crate::kernels::half_cg::from_half`]).
    // Named after its twin and entry point; a backend operation takes `&self`.
    #[allow(clippy::wrong_self_convention)]
    fn from_half(&self, src: &Self::HalfVector, scale: f32, dst: &mut Self::Vector);
    /// `q = A d` on 16-bit vectors; returns `d·q` of the stored `q`.
    fn apply_half(
        &self,
        g: &Self::Vector,
        p: OpParams,
        d: &Self::HalfVector,
        q: &mut Self::HalfVector,
    ) -> f64;
    /// `r = inv_scale · (b − A x)` in 16 bits; returns `r·r` of the stored `r`.
    #[allow(clippy::too_many_arguments)]
    fn residual_half(
        &self,
        g: &Self::Vector,
        p: OpParams,
        b: &Self::Vector,
        x: &Self::Vector,
        inv_scale: f32,
        r: &mut Self::HalfVector,
    ) -> f64;
    /// `z = M⁻¹ r` on 16-bit vectors; returns `[r·z, r·r]` of the stored values.
    fn precondition_half(
        &self,
        g: &Self::Vector,
        p: OpParams,
        r: &Self::HalfVector,
        z: &mut Self::HalfVector,
    ) -> [f64; 2];
    /// `x += α_x d`, `r −= α q`, `z = M⁻¹ r` (`r`, `z`, `d`, `q` in 16 bits, `x` in f32);
    /// returns `[r·z, r·r]` of the stored values.
    #[allow(clippy::too_many_arguments)]
    fn cg_update_half(
        &self,
        g: &Self::Vector,
        p: OpParams,
        alpha: f32,
        alpha_x: f32,
        d: &Self::HalfVector,
        q: &Self::HalfVector,
        x: &mut Self::Vector,
        r: &mut Self::HalfVector,
        z: &mut Self::HalfVector,
    ) -> [f64; 2];
    /// `d = z + β d` on 16-bit vectors.
    fn xpay_half(&self, z: &Self::HalfVector, beta: f32, d: &mut Self::HalfVector);
    /// `d = z + β d`.
    fn xpay(&self, z: &Self::Vector, beta: f32, d: &mut Self::Vector);
    /// `y += α x` ([`crate::kernels::vecops::axpy`]).
    fn axpy_vector(&self, alpha: f32, x: &Self::Vector, y: &mut Self::Vector);
    /// `Σ a·b`.
    fn dot(&self, a: &Self::Vector, b: &Self::Vector) -> f64;
    /// `out = (a + b) / 2` (the mean gradient).
    fn mean_vector(&self, a: &Self::Vector, b: &Self::Vector, out: &mut Self::Vector);
    /// One damped block-Jacobi sweep `out = (1 − ω) x + ω M⁻¹ (b + β Σ_n x_n)`.
    fn jacobi_sweep(
        &self,
        g: &Self::Vector,
        p: OpParams,
        omega: f32,
        b: &Self::Vector,
        x: &Self::Vector,
        out: &mut Self::Vector,
    );
    /// True when every value of `v` is finite (a divergence guard).
    fn all_finite(&self, v: &Self::Vector) -> bool;
}

/// The L0 v-step (docs/method.md §4.2, [`crate::kernels::vstep`]).
pub trait VStepOps: Buffers {
    /// The v-step mask for `threshold = β_S/β_A`; returns the number of kept cells.
    fn vstep_mask(&self, u: &Self::Vector, threshold: f32, mask: &mut Self::Mask) -> usize;
    /// `b += β_A Dᵀv`.
    fn add_dtv(&self, u: &Self::Vector, mask: &Self::Mask, beta_a: f32, b: &mut Self::Vector);
}

/// Level sets: the narrow band, the error metric, the blend of an in-between, the
/// projection step, and the forward splat that carries a flow to time α.
pub trait LevelSetOps: Buffers {
    /// `out = clamp(ψ, −b, b)` ([`crate::kernels::band`]).
    fn clamp_band(&self, psi: &Self::Scalar, band: f32, out: &mut Self::Scalar);
    /// Error (docs/method.md §6) in percent ([`crate::kernels::metric`]).
    fn error(&self, a: &Self::Scalar, b: &Self::Scalar) -> f64;
    /// `out = (1 − α) a + α b` ([`crate::kernels::blend`]).
    fn blend(&self, a: &Self::Scalar, b: &Self::Scalar, alpha: f32, out: &mut Self::Scalar);
    /// The projection correction ([`crate::kernels::project`]).
    fn project_step(
        &self,
        warped: &Self::Scalar,
        target: &Self::Scalar,
        band: f32,
        max_step: f32,
        out: &mut Self::Vector,
    );
    /// Cleared splat accumulators for `dims` whose sources' `ψ` are at most `ceiling`
    /// ([`crate::kernels::splat::SplatBuffers::with_ceiling`]; `NO_CEILING` where unknown).
    fn splat(&self, dims: Dims, ceiling: f32) -> Result<Self::Splat>;
    /// The key pass ([`crate::kernels::splat::splat_key`]): sources `psi`, `u` hold frames
    /// `f.src..`, the splat frames `f.out..`.
    fn splat_key(
        &self,
        s: &mut Self::Splat,
        psi: &Self::Scalar,
        u: &Self::Vector,
        shift: f32,
        f: Frames,
    );
    /// The accumulation pass ([`crate::kernels::splat::splat_accumulate`]), blocks as in
    /// [`LevelSetOps::splat_key`].
    #[allow(clippy::too_many_arguments)]
    fn splat_accumulate(
        &self,
        s: &mut Self::Splat,
        psi: &Self::Scalar,
        u: &Self::Vector,
        shift: f32,
        gain: f32,
        accept: f32,
        f: Frames,
    );
    /// The key pass for a list of sources ([`crate::kernels::splat::splat_key_list`]):
    /// source `i` is the cell `at(i)` of the animation, with `psi[i]` and `u(i)`; fields of
    /// `Dims::new(n, 1, 1, 1)`.
    #[allow(clippy::too_many_arguments)]
    fn splat_key_list(
        &self,
        s: &mut Self::Splat,
        psi: &Self::Scalar,
        at: &Self::Vector,
        u: &Self::Vector,
        shift: f32,
        f: Frames,
    );
    /// The accumulation pass for a list of sources
    /// ([`crate::kernels::splat::splat_accumulate_list`]), as [`LevelSetOps::splat_key_list`].
    #[allow(clippy::too_many_arguments)]
    fn splat_accumulate_list(
        &self,
        s: &mut Self::Splat,
        psi: &Self::Scalar,
        at: &Self::Vector,
        u: &Self::Vector,
        shift: f32,
        gain: f32,
        accept: f32,
        f: Frames,
    );
    /// Cleared splat accumulators for `dims` with sums for `fields` carried displacement
    /// fields ([`crate::kernels::splat::SplatBuffers::with_fields`]), sources at most
    /// `ceiling` as in [`LevelSetOps::splat`].
    fn splat_fields(&self, dims: Dims, ceiling: f32, fields: usize) -> Result<Self::Splat>;
    /// The accumulation pass of a splat carrying several displacement fields at once, over
    /// a whole animation ([`crate::kernels::splat::splat_carry`]): sources land at
    /// `p − land(p)` and carry, in field `k`, `land(p) − carried[k](p)` (`land(p)` where
    /// `carried[k]` is `None`).
    fn splat_carry(
        &self,
        s: &mut Self::Splat,
        psi: &Self::Scalar,
        land: &Self::Vector,
        carried: &[Option<&Self::Vector>],
        accept: f32,
    );
    /// Field `k` of a [`LevelSetOps::splat_carry`], NaN at holes
    /// ([`crate::kernels::splat::splat_resolve_field`]).
    fn splat_resolve_field(&self, s: &Self::Splat, k: usize, out: &mut Self::Vector);
    /// The carried flow, NaN at holes ([`crate::kernels::splat::splat_resolve`]).
    fn splat_resolve(&self, s: &Self::Splat, out: &mut Self::Vector);
    /// One hole-filling pass ([`crate::kernels::splat::fill_holes`]).
    fn fill_holes(
        &self,
        src: &Self::Vector,
        fallback: Option<&Self::Vector>,
        out: &mut Self::Vector,
    );
    /// `passes` hole-filling passes on `u`, the last with `fallback`: the bits of
    /// [`LevelSetOps::fill_holes`] back and forth through a second vector
    /// ([`crate::kernels::splat::fill_holes_in_place`] on the CPU, which needs none).
    fn fill_holes_passes(
        &self,
        u: &mut Self::Vector,
        passes: usize,
        fallback: &Self::Vector,
    ) -> Result<()>;
}

/// A compute backend: every family of operations. Implement the families; this trait
/// comes with them.
pub trait Backend: MemoryOps + SamplingOps + LinearOps + VStepOps + LevelSetOps {}

impl<T: MemoryOps + SamplingOps + LinearOps + VStepOps + LevelSetOps> Backend for T {}

/// The traits to bring into scope to call backend operations on a concrete backend
/// (generic code bound by [`Backend`] needs none of them).
pub mod prelude {
    pub use super::{
        Backend, Buffers, Lent, LevelSetOps, LinearOps, MemoryOps, SamplingOps, VStepOps,
    };
}
