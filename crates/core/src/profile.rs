//! Per-kernel time and memory traffic of a real run: [`Profiled`] wraps any [`Backend`],
//! forwards every operation to it, waits for each one to finish
//! ([`MemoryOps::finish`]), and adds up calls, seconds and bytes per kernel.
//!
//! The forwarding is generated (`forward!`): each family's methods are listed once,
//! with the bytes a timed one moves, and the same list makes [`OPERATIONS`], the name of
//! every backend operation by family. The families have no default methods, so a method
//! missing from a list fails to compile rather than running a default in place of the
//! wrapped backend's.
//!
//! Bytes are each kernel's minimum traffic per cell ([`traffic`]): every input read once,
//! every output written once, neighbours and gathers assumed to hit the cache. Achieved
//! bytes per second against the machine's copy bandwidth says how close a kernel is to
//! the memory bound these kernels live under.
//!
//! Waiting after every kernel serialises a device backend's queue, so a profiled GPU run
//! is slower than a plain one; the per-kernel split is what it is for.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::time::Instant;

use crate::backend::{
    Backend, Buffers, CgBatch, CgState, Lent, LevelSetOps, LinearOps, MemoryOps, SamplingOps,
    VStepOps,
};
use crate::error::Result;
use crate::field::{Dims, Field4, Frames, VecField4};
use crate::kernels::ustep::OpParams;
use crate::solve::PcgWork;

/// Minimum bytes moved per cell by each kernel, f32 data, with a 1-byte mask (the CPU's;
/// the GPU's mask is 4 bytes, see [`MemoryOps::mask_bytes`]). A scalar field is 4 bytes a
/// cell, a vector field 16, a 16-bit vector field (PCG's) 8.
pub mod traffic {
    /// `dst = src` (vector): read 16, write 16.
    pub const COPY_VECTOR: u64 = 32;
    /// `dst = 0` (vector): write 16.
    pub const ZERO_VECTOR: u64 = 16;
    /// Band clamp: read 4, write 4.
    pub const CLAMP_BAND: u64 = 8;
    /// Gradient: read ψ 4 (neighbours cached), write 16.
    pub const GRADIENT: u64 = 20;
    /// Mean of two vectors: read 32, write 16.
    pub const MEAN_VECTOR: u64 = 48;
    /// Warp: read u 16 and ψ 4 (the 16 taps cached), write 4.
    pub const WARP: u64 = 24;
    /// Re-warp where the flow moved: read `moved` 16 (the moved cells' warps, a few
    /// percent of a frame, not counted).
    pub const REWARP: u64 = 16;
    /// Restriction, per fine cell: read 4, write 4/16.
    pub const RESTRICT: f64 = 4.25;
    /// Prolongation, per fine cell: read 16/16 of the coarse vector, write 16.
    pub const PROLONG: u64 = 17;
    /// Composition: read du 16 and u1 16 (taps cached), write 16.
    pub const COMPOSE: u64 = 48;
    /// Error (docs/method.md §6): read two scalars.
    pub const ERROR: u64 = 8;
    /// Blend: read two scalars, write one.
    pub const BLEND: u64 = 12;
    /// Projection step: read two scalars, write a vector.
    pub const PROJECT_STEP: u64 = 24;
    /// Data right-hand side: read g 16, ψs 4, ψt 4, write 16.
    pub const DATA_RHS: u64 = 40;
    /// Operator apply (+ `x·Ax`): read g 16, x 16 (neighbours cached), write 16.
    pub const APPLY: u64 = 48;
    /// Residual: read g, b, x (48), write r 16.
    pub const RESIDUAL: u64 = 64;
    /// Preconditioner: read g, r (32), write z 16.
    pub const PRECONDITION: u64 = 48;
    /// Fused CG update: read g, d, q, x, r (80), write x, r, z (48).
    pub const CG_UPDATE: u64 = 128;
    /// `d = z + βd`: read 32, write 16.
    pub const XPAY: u64 = 48;
    /// `dst = src / scale` in 16 bits: read 16, write 8.
    pub const TO_HALF: u64 = 24;
    /// `dst = scale · src` from 16 bits: read 8, write 16.
    pub const FROM_HALF: u64 = 24;
    /// Operator apply on 16-bit vectors: read g 16, d 8, write q 8.
    pub const APPLY_HALF: u64 = 32;
    /// Residual into 16 bits: read g, b, x (48), write r 8.
    pub const RESIDUAL_HALF: u64 = 56;
    /// Preconditioner on 16-bit vectors: read g 16, r 8, write z 8.
    pub const PRECONDITION_HALF: u64 = 32;
    /// Fused CG update, 16-bit `d`, `q`, `r`, `z`: read g 16, d 8, q 8, x 16, r 8, write
    /// x 16, r 8, z 8.
    pub const CG_UPDATE_HALF: u64 = 88;
    /// `d = z + βd` on 16-bit vectors: read 16, write 8.
    pub const XPAY_HALF: u64 = 24;
    /// One whole PCG iteration (16-bit vectors): apply + update + direction.
    pub const CG_ITERATION: u64 = APPLY_HALF + CG_UPDATE_HALF + XPAY_HALF;
    /// Dot product: read two vectors.
    pub const DOT: u64 = 32;
    /// Jacobi sweep: read g, b, x (48), write 16.
    pub const JACOBI_SWEEP: u64 = 64;
    /// v-step mask: read u 16, write the mask 1.
    pub const VSTEP_MASK: u64 = 17;
    /// `b += β Dᵀv`: read u 16, mask 1, b 16, write b 16.
    pub const ADD_DTV: u64 = 49;
    /// Splat key pass: read ψ and u (20), one atomic min per reached cell (≈ 4 · 16 cells
    /// counted as 4 bytes each, scattered).
    pub const SPLAT_KEY: u64 = 84;
    /// Splat accumulation: read ψ, u (20), the 16 keys and five sums of the reached cells.
    pub const SPLAT_ACCUMULATE: u64 = 404;
    /// Splat key pass over a list: [`SPLAT_KEY`] and the source's cell (16).
    pub const SPLAT_KEY_LIST: u64 = SPLAT_KEY + 16;
    /// Splat accumulation over a list: [`SPLAT_ACCUMULATE`] and the source's cell (16).
    pub const SPLAT_ACCUMULATE_LIST: u64 = SPLAT_ACCUMULATE + 16;
    /// Splat accumulation of carried fields: read ψ and the landing flow (20), the 16
    /// keys and weights (128); each carried field adds its read (16) and 16 corners' four
    /// sums (320).
    pub const SPLAT_CARRY: u64 = 148;
    /// Splat resolve: read five sums (20), write u (16).
    pub const SPLAT_RESOLVE: u64 = 36;
    /// Hole fill: read u (16), write u (16) (neighbours only at holes).
    pub const FILL_HOLES: u64 = 32;
    /// Finiteness test: read 16.
    pub const ALL_FINITE: u64 = 16;
}

/// What one kernel did over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct KernelTotals {
    /// Calls (for `cg iteration`: iterations).
    pub calls: u64,
    /// Wall seconds, each call waited for.
    pub seconds: f64,
    /// Minimum bytes moved ([`traffic`]).
    pub bytes: f64,
}

impl KernelTotals {
    /// Achieved bytes per second.
    pub fn bytes_per_second(&self) -> f64 {
        if self.seconds > 0.0 {
            self.bytes / self.seconds
        } else {
            0.0
        }
    }
}

/// A [`Backend`] that times every operation of the backend it wraps.
pub struct Profiled<'a, B> {
    inner: &'a B,
    totals: RefCell<BTreeMap<&'static str, KernelTotals>>,
}

impl<'a, B: Backend> Profiled<'a, B> {
    /// Wraps `inner`.
    pub fn new(inner: &'a B) -> Self {
        Profiled {
            inner,
            totals: RefCell::new(BTreeMap::new()),
        }
    }

    /// The totals so far, by kernel name.
    pub fn totals(&self) -> BTreeMap<&'static str, KernelTotals> {
        self.totals.borrow().clone()
    }

    fn time<T>(&self, name: &'static str, calls: u64, bytes: f64, f: impl FnOnce() -> T) -> T {
        let t0 = Instant::now();
        let out = f();
        self.inner.finish();
        let dt = t0.elapsed().as_secs_f64();
        let mut map = self.totals.borrow_mut();
        let e = map.entry(name).or_default();
        e.calls += calls;
        e.seconds += dt;
        e.bytes += bytes;
        out
    }

    /// The batched CG, forwarded whole so that a device backend keeps its batched path;
    /// timed as `cg iteration`, one call per iteration.
    #[allow(clippy::too_many_arguments)]
    fn cg_batch(
        &self,
        g: &B::Vector,
        p: OpParams,
        s: CgState,
        target: f64,
        n: usize,
        x: &mut B::Vector,
        w: &mut PcgWork<B::HalfVector>,
    ) -> CgBatch {
        let cells = self.cells_v(g);
        let t0 = Instant::now();
        let out = self.inner.cg_iterations(g, p, s, target, n, x, w);
        self.inner.finish();
        let dt = t0.elapsed().as_secs_f64();
        let mut map = self.totals.borrow_mut();
        let e = map.entry("cg iteration").or_default();
        e.calls += out.iterations as u64;
        e.seconds += dt;
        e.bytes += out.iterations as f64 * cells * traffic::CG_ITERATION as f64;
        out
    }

    fn cells_v(&self, v: &B::Vector) -> f64 {
        self.inner.vector_dims(v).len() as f64
    }

    fn cells_h(&self, v: &B::HalfVector) -> f64 {
        self.inner.half_dims(v).len() as f64
    }

    fn cells_s(&self, s: &B::Scalar) -> f64 {
        self.inner.scalar_dims(s).len() as f64
    }
}

/// One forwarded method of [`Profiled`]: `[untimed]` passes the call through, `[bytes E]`
/// times it as one call of the kernel named after the method that moved `E` bytes, and
/// `[via helper]` hands it to an inherent method of [`Profiled`] (the batched CG).
macro_rules! forward_method {
    (fn $name:ident<$lt:lifetime>(&$s:ident $(, $arg:ident: $ty:ty)*) $(-> $ret:ty)?;
        [untimed where $($bound:tt)*]) => {
        fn $name<$lt>(&$s $(, $arg: $ty)*) $(-> $ret)? where $($bound)* {
            $s.inner.$name($($arg),*)
        }
    };
    (fn $name:ident(&$s:ident $(, $arg:ident: $ty:ty)*) $(-> $ret:ty)?; [untimed]) => {
        fn $name(&$s $(, $arg: $ty)*) $(-> $ret)? {
            $s.inner.$name($($arg),*)
        }
    };
    (fn $name:ident(&$s:ident $(, $arg:ident: $ty:ty)*) $(-> $ret:ty)?; [via $helper:ident]) => {
        #[allow(clippy::too_many_arguments)]
        fn $name(&$s $(, $arg: $ty)*) $(-> $ret)? {
            $s.$helper($($arg),*)
        }
    };
    (fn $name:ident(&$s:ident $(, $arg:ident: $ty:ty)*) $(-> $ret:ty)?; [bytes $bytes:expr]) => {
        #[allow(clippy::too_many_arguments)]
        fn $name(&$s $(, $arg: $ty)*) $(-> $ret)? {
            let bytes: f64 = $bytes;
            $s.time(stringify!($name), 1, bytes, || $s.inner.$name($($arg),*))
        }
    };
}

/// `impl $family for Profiled` from a list of the family's methods (see
/// [`forward_method!`]), and `pub const $list`, the methods' names.
macro_rules! forward {
    ($list:ident: $family:ident {
        $( fn $name:ident $(<$lt:lifetime>)? ($($args:tt)*) $(-> $ret:ty)? => $how:tt; )*
    }) => {
        impl<B: Backend> $family for Profiled<'_, B> {
            $( forward_method!(fn $name $(<$lt>)? ($($args)*) $(-> $ret)?; $how); )*
        }
        #[doc = concat!("The operations of [`", stringify!($family), "`], in their order there.")]
        pub const $list: &[&str] = &[$(stringify!($name)),*];
    };
}

impl<B: Backend> Buffers for Profiled<'_, B> {
    type Scalar = B::Scalar;
    type Vector = B::Vector;
    type Mask = B::Mask;
    type Splat = B::Splat;
    type HalfVector = B::HalfVector;
}

forward!(MEMORY_OPS: MemoryOps {
    fn describe(&self) -> String => [untimed];
    fn scalar(&self, dims: Dims) -> Result<Self::Scalar> => [untimed];
    fn vector(&self, dims: Dims) -> Result<Self::Vector> => [untimed];
    fn mask(&self, dims: Dims) -> Result<Self::Mask> => [untimed];
    fn half_vector(&self, dims: Dims) -> Result<Self::HalfVector> => [untimed];
    fn scalar_dims(&self, s: &Self::Scalar) -> Dims => [untimed];
    fn vector_dims(&self, v: &Self::Vector) -> Dims => [untimed];
    fn half_dims(&self, v: &Self::HalfVector) -> Dims => [untimed];
    fn upload_scalar(&self, f: &Field4) -> Result<Self::Scalar> => [untimed];
    fn upload_scalar_owned(&self, f: Field4) -> Result<Self::Scalar> => [untimed];
    fn upload_vector(&self, f: &VecField4) -> Result<Self::Vector> => [untimed];
    fn upload_vector_owned(&self, f: VecField4) -> Result<Self::Vector> => [untimed];
    fn lend_frames<'a>(&self, f: &'a Field4, range: std::ops::Range<usize>)
        -> Result<(Lent<'a, Self::Scalar>, usize)> => [untimed where Self::Scalar: 'a];
    fn download_scalar(&self, s: &Self::Scalar) -> Result<Field4> => [untimed];
    fn download_vector(&self, v: &Self::Vector) -> Result<VecField4> => [untimed];
    fn download_scalar_owned(&self, s: Self::Scalar) -> Result<Field4> => [untimed];
    fn download_vector_owned(&self, v: Self::Vector) -> Result<VecField4> => [untimed];
    fn copy_vector(&self, src: &Self::Vector, dst: &mut Self::Vector)
        => [bytes self.cells_v(src) * traffic::COPY_VECTOR as f64];
    fn zero_vector(&self, dst: &mut Self::Vector)
        => [bytes self.cells_v(dst) * traffic::ZERO_VECTOR as f64];
    fn end_level(&self) => [untimed];
    fn check_memory(&self, bytes: u64) -> Result<()> => [untimed];
    fn mask_bytes(&self) -> u64 => [untimed];
    fn finish(&self) => [untimed];
    fn check(&self) -> Result<()> => [untimed];
});

forward!(SAMPLING_OPS: SamplingOps {
    fn gradient(&self, psi: &Self::Scalar, out: &mut Self::Vector)
        => [bytes self.cells_s(psi) * traffic::GRADIENT as f64];
    fn warp(&self, psi: &Self::Scalar, u: &Self::Vector, alpha: f32, out: &mut Self::Scalar)
        => [bytes self.cells_s(psi) * traffic::WARP as f64];
    fn warp_frames(
        &self,
        psi: &Self::Scalar,
        u: &Self::Vector,
        alpha: f32,
        f: Frames,
        out: &mut Self::Scalar
    ) => [bytes self.cells_s(out) * traffic::WARP as f64];
    fn rewarp_frames(
        &self,
        psi: &Self::Scalar,
        u: &Self::Vector,
        moved: &Self::Vector,
        alpha: f32,
        f: Frames,
        out: &mut Self::Scalar
    ) => [bytes self.cells_s(out) * traffic::REWARP as f64];
    fn restrict(&self, fine: &Self::Scalar, scale: f32, coarse: &mut Self::Scalar)
        => [bytes self.cells_s(fine) * traffic::RESTRICT];
    fn restrict_vector(&self, fine: &Self::Vector, scale: f32, coarse: &mut Self::Vector)
        => [bytes self.cells_v(fine) * 4.0 * traffic::RESTRICT];
    fn prolong(&self, coarse: &Self::Vector, fine: &mut Self::Vector)
        => [bytes self.cells_v(fine) * traffic::PROLONG as f64];
    fn compose(&self, u1: &Self::Vector, du: &Self::Vector, out: &mut Self::Vector)
        => [bytes self.cells_v(u1) * traffic::COMPOSE as f64];
});

forward!(LINEAR_OPS: LinearOps {
    fn data_rhs(
        &self,
        g: &Self::Vector,
        psi_s: &Self::Scalar,
        psi_t: &Self::Scalar,
        b: &mut Self::Vector
    ) => [bytes self.cells_v(g) * traffic::DATA_RHS as f64];
    fn apply(&self, g: &Self::Vector, p: OpParams, x: &Self::Vector, out: &mut Self::Vector)
        -> f64 => [bytes self.cells_v(g) * traffic::APPLY as f64];
    fn residual(
        &self,
        g: &Self::Vector,
        p: OpParams,
        b: &Self::Vector,
        x: &Self::Vector,
        r: &mut Self::Vector
    ) -> f64 => [bytes self.cells_v(g) * traffic::RESIDUAL as f64];
    fn precondition(&self, g: &Self::Vector, p: OpParams, r: &Self::Vector, z: &mut Self::Vector)
        -> [f64; 2] => [bytes self.cells_v(g) * traffic::PRECONDITION as f64];
    fn cg_update(
        &self,
        g: &Self::Vector,
        p: OpParams,
        alpha: f32,
        d: &Self::Vector,
        q: &Self::Vector,
        x: &mut Self::Vector,
        r: &mut Self::Vector,
        z: &mut Self::Vector
    ) -> [f64; 2] => [bytes self.cells_v(g) * traffic::CG_UPDATE as f64];
    fn cg_iterations(
        &self,
        g: &Self::Vector,
        p: OpParams,
        s: CgState,
        target: f64,
        n: usize,
        x: &mut Self::Vector,
        w: &mut PcgWork<Self::HalfVector>
    ) -> CgBatch => [via cg_batch];
    fn to_half(&self, src: &Self::Vector, inv_scale: f32, dst: &mut Self::HalfVector) -> f64
        => [bytes self.cells_v(src) * traffic::TO_HALF as f64];
    fn from_half(&self, src: &Self::HalfVector, scale: f32, dst: &mut Self::Vector)
        => [bytes self.cells_v(dst) * traffic::FROM_HALF as f64];
    fn apply_half(
        &self,
        g: &Self::Vector,
        p: OpParams,
        d: &Self::HalfVector,
        q: &mut Self::HalfVector
    ) -> f64 => [bytes self.cells_v(g) * traffic::APPLY_HALF as f64];
    fn residual_half(
        &self,
        g: &Self::Vector,
        p: OpParams,
        b: &Self::Vector,
        x: &Self::Vector,
        inv_scale: f32,
        r: &mut Self::HalfVector
    ) -> f64 => [bytes self.cells_v(g) * traffic::RESIDUAL_HALF as f64];
    fn precondition_half(
        &self,
        g: &Self::Vector,
        p: OpParams,
        r: &Self::HalfVector,
        z: &mut Self::HalfVector
    ) -> [f64; 2] => [bytes self.cells_v(g) * traffic::PRECONDITION_HALF as f64];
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
        z: &mut Self::HalfVector
    ) -> [f64; 2] => [bytes self.cells_v(g) * traffic::CG_UPDATE_HALF as f64];
    fn xpay_half(&self, z: &Self::HalfVector, beta: f32, d: &mut Self::HalfVector)
        => [bytes self.cells_h(z) * traffic::XPAY_HALF as f64];
    fn xpay(&self, z: &Self::Vector, beta: f32, d: &mut Self::Vector)
        => [bytes self.cells_v(z) * traffic::XPAY as f64];
    fn axpy_vector(&self, alpha: f32, x: &Self::Vector, y: &mut Self::Vector)
        => [bytes self.cells_v(x) * traffic::XPAY as f64];
    fn dot(&self, a: &Self::Vector, b: &Self::Vector) -> f64
        => [bytes self.cells_v(a) * traffic::DOT as f64];
    fn mean_vector(&self, a: &Self::Vector, b: &Self::Vector, out: &mut Self::Vector)
        => [bytes self.cells_v(a) * traffic::MEAN_VECTOR as f64];
    fn jacobi_sweep(
        &self,
        g: &Self::Vector,
        p: OpParams,
        omega: f32,
        b: &Self::Vector,
        x: &Self::Vector,
        out: &mut Self::Vector
    ) => [bytes self.cells_v(g) * traffic::JACOBI_SWEEP as f64];
    fn all_finite(&self, v: &Self::Vector) -> bool
        => [bytes self.cells_v(v) * traffic::ALL_FINITE as f64];
});

forward!(VSTEP_OPS: VStepOps {
    fn vstep_mask(&self, u: &Self::Vector, threshold: f32, mask: &mut Self::Mask) -> usize
        => [bytes self.cells_v(u) * traffic::VSTEP_MASK as f64];
    fn add_dtv(&self, u: &Self::Vector, mask: &Self::Mask, beta_a: f32, b: &mut Self::Vector)
        => [bytes self.cells_v(u) * traffic::ADD_DTV as f64];
});

forward!(LEVEL_SET_OPS: LevelSetOps {
    fn clamp_band(&self, psi: &Self::Scalar, band: f32, out: &mut Self::Scalar)
        => [bytes self.cells_s(psi) * traffic::CLAMP_BAND as f64];
    fn error(&self, a: &Self::Scalar, b: &Self::Scalar) -> f64
        => [bytes self.cells_s(a) * traffic::ERROR as f64];
    fn blend(&self, a: &Self::Scalar, b: &Self::Scalar, alpha: f32, out: &mut Self::Scalar)
        => [bytes self.cells_s(a) * traffic::BLEND as f64];
    fn project_step(
        &self,
        warped: &Self::Scalar,
        target: &Self::Scalar,
        band: f32,
        max_step: f32,
        out: &mut Self::Vector
    ) => [bytes self.cells_s(warped) * traffic::PROJECT_STEP as f64];
    fn splat(&self, dims: Dims, ceiling: f32) -> Result<Self::Splat> => [untimed];
    fn splat_key(
        &self,
        s: &mut Self::Splat,
        psi: &Self::Scalar,
        u: &Self::Vector,
        shift: f32,
        f: Frames
    ) => [bytes self.cells_s(psi) * traffic::SPLAT_KEY as f64];
    fn splat_accumulate(
        &self,
        s: &mut Self::Splat,
        psi: &Self::Scalar,
        u: &Self::Vector,
        shift: f32,
        gain: f32,
        accept: f32,
        f: Frames
    ) => [bytes self.cells_s(psi) * traffic::SPLAT_ACCUMULATE as f64];
    fn splat_key_list(
        &self,
        s: &mut Self::Splat,
        psi: &Self::Scalar,
        at: &Self::Vector,
        u: &Self::Vector,
        shift: f32,
        f: Frames
    ) => [bytes self.cells_s(psi) * traffic::SPLAT_KEY_LIST as f64];
    fn splat_accumulate_list(
        &self,
        s: &mut Self::Splat,
        psi: &Self::Scalar,
        at: &Self::Vector,
        u: &Self::Vector,
        shift: f32,
        gain: f32,
        accept: f32,
        f: Frames
    ) => [bytes self.cells_s(psi) * traffic::SPLAT_ACCUMULATE_LIST as f64];
    fn splat_fields(&self, dims: Dims, ceiling: f32, fields: usize) -> Result<Self::Splat> => [untimed];
    fn splat_carry(
        &self,
        s: &mut Self::Splat,
        psi: &Self::Scalar,
        land: &Self::Vector,
        carried: &[Option<&Self::Vector>],
        accept: f32
    ) => [bytes self.cells_s(psi) * (traffic::SPLAT_CARRY + 336 * carried.len() as u64) as f64];
    fn splat_resolve_field(&self, s: &Self::Splat, k: usize, out: &mut Self::Vector)
        => [bytes self.cells_v(out) * traffic::SPLAT_RESOLVE as f64];
    fn splat_resolve(&self, s: &Self::Splat, out: &mut Self::Vector)
        => [bytes self.cells_v(out) * traffic::SPLAT_RESOLVE as f64];
    fn fill_holes(
        &self,
        src: &Self::Vector,
        fallback: Option<&Self::Vector>,
        out: &mut Self::Vector
    ) => [bytes self.cells_v(src) * traffic::FILL_HOLES as f64];
    fn fill_holes_passes(
        &self,
        u: &mut Self::Vector,
        passes: usize,
        fallback: &Self::Vector
    ) -> Result<()> => [bytes self.cells_v(fallback) * (passes as f64 * traffic::FILL_HOLES as f64)];
});

/// Every backend operation by family: (trait, its methods).
pub const OPERATIONS: &[(&str, &[&str])] = &[
    ("MemoryOps", MEMORY_OPS),
    ("SamplingOps", SAMPLING_OPS),
    ("LinearOps", LINEAR_OPS),
    ("VStepOps", VSTEP_OPS),
    ("LevelSetOps", LEVEL_SET_OPS),
];

/// The machine's memory bandwidth as this process sees it: the best of `repeats` parallel
/// copies (rayon, all threads) of a 256 MiB buffer, in bytes per second counted as bytes
/// read plus bytes written. The buffer is far larger than any cache, so this is DRAM.
pub fn copy_bandwidth(repeats: usize) -> f64 {
    use rayon::prelude::*;
    let n = 64 << 20; // f32s
    let src = vec![1.0f32; n];
    let mut dst = vec![0.0f32; n];
    let mut best = f64::INFINITY;
    for _ in 0..repeats.max(1) + 1 {
        let t0 = Instant::now();
        dst.par_chunks_mut(1 << 16)
            .zip(src.par_chunks(1 << 16))
            .for_each(|(d, s)| d.copy_from_slice(s));
        best = best.min(t0.elapsed().as_secs_f64());
    }
    std::hint::black_box(&dst);
    2.0 * 4.0 * n as f64 / best
}

/// The in-place update bandwidth: the best of `repeats` parallel `a += s·b` over two
/// 256 MiB buffers, counted as 2 reads + 1 write per element. Higher than
/// [`copy_bandwidth`] on machines whose stores to lines not yet in cache cost an extra
/// read (a copy's destination is such a line; an in-place update's is not), and the
/// bound for kernels that write what they read (`xpay`, the CG update).
pub fn update_bandwidth(repeats: usize) -> f64 {
    use rayon::prelude::*;
    let n = 64 << 20;
    let b = vec![1.0f32; n];
    let mut a = vec![0.0f32; n];
    let mut best = f64::INFINITY;
    for _ in 0..repeats.max(1) + 1 {
        let t0 = Instant::now();
        a.par_chunks_mut(1 << 16)
            .zip(b.par_chunks(1 << 16))
            .for_each(|(a, b)| a.iter_mut().zip(b).for_each(|(a, b)| *a += 0.5 * b));
        best = best.min(t0.elapsed().as_secs_f64());
    }
    std::hint::black_box(&a);
    3.0 * 4.0 * n as f64 / best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::CpuBackend;

    #[test]
    fn profiled_forwards_results_and_counts_bytes() {
        let d = Dims::new(6, 5, 4, 3);
        let be = CpuBackend;
        let prof = Profiled::new(&be);
        let a = Field4::from_fn(d, |[x, y, z, t]| (x + 2 * y) as f32 - (z * t) as f32);
        let b = Field4::from_fn(d, |[x, _, _, _]| x as f32 - 2.0);
        assert_eq!(prof.error(&a, &b), be.error(&a, &b));
        assert_eq!(prof.error(&a, &b), be.error(&a, &b));
        let t = prof.totals();
        assert_eq!(t["error"].calls, 2);
        assert_eq!(t["error"].bytes, 2.0 * 8.0 * d.len() as f64);
        assert!(!t.contains_key("warp"));
    }
}
