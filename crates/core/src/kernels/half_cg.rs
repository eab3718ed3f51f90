//! PCG's kernels on 16-bit vectors (docs/method.md §4.3): the operator, the residual, the
//! preconditioner, the fused update and `d = z + β d`, with `r`, `z`, `d`, `q` stored as
//! IEEE binary16 ([`HalfVecField4`]), `x`, `b` and `g` as f32, and every operation in f32.
//! Twin of `shaders/half_cg.wgsl`.
//!
//! Why: PCG is most of a registration, and its kernels are bound by memory traffic; f16
//! storage moves 144 bytes a cell an iteration instead of 224. It takes the same
//! iterations as f32 storage, and a 64⁴ iteration 110–118 ms instead of 147 ms on the
//! 2-core development machine (measured 2026-12-20 and 2026-12-22).
//!
//! Each kernel is written once, over `Lanes` (eight f32 lanes): `Portable` is plain
//! Rust, `Avx` (x86-64) the same operations in AVX2 registers with F16C conversions, so
//! both give the same bits (IEEE f32 operations without fused multiply-adds, and
//! round-to-nearest-even conversions, in the same order). A kernel walks each (t, z)
//! plane in runs of whole rows, each row in blocks of eight cells (the last one shorter),
//! and streams a few arrays a pass — each component's neighbour sums, then the operator;
//! `x` and `r` a component at a time, then `g`, then `z` — so that a run's scratch stays
//! in the caches: streaming all 28 component arrays in one loop was no faster than f32
//! (measured 2026-12-20). Rows of a multiple of eight cells take a whole-block form
//! without the partial block's tests (a bounds test on every load made the first version
//! slower than f32); it gives the partial-block form's bits. Reductions add each block's lanes into eight
//! f32 lane sums per plane (per component, in row order, where a pass runs a component
//! at a time), then the plane's lanes in f64, then the planes in order, so results
//! depend neither on the number of threads nor on the run length.

use half::f16;
use rayon::prelude::*;

use super::ustep::OpParams;
use crate::field::{Dims, HalfVecField4, VecField4};

/// Eight f32 lanes and the operations the kernels use. The loads and stores take a start
/// index and a count: lanes past the count, before index 0 or past the slice's end read
/// as 0 and are not written.
///
/// # Safety
/// An implementation may need CPU features: its methods are called only where they are
/// available (the `Avx` methods inside functions compiled for AVX2 and F16C, called after
/// detecting both).
pub(crate) trait Lanes: Copy {
    /// Every lane `v`.
    unsafe fn splat(v: f32) -> Self;
    /// Lane-wise `a + b`, `a − b`, `a·b`, `a / b`.
    unsafe fn add(self, b: Self) -> Self;
    unsafe fn sub(self, b: Self) -> Self;
    unsafe fn mul(self, b: Self) -> Self;
    unsafe fn div(self, b: Self) -> Self;
    /// Lane `l` is `self` where `x0 + l` is in `lo..hi`, `+0` elsewhere.
    unsafe fn keep_in(self, x0: usize, lo: usize, hi: usize) -> Self;
    /// `v[start + l]` as f32 for lanes `l < len`.
    unsafe fn load_h(v: &[f16], start: isize, len: usize) -> Self;
    /// `v[start + l]` for lanes `l < len`.
    unsafe fn load_f(v: &[f32], start: isize, len: usize) -> Self;
    /// Stores lanes `l < len` at `v[start + l]` rounded to f16; returns the stored values
    /// as f32 (what a later read gives).
    unsafe fn store_h(self, v: &mut [f16], start: usize, len: usize) -> Self;
    /// Stores lanes `l < len` at `v[start + l]`.
    unsafe fn store_f(self, v: &mut [f32], start: usize, len: usize);
    /// [`Lanes::load_h`] of the eight cells `start..start + 8`, without the partial
    /// block's tests (the blocks of rows of a multiple of eight cells).
    ///
    /// # Safety
    /// `start + 8 ≤ v.len()` (the `Avx` form does not check it in release builds); every
    /// call site's comment says why it holds.
    unsafe fn load8_h(v: &[f16], start: usize) -> Self;
    /// [`Lanes::load_f`] of eight cells, as [`Lanes::load8_h`] (same safety contract).
    unsafe fn load8_f(v: &[f32], start: usize) -> Self;
    /// [`Lanes::store_h`] of eight cells, as [`Lanes::load8_h`] (same safety contract).
    unsafe fn store8_h(self, v: &mut [f16], start: usize) -> Self;
    /// [`Lanes::store_f`] of eight cells, as [`Lanes::load8_h`] (same safety contract).
    unsafe fn store8_f(self, v: &mut [f32], start: usize);
    /// The lanes, in order, added in f64.
    unsafe fn sum(self) -> f64;
}

/// [`Lanes`] as an array: the reference, on every target.
#[derive(Clone, Copy)]
pub(crate) struct Portable([f32; 8]);

impl Portable {
    #[inline(always)]
    fn map2(self, b: Self, f: impl Fn(f32, f32) -> f32) -> Self {
        Portable(std::array::from_fn(|l| f(self.0[l], b.0[l])))
    }
}

/// The lanes `l` whose index `start + l` lies in `v` and `l < len`.
#[inline(always)]
fn lanes_in(len_v: usize, start: isize, len: usize) -> impl Iterator<Item = (usize, usize)> {
    (0..len.min(8)).filter_map(move |l| {
        let i = start + l as isize;
        (i >= 0 && (i as usize) < len_v).then_some((l, i as usize))
    })
}

impl Lanes for Portable {
    #[inline(always)]
    unsafe fn splat(v: f32) -> Self {
        Portable([v; 8])
    }
    #[inline(always)]
    unsafe fn add(self, b: Self) -> Self {
        self.map2(b, |a, b| a + b)
    }
    #[inline(always)]
    unsafe fn sub(self, b: Self) -> Self {
        self.map2(b, |a, b| a - b)
    }
    #[inline(always)]
    unsafe fn mul(self, b: Self) -> Self {
        self.map2(b, |a, b| a * b)
    }
    #[inline(always)]
    unsafe fn div(self, b: Self) -> Self {
        self.map2(b, |a, b| a / b)
    }
    #[inline(always)]
    unsafe fn keep_in(self, x0: usize, lo: usize, hi: usize) -> Self {
        Portable(std::array::from_fn(|l| {
            if (lo..hi).contains(&(x0 + l)) {
                self.0[l]
            } else {
                0.0
            }
        }))
    }
    #[inline(always)]
    unsafe fn load_h(v: &[f16], start: isize, len: usize) -> Self {
        let mut a = [0.0; 8];
        for (l, i) in lanes_in(v.len(), start, len) {
            a[l] = v[i].to_f32();
        }
        Portable(a)
    }
    #[inline(always)]
    unsafe fn load_f(v: &[f32], start: isize, len: usize) -> Self {
        let mut a = [0.0; 8];
        for (l, i) in lanes_in(v.len(), start, len) {
            a[l] = v[i];
        }
        Portable(a)
    }
    #[inline(always)]
    unsafe fn store_h(self, v: &mut [f16], start: usize, len: usize) -> Self {
        let mut out = [0.0; 8];
        for l in 0..len.min(8) {
            let h = f16::from_f32(self.0[l]);
            v[start + l] = h;
            out[l] = h.to_f32();
        }
        for (l, o) in out.iter_mut().enumerate().skip(len.min(8)) {
            *o = f16::from_f32(self.0[l]).to_f32();
        }
        Portable(out)
    }
    #[inline(always)]
    unsafe fn store_f(self, v: &mut [f32], start: usize, len: usize) {
        v[start..start + len.min(8)].copy_from_slice(&self.0[..len.min(8)]);
    }
    #[inline(always)]
    unsafe fn load8_h(v: &[f16], start: usize) -> Self {
        let v = &v[start..start + 8];
        Portable(std::array::from_fn(|l| v[l].to_f32()))
    }
    #[inline(always)]
    unsafe fn load8_f(v: &[f32], start: usize) -> Self {
        Portable(v[start..start + 8].try_into().expect("eight cells"))
    }
    #[inline(always)]
    unsafe fn store8_h(self, v: &mut [f16], start: usize) -> Self {
        self.store_h(&mut v[start..start + 8], 0, 8)
    }
    #[inline(always)]
    unsafe fn store8_f(self, v: &mut [f32], start: usize) {
        v[start..start + 8].copy_from_slice(&self.0);
    }
    #[inline(always)]
    unsafe fn sum(self) -> f64 {
        self.0.iter().map(|&x| x as f64).sum()
    }
}

#[cfg(target_arch = "x86_64")]
mod avx {
    use super::{lanes_in, Lanes};
    use half::f16;
    use std::arch::x86_64::*;

    /// [`Lanes`] in an AVX register; loads and stores of eight cells inside the slice are
    /// single instructions (F16C's `vcvtph2ps` / `vcvtps2ph` for f16), the others go
    /// through an array with the same zero-filling as [`super::Portable`].
    #[derive(Clone, Copy)]
    pub(crate) struct Avx(__m256);

    // SAFETY (every method): the intrinsics need AVX, AVX2 or F16C, which the callers
    // guarantee (the trait's contract); every pointer access is inside its slice: a full
    // load or store is taken only when `start ≥ 0` and `start + 8 ≤ v.len()`, the others
    // index the slice with bounds checks.
    impl Lanes for Avx {
        #[inline(always)]
        unsafe fn splat(v: f32) -> Self {
            Avx(_mm256_set1_ps(v))
        }
        #[inline(always)]
        unsafe fn add(self, b: Self) -> Self {
            Avx(_mm256_add_ps(self.0, b.0))
        }
        #[inline(always)]
        unsafe fn sub(self, b: Self) -> Self {
            Avx(_mm256_sub_ps(self.0, b.0))
        }
        #[inline(always)]
        unsafe fn mul(self, b: Self) -> Self {
            Avx(_mm256_mul_ps(self.0, b.0))
        }
        #[inline(always)]
        unsafe fn div(self, b: Self) -> Self {
            Avx(_mm256_div_ps(self.0, b.0))
        }
        #[inline(always)]
        unsafe fn keep_in(self, x0: usize, lo: usize, hi: usize) -> Self {
            let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
            let x = _mm256_add_epi32(lane, _mm256_set1_epi32(x0 as i32));
            let ge = _mm256_cmpgt_epi32(x, _mm256_set1_epi32(lo as i32 - 1));
            let lt = _mm256_cmpgt_epi32(_mm256_set1_epi32(hi as i32), x);
            let m = _mm256_castsi256_ps(_mm256_and_si256(ge, lt));
            Avx(_mm256_and_ps(self.0, m))
        }
        #[inline(always)]
        unsafe fn load_h(v: &[f16], start: isize, len: usize) -> Self {
            if len >= 8 && start >= 0 && start as usize + 8 <= v.len() {
                let p = v.as_ptr().add(start as usize) as *const __m128i;
                return Avx(_mm256_cvtph_ps(_mm_loadu_si128(p)));
            }
            let mut a = [0u16; 8];
            for (l, i) in lanes_in(v.len(), start, len) {
                a[l] = v[i].to_bits();
            }
            Avx(_mm256_cvtph_ps(_mm_loadu_si128(
                a.as_ptr() as *const __m128i
            )))
        }
        #[inline(always)]
        unsafe fn load_f(v: &[f32], start: isize, len: usize) -> Self {
            if len >= 8 && start >= 0 && start as usize + 8 <= v.len() {
                return Avx(_mm256_loadu_ps(v.as_ptr().add(start as usize)));
            }
            let mut a = [0.0f32; 8];
            for (l, i) in lanes_in(v.len(), start, len) {
                a[l] = v[i];
            }
            Avx(_mm256_loadu_ps(a.as_ptr()))
        }
        #[inline(always)]
        unsafe fn store_h(self, v: &mut [f16], start: usize, len: usize) -> Self {
            let h = _mm256_cvtps_ph::<_MM_FROUND_TO_NEAREST_INT>(self.0);
            if len >= 8 && start + 8 <= v.len() {
                _mm_storeu_si128(v.as_mut_ptr().add(start) as *mut __m128i, h);
            } else {
                let mut a = [0u16; 8];
                _mm_storeu_si128(a.as_mut_ptr() as *mut __m128i, h);
                for l in 0..len.min(8) {
                    v[start + l] = f16::from_bits(a[l]);
                }
            }
            Avx(_mm256_cvtph_ps(h))
        }
        #[inline(always)]
        unsafe fn store_f(self, v: &mut [f32], start: usize, len: usize) {
            if len >= 8 && start + 8 <= v.len() {
                _mm256_storeu_ps(v.as_mut_ptr().add(start), self.0);
            } else {
                let mut a = [0.0f32; 8];
                _mm256_storeu_ps(a.as_mut_ptr(), self.0);
                v[start..start + len.min(8)].copy_from_slice(&a[..len.min(8)]);
            }
        }
        // SAFETY (the four below): the caller guarantees `start + 8 ≤ v.len()` (the
        // trait's contract), so the eight cells are inside the slice.
        #[inline(always)]
        unsafe fn load8_h(v: &[f16], start: usize) -> Self {
            debug_assert!(start + 8 <= v.len());
            let p = v.as_ptr().add(start) as *const __m128i;
            Avx(_mm256_cvtph_ps(_mm_loadu_si128(p)))
        }
        #[inline(always)]
        unsafe fn load8_f(v: &[f32], start: usize) -> Self {
            debug_assert!(start + 8 <= v.len());
            Avx(_mm256_loadu_ps(v.as_ptr().add(start)))
        }
        #[inline(always)]
        unsafe fn store8_h(self, v: &mut [f16], start: usize) -> Self {
            debug_assert!(start + 8 <= v.len());
            let h = _mm256_cvtps_ph::<_MM_FROUND_TO_NEAREST_INT>(self.0);
            _mm_storeu_si128(v.as_mut_ptr().add(start) as *mut __m128i, h);
            Avx(_mm256_cvtph_ps(h))
        }
        #[inline(always)]
        unsafe fn store8_f(self, v: &mut [f32], start: usize) {
            debug_assert!(start + 8 <= v.len());
            _mm256_storeu_ps(v.as_mut_ptr().add(start), self.0);
        }
        #[inline(always)]
        unsafe fn sum(self) -> f64 {
            let mut a = [0.0f32; 8];
            _mm256_storeu_ps(a.as_mut_ptr(), self.0);
            a.iter().map(|&x| x as f64).sum()
        }
    }

    /// True when this CPU runs the AVX kernels (AVX2 and F16C).
    pub(crate) fn available() -> bool {
        is_x86_feature_detected!("avx2") && is_x86_feature_detected!("f16c")
    }
}

/// Which [`Lanes`] the kernels run on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Isa {
    /// [`Portable`].
    Portable,
    /// AVX2 + F16C (x86-64).
    #[cfg(target_arch = "x86_64")]
    Avx,
}

impl Isa {
    /// The fastest this CPU has.
    pub(crate) fn best() -> Self {
        #[cfg(target_arch = "x86_64")]
        if avx::available() {
            return Isa::Avx;
        }
        Isa::Portable
    }
}

/// Calls the plane kernel `$f::<L, $generics>($args)` (`$f / $avx [$generics] ($args)`)
/// with `L` the lanes of `$isa`; the
/// AVX call goes through `$avx`, the kernel compiled for AVX2 and F16C (so that the
/// generic kernel, inlined into it, is compiled with them).
macro_rules! on_isa {
    ($isa:expr, $f:ident / $avx:ident [$($gp:tt),*] ($($arg:expr),* $(,)?)) => {{
        match $isa {
            // SAFETY: Portable needs no CPU feature.
            Isa::Portable => unsafe { $f::<Portable, $($gp),*>($($arg),*) },
            // SAFETY: Isa::Avx is chosen only after detecting AVX2 and F16C.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx => unsafe { $avx::<$($gp),*>($($arg),*) },
        }
    }};
}

/// [`on_isa`] for a kernel with a `FULL` form: the whole-block one when `$full`.
macro_rules! on_isa_blocks {
    ($isa:expr, $full:expr, $f:ident / $avx:ident [$($g:tt),*] ($($arg:expr),* $(,)?)) => {{
        if $full {
            on_isa!($isa, $f / $avx [$($g,)* true] ($($arg),*))
        } else {
            on_isa!($isa, $f / $avx [$($g,)* false] ($($arg),*))
        }
    }};
}

/// `$avx`: the plane kernel `$f` on [`avx::Avx`] lanes, compiled for AVX2 and F16C.
macro_rules! avx_kernel {
    ($avx:ident = $f:ident [$($gdef:tt)*] [$($g:tt),*] ($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx,avx2,f16c")]
        #[allow(clippy::too_many_arguments)]
        unsafe fn $avx<$($gdef)*>($($arg: $ty),*) -> $ret {
            $f::<avx::Avx, $($g),*>($($arg),*)
        }
    };
}

/// Cells a run of rows holds, at most: its scratch (ten runs of f32, 80 KiB) stays in the
/// second-level cache; runs of 512 and 1024 cells were no faster (measured 2026-12-22).
const RUN_CELLS: usize = 2048;

/// The (t, z) planes next to plane `k` along z and t that exist, in axis order
/// (z − 1, z + 1, t − 1, t + 1), and their count.
fn neighbour_planes(d: Dims, k: usize) -> ([usize; 4], usize) {
    let (t, z) = (k / d.nz, k % d.nz);
    let mut out = [0; 4];
    let mut n = 0;
    for (ok, kk) in [
        (z > 0, k.wrapping_sub(1)),
        (z + 1 < d.nz, k + 1),
        (t > 0, k.wrapping_sub(d.nz)),
        (t + 1 < d.nt, k + d.nz),
    ] {
        if ok {
            out[n] = kk;
            n += 1;
        }
    }
    (out, n)
}

/// The planes of the four component slices, zipped with the plane's index.
fn planes_mut<T: Send>(
    c: &mut [Vec<T>; 4],
    n: usize,
) -> impl IndexedParallelIterator<Item = (usize, [&mut [T]; 4])> {
    let [a, b, cc, dd] = c;
    a.par_chunks_mut(n)
        .zip(b.par_chunks_mut(n))
        .zip(cc.par_chunks_mut(n))
        .zip(dd.par_chunks_mut(n))
        .enumerate()
        .map(|(k, (((a, b), c), d))| (k, [a, b, c, d]))
}

/// Sums per-plane results in plane order (independent of the thread count).
fn sum_planes<const K: usize>(v: Vec<[f64; K]>) -> [f64; K] {
    v.into_iter().fold([0.0; K], |mut a, b| {
        for k in 0..K {
            a[k] += b[k];
        }
        a
    })
}

/// The cells of a (t, z) plane of `d`, or `None` on an empty grid (nothing to do).
fn plane_cells(d: Dims) -> Option<usize> {
    (!d.is_empty()).then_some(d.nx * d.ny)
}

/// Rows per run on grid `d`, and the scratch stride of a run (its rows padded to blocks
/// of eight).
fn run_shape(d: Dims) -> (usize, usize) {
    let nxp = d.nx.div_ceil(8) * 8;
    let rows = (RUN_CELLS / nxp.max(1)).clamp(1, d.ny.max(1));
    (rows, rows * nxp)
}

/// The lanes the kernels run on: the fastest this CPU has (the unit tests can force the
/// portable ones, to compare the two).
fn isa() -> Isa {
    #[cfg(test)]
    if tests::PORTABLE_ONLY.with(|p| p.get()) {
        return Isa::Portable;
    }
    Isa::best()
}

/// Whether the kernels take their whole-block form on grid `d` (rows of a multiple of
/// eight cells). The unit tests can turn it off to compare the two forms.
fn whole_blocks(d: Dims) -> bool {
    #[cfg(test)]
    if tests::PARTIAL_ONLY.with(|p| p.get()) {
        return false;
    }
    d.nx.is_multiple_of(8)
}

/// A stencil kernel's input `x`: 16-bit or f32 components.
pub(crate) trait Source: Sync {
    /// [`Lanes::load_h`] or [`Lanes::load_f`] on component `c`.
    unsafe fn load<L: Lanes>(&self, c: usize, start: isize, len: usize) -> L;
    /// [`Lanes::load8_h`] or [`Lanes::load8_f`] on component `c`.
    unsafe fn load8<L: Lanes>(&self, c: usize, start: usize) -> L;
}

impl Source for HalfVecField4 {
    #[inline(always)]
    unsafe fn load<L: Lanes>(&self, c: usize, start: isize, len: usize) -> L {
        L::load_h(self.comp(c), start, len)
    }
    #[inline(always)]
    unsafe fn load8<L: Lanes>(&self, c: usize, start: usize) -> L {
        L::load8_h(self.comp(c), start)
    }
}

impl Source for VecField4 {
    #[inline(always)]
    unsafe fn load<L: Lanes>(&self, c: usize, start: isize, len: usize) -> L {
        L::load_f(self.comp(c), start, len)
    }
    #[inline(always)]
    unsafe fn load8<L: Lanes>(&self, c: usize, start: usize) -> L {
        L::load8_f(self.comp(c), start)
    }
}

/// What a stencil pass writes: `A x` (and `x·Ax`), or `inv·(b − A x)` (and its `r·r`).
#[derive(Clone, Copy)]
enum StencilOut<'a> {
    Apply,
    Residual { b: &'a VecField4, inv: f32 },
}

/// The stencil pass on plane `k`: per run of rows, each component's neighbour sums and
/// values into scratch (`2·4` runs), then `(A x)_c = g_c (g·x) + β_T x_c + β (deg x_c −
/// Σ_n x_n)` and the output. `FULL`: rows of a multiple of eight cells, whose blocks are
/// all whole (no partial block's tests); rows inside the grid along y, z and t then take
/// their eight neighbours without a test each. The same operations in the same order
/// either way (tested against each other).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn stencil_plane<L: Lanes, X: Source, const FULL: bool>(
    g: &VecField4,
    p: OpParams,
    x: &X,
    what: StencilOut<'_>,
    k: usize,
    out: [&mut [f16]; 4],
    scr: &mut [f32],
) -> f64 {
    let d = g.dims();
    let (nx, ny) = (d.nx, d.ny);
    let n = nx * ny;
    let base = k * n;
    let (planes, np) = neighbour_planes(d, k);
    let (rows, cap) = run_shape(d);
    let (xs, sums) = scr.split_at_mut(4 * cap);
    let b = L::splat(p.beta);
    let tik = [0, 1, 2, 3].map(|c| L::splat(p.tikhonov(c)));
    let nxp = cap / rows;
    let mut acc = L::splat(0.0);
    let pb = planes.map(|o| o * n);
    for y0 in (0..ny).step_by(rows) {
        let y1 = (y0 + rows).min(ny);
        for c in 0..4 {
            for y in y0..y1 {
                let inside = FULL && y > 0 && y + 1 < ny && np == 4;
                for x0 in (0..nx).step_by(8) {
                    let len = if FULL { 8 } else { (nx - x0).min(8) };
                    let j = y * nx + x0;
                    let i = base + j;
                    let s = c * cap + (y - y0) * nxp + x0;
                    if inside {
                        // In bounds: y > 0 and y + 1 < ny put i − nx − 1 ≥ 0 and
                        // i + nx + 8 ≤ (base + n) (x0 + 8 ≤ nx); the four planes exist,
                        // and j + 8 ≤ n.
                        let mut lo: L = x.load8(c, i - 1);
                        let mut hi: L = x.load8(c, i + 1);
                        if x0 == 0 {
                            lo = lo.keep_in(x0, 1, nx);
                        }
                        if x0 + 8 >= nx {
                            hi = hi.keep_in(x0, 0, nx - 1);
                        }
                        let sum = lo
                            .add(hi)
                            .add(x.load8(c, i - nx))
                            .add(x.load8(c, i + nx))
                            .add(x.load8(c, pb[0] + j))
                            .add(x.load8(c, pb[1] + j))
                            .add(x.load8(c, pb[2] + j))
                            .add(x.load8(c, pb[3] + j));
                        sum.store8_f(sums, s);
                        x.load8::<L>(c, i).store8_f(xs, s);
                        continue;
                    }
                    let i = i as isize;
                    let lo: L = x.load(c, i - 1, len);
                    let hi: L = x.load(c, i + 1, len);
                    let mut sum = lo.keep_in(x0, 1, nx).add(hi.keep_in(x0, 0, nx - 1));
                    if y > 0 {
                        sum = sum.add(x.load(c, i - nx as isize, len));
                    }
                    if y + 1 < ny {
                        sum = sum.add(x.load(c, i + nx as isize, len));
                    }
                    for &o in &pb[..np] {
                        sum = sum.add(x.load(c, (o + j) as isize, len));
                    }
                    // s + 8 ≤ (c + 1)·cap: x0 + 8 ≤ nxp, y − y0 < rows.
                    sum.store8_f(sums, s);
                    x.load::<L>(c, i, len).store8_f(xs, s);
                }
            }
        }
        for y in y0..y1 {
            let ydeg = ((y > 0) as usize + (y + 1 < ny) as usize + np) as f32;
            let deg_inside = L::splat(ydeg + 2.0);
            for x0 in (0..nx).step_by(8) {
                let len = if FULL { 8 } else { (nx - x0).min(8) };
                let j = y * nx + x0;
                let i = base + j;
                // In bounds (FULL): j + 8 ≤ n, i + 8 ≤ base + n; the scratch as above.
                let s = (y - y0) * nxp + x0;
                let deg = block_degree(x0, nx, ydeg, deg_inside);
                let mut xc = [L::splat(0.0); 4];
                let mut gc = [L::splat(0.0); 4];
                let mut gx = L::splat(0.0);
                for c in 0..4 {
                    xc[c] = L::load8_f(xs, c * cap + s);
                    gc[c] = if FULL {
                        L::load8_f(g.comp(c), i)
                    } else {
                        L::load_f(g.comp(c), i as isize, len)
                    };
                    gx = gx.add(gc[c].mul(xc[c]));
                }
                for c in 0..4 {
                    let sum = L::load8_f(sums, c * cap + s);
                    let ax = gc[c]
                        .mul(gx)
                        .add(tik[c].mul(xc[c]))
                        .add(b.mul(deg.mul(xc[c]).sub(sum)));
                    let (v, is_apply) = match what {
                        StencilOut::Apply => (ax, true),
                        StencilOut::Residual { b: rhs, inv } => {
                            let bc = if FULL {
                                L::load8_f(rhs.comp(c), i)
                            } else {
                                L::load_f(rhs.comp(c), i as isize, len)
                            };
                            (bc.sub(ax).mul(L::splat(inv)), false)
                        }
                    };
                    let o = if FULL {
                        v.store8_h(out[c], j)
                    } else {
                        v.store_h(out[c], j, len)
                    };
                    // Apply: x·(A x); residual: r·r.
                    acc = acc.add(if is_apply { xc[c] } else { o }.mul(o));
                }
            }
        }
    }
    acc.sum()
}

avx_kernel!(stencil_plane_avx = stencil_plane [X: Source, const FULL: bool] [X, FULL] (
    g: &VecField4, p: OpParams, x: &X, what: StencilOut<'_>, k: usize, out: [&mut [f16]; 4],
    scr: &mut [f32]) -> f64);

/// The degrees of the block of eight cells from `x0` on a row of `nx` whose cells have
/// `ydeg` neighbours off the row: `deg_inside` (`ydeg + 2`) unless the block holds the
/// row's first or last cell.
#[inline(always)]
unsafe fn block_degree<L: Lanes>(x0: usize, nx: usize, ydeg: f32, deg_inside: L) -> L {
    if x0 > 0 && x0 + 8 < nx {
        return deg_inside;
    }
    let one = L::splat(1.0);
    L::splat(ydeg)
        .add(one.keep_in(x0, 1, nx))
        .add(one.keep_in(x0, 0, nx - 1))
}

/// Runs [`stencil_plane`] on every plane.
fn stencil<X: Source>(
    isa: Isa,
    g: &VecField4,
    p: OpParams,
    x: &X,
    what: StencilOut<'_>,
    out: &mut HalfVecField4,
) -> f64 {
    let d = g.dims();
    let Some(n) = plane_cells(d) else {
        return 0.0;
    };
    let (_, cap) = run_shape(d);
    let full = whole_blocks(d);
    let per: Vec<[f64; 1]> = planes_mut(out.comps_mut(), n)
        .map_init(
            || vec![0.0f32; 8 * cap],
            |scr, (k, o)| {
                [on_isa_blocks!(
                    isa,
                    full,
                    stencil_plane / stencil_plane_avx[_](g, p, x, what, k, o, scr)
                )]
            },
        )
        .collect();
    sum_planes(per)[0]
}

/// `q = A d`; returns `d·q` of the stored `q`.
pub fn apply(g: &VecField4, p: OpParams, d: &HalfVecField4, q: &mut HalfVecField4) -> f64 {
    let isa = isa();
    stencil(isa, g, p, d, StencilOut::Apply, q)
}

/// `r = inv_scale·(b − A x)`; returns `r·r` of the stored `r`.
pub fn residual(
    g: &VecField4,
    p: OpParams,
    b: &VecField4,
    x: &VecField4,
    inv_scale: f32,
    r: &mut HalfVecField4,
) -> f64 {
    let isa = isa();
    let what = StencilOut::Residual { b, inv: inv_scale };
    stencil(isa, g, p, x, what, r)
}

/// The update's step, if any: `x += α_x d`, `r −= α q`.
#[derive(Clone, Copy)]
struct Step<'a> {
    alpha: f32,
    alpha_x: f32,
    d: &'a HalfVecField4,
    q: &'a HalfVecField4,
}

/// The update on plane `k`: per run of rows, `x` and `r` a component a pass (the new
/// `r` into scratch; without a step `r` is only read), then `g` (into scratch) with
/// `s = (g·ρr)/(a + g·ρg)`, `a = β_T + β·deg`, `ρ = (1, 1, 1, a/(a + β_time))`, then
/// `z_c = (r_c − g_c s)/a_c` a component a pass (ustep::block_inverse); returns
/// `[r·z, r·r]` of the stored values.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn update_plane<L: Lanes, const FULL: bool>(
    g: &VecField4,
    p: OpParams,
    step: Option<Step<'_>>,
    r_in: Option<&HalfVecField4>,
    k: usize,
    mut xo: Option<[&mut [f32]; 4]>,
    mut ro: Option<[&mut [f16]; 4]>,
    mut zo: [&mut [f16]; 4],
    scr: &mut [f32],
) -> [f64; 2] {
    let d = g.dims();
    let (nx, ny) = (d.nx, d.ny);
    let n = nx * ny;
    let base = k * n;
    let (_, np) = neighbour_planes(d, k);
    let (rows, cap) = run_shape(d);
    let nxp = cap / rows;
    let (rs, rest) = scr.split_at_mut(4 * cap);
    let (gs, rest) = rest.split_at_mut(4 * cap);
    let (av, sv) = rest.split_at_mut(cap);
    let (bt, b, btime) = (L::splat(p.beta_t), L::splat(p.beta), L::splat(p.beta_time));
    // Per component, in row order, so the sums do not depend on the run length.
    let (mut arz, mut arr) = ([L::splat(0.0); 4], [L::splat(0.0); 4]);
    // A block of `len` cells at `start` (the whole-block form when FULL). In bounds when
    // FULL: every block lies in its row (x0 + 8 ≤ nx), so j + 8 ≤ n in a plane slice and
    // i + 8 ≤ base + n in a whole component; the scratch offsets as in stencil_plane.
    let ld_h = |v: &[f16], start: usize, len: usize| -> L {
        if FULL {
            L::load8_h(v, start)
        } else {
            L::load_h(v, start as isize, len)
        }
    };
    let ld_f = |v: &[f32], start: usize, len: usize| -> L {
        if FULL {
            L::load8_f(v, start)
        } else {
            L::load_f(v, start as isize, len)
        }
    };
    let st_h = |x: L, v: &mut [f16], start: usize, len: usize| -> L {
        if FULL {
            x.store8_h(v, start)
        } else {
            x.store_h(v, start, len)
        }
    };
    for y0 in (0..ny).step_by(rows) {
        let y1 = (y0 + rows).min(ny);
        for c in 0..4 {
            match (step, ro.as_mut(), xo.as_mut()) {
                (Some(st), Some(ro), Some(xo)) => {
                    let (al, alx) = (L::splat(st.alpha), L::splat(st.alpha_x));
                    let (dc, qc) = (st.d.comp(c), st.q.comp(c));
                    let (xc, rc) = (&mut *xo[c], &mut *ro[c]);
                    for y in y0..y1 {
                        for x0 in (0..nx).step_by(8) {
                            let len = if FULL { 8 } else { (nx - x0).min(8) };
                            let j = y * nx + x0;
                            let i = base + j;
                            let xv = ld_f(xc, j, len).add(alx.mul(ld_h(dc, i, len)));
                            if FULL {
                                xv.store8_f(xc, j);
                            } else {
                                xv.store_f(xc, j, len);
                            }
                            let r = ld_h(rc, j, len).sub(al.mul(ld_h(qc, i, len)));
                            st_h(r, rc, j, len).store8_f(rs, c * cap + (y - y0) * nxp + x0);
                        }
                    }
                }
                _ => {
                    let r_in = r_in.expect("an input r");
                    for y in y0..y1 {
                        for x0 in (0..nx).step_by(8) {
                            let len = if FULL { 8 } else { (nx - x0).min(8) };
                            let i = base + y * nx + x0;
                            let r: L = if FULL {
                                r_in.load8(c, i)
                            } else {
                                r_in.load(c, i as isize, len)
                            };
                            r.store8_f(rs, c * cap + (y - y0) * nxp + x0);
                        }
                    }
                }
            }
        }
        for y in y0..y1 {
            let ydeg = ((y > 0) as usize + (y + 1 < ny) as usize + np) as f32;
            let deg_inside = L::splat(ydeg + 2.0);
            for x0 in (0..nx).step_by(8) {
                let len = if FULL { 8 } else { (nx - x0).min(8) };
                let i = base + y * nx + x0;
                let s = (y - y0) * nxp + x0;
                let deg = block_degree(x0, nx, ydeg, deg_inside);
                let a = bt.add(b.mul(deg));
                // ρ = a / a_t weighs t's lane (ustep::block_inverse; 1 when β_time = 0).
                let rho = a.div(a.add(btime));
                let (mut gy, mut gg) = (L::splat(0.0), L::splat(0.0));
                for c in 0..4 {
                    let gv = ld_f(g.comp(c), i, len);
                    gv.store8_f(gs, c * cap + s);
                    let rv = L::load8_f(rs, c * cap + s);
                    if c == 3 {
                        gy = gy.add(gv.mul(rv).mul(rho));
                        gg = gg.add(gv.mul(gv).mul(rho));
                    } else {
                        gy = gy.add(gv.mul(rv));
                        gg = gg.add(gv.mul(gv));
                    }
                }
                a.store8_f(av, s);
                gy.div(a.add(gg)).store8_f(sv, s);
            }
        }
        for (c, zc) in zo.iter_mut().enumerate() {
            for y in y0..y1 {
                for x0 in (0..nx).step_by(8) {
                    let len = if FULL { 8 } else { (nx - x0).min(8) };
                    let j = y * nx + x0;
                    let s = (y - y0) * nxp + x0;
                    let rv = L::load8_f(rs, c * cap + s);
                    let gv = L::load8_f(gs, c * cap + s);
                    let a = L::load8_f(av, s);
                    let a = if c == 3 { a.add(btime) } else { a };
                    let sm = L::load8_f(sv, s);
                    let z = st_h(rv.sub(gv.mul(sm)).div(a), zc, j, len);
                    // Lanes past the row's end hold r = 0, so they add 0.
                    arz[c] = arz[c].add(rv.mul(z));
                    arr[c] = arr[c].add(rv.mul(rv));
                }
            }
        }
    }
    let total = |a: [L; 4]| a[0].add(a[1]).add(a[2]).add(a[3]).sum();
    [total(arz), total(arr)]
}

avx_kernel!(update_plane_avx = update_plane [const FULL: bool] [FULL] (
    g: &VecField4, p: OpParams, step: Option<Step<'_>>, r_in: Option<&HalfVecField4>, k: usize,
    xo: Option<[&mut [f32]; 4]>, ro: Option<[&mut [f16]; 4]>, zo: [&mut [f16]; 4],
    scr: &mut [f32]) -> [f64; 2]);

/// `x += α_x d`, `r −= α q`, `z = M⁻¹ r`; returns `[r·z, r·r]` of the stored values.
#[allow(clippy::too_many_arguments)]
pub fn cg_update(
    g: &VecField4,
    p: OpParams,
    alpha: f32,
    alpha_x: f32,
    d: &HalfVecField4,
    q: &HalfVecField4,
    x: &mut VecField4,
    r: &mut HalfVecField4,
    z: &mut HalfVecField4,
) -> [f64; 2] {
    let isa = isa();
    let dm = g.dims();
    let Some(n) = plane_cells(dm) else {
        return [0.0; 2];
    };
    let (_, cap) = run_shape(dm);
    let full = whole_blocks(dm);
    let step = Some(Step {
        alpha,
        alpha_x,
        d,
        q,
    });
    let per: Vec<[f64; 2]> = planes_mut(r.comps_mut(), n)
        .zip(planes_mut(z.comps_mut(), n))
        .zip(planes_mut(x.comps_mut(), n))
        .map_init(
            || vec![0.0f32; 10 * cap],
            |scr, (((k, ro), (_, zo)), (_, xo))| {
                let (xo, ro) = (Some(xo), Some(ro));
                let no_r: Option<&HalfVecField4> = None;
                on_isa_blocks!(
                    isa,
                    full,
                    update_plane / update_plane_avx [] (g, p, step, no_r, k, xo, ro, zo, scr)
                )
            },
        )
        .collect();
    sum_planes(per)
}

/// `z = M⁻¹ r`; returns `[r·z, r·r]` of the stored values.
pub fn precondition(
    g: &VecField4,
    p: OpParams,
    r: &HalfVecField4,
    z: &mut HalfVecField4,
) -> [f64; 2] {
    let isa = isa();
    let dm = g.dims();
    let Some(n) = plane_cells(dm) else {
        return [0.0; 2];
    };
    let (_, cap) = run_shape(dm);
    let full = whole_blocks(dm);
    let per: Vec<[f64; 2]> = planes_mut(z.comps_mut(), n)
        .map_init(
            || vec![0.0f32; 10 * cap],
            |scr, (k, zo)| {
                let (none_x, none_r) = (None, None);
                on_isa_blocks!(
                    isa,
                    full,
                    update_plane
                        / update_plane_avx [] (g, p, None, Some(r), k, none_x, none_r, zo, scr)
                )
            },
        )
        .collect();
    sum_planes(per)
}

/// An element-wise pass over blocks of eight cells of one plane's component.
#[inline(always)]
unsafe fn xpay_plane<L: Lanes>(z: &HalfVecField4, beta: f32, base: usize, dd: [&mut [f16]; 4]) {
    let bv = L::splat(beta);
    for (c, dc) in dd.into_iter().enumerate() {
        for j in (0..dc.len()).step_by(8) {
            let len = (dc.len() - j).min(8);
            let zv: L = z.load(c, (base + j) as isize, len);
            let dv = L::load_h(dc, j as isize, len);
            zv.add(bv.mul(dv)).store_h(dc, j, len);
        }
    }
}

avx_kernel!(xpay_plane_avx = xpay_plane [] [] (
    z: &HalfVecField4, beta: f32, base: usize, dd: [&mut [f16]; 4]) -> ());

/// `d = z + β d`.
pub fn xpay(z: &HalfVecField4, beta: f32, d: &mut HalfVecField4) {
    let isa = isa();
    let dm = d.dims();
    let Some(n) = plane_cells(dm) else {
        return;
    };
    planes_mut(d.comps_mut(), n)
        .for_each(|(k, dd)| on_isa!(isa, xpay_plane / xpay_plane_avx [] (z, beta, k * n, dd)));
}

#[inline(always)]
unsafe fn to_half_plane<L: Lanes>(
    src: &VecField4,
    inv: f32,
    base: usize,
    dd: [&mut [f16]; 4],
) -> f64 {
    let iv = L::splat(inv);
    let mut acc = L::splat(0.0);
    for (c, dc) in dd.into_iter().enumerate() {
        for j in (0..dc.len()).step_by(8) {
            let len = (dc.len() - j).min(8);
            let v = L::load_f(src.comp(c), (base + j) as isize, len);
            let h = v.mul(iv).store_h(dc, j, len);
            acc = acc.add(h.mul(h));
        }
    }
    acc.sum()
}

avx_kernel!(to_half_plane_avx = to_half_plane [] [] (
    src: &VecField4, inv: f32, base: usize, dd: [&mut [f16]; 4]) -> f64);

/// `dst = inv_scale·src` rounded to f16; returns `dst·dst` of the stored values.
pub fn to_half(src: &VecField4, inv_scale: f32, dst: &mut HalfVecField4) -> f64 {
    let isa = isa();
    let dm = dst.dims();
    let Some(n) = plane_cells(dm) else {
        return 0.0;
    };
    let per: Vec<[f64; 1]> = planes_mut(dst.comps_mut(), n)
        .map(|(k, dd)| {
            [on_isa!(
                isa,
                to_half_plane / to_half_plane_avx [] (src, inv_scale, k * n, dd)
            )]
        })
        .collect();
    sum_planes(per)[0]
}

/// `dst = scale·src`.
pub fn from_half(src: &HalfVecField4, scale: f32, dst: &mut VecField4) {
    for c in 0..4 {
        dst.comp_mut(c)
            .par_iter_mut()
            .zip(src.comp(c).par_iter())
            .for_each(|(o, h)| *o = scale * h.to_f32());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::ustep;

    thread_local! {
        /// Makes the kernels called from this thread take their partial-block form.
        pub(super) static PARTIAL_ONLY: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
        /// Makes the kernels called from this thread run on [`Portable`] lanes.
        pub(super) static PORTABLE_ONLY: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    }

    fn field(d: Dims, seed: u32) -> VecField4 {
        VecField4::from_fn(d, |[x, y, z, t]| {
            let h = |k: u32| {
                let v = (x as u32 * 73 + y as u32 * 151 + z as u32 * 283 + t as u32 * 419)
                    .wrapping_mul(2654435761)
                    .wrapping_add(seed * 97 + k * 31);
                ((v >> 8) % 2001) as f32 / 1000.0 - 1.0
            };
            glam::Vec4::new(h(0), h(1), h(2), h(3))
        })
    }

    const P: OpParams = OpParams {
        beta_t: 0.05,
        beta: 0.7,
        beta_time: 0.0,
    };

    /// Grids with rows of a multiple of eight and not, one-cell axes, and odd sizes.
    fn grids() -> Vec<Dims> {
        vec![
            Dims::new(16, 4, 3, 3),
            Dims::new(13, 5, 4, 2),
            Dims::new(3, 7, 2, 5),
            Dims::new(1, 9, 3, 1),
            Dims::new(24, 1, 1, 4),
            Dims::new(9, 70, 1, 1),
        ]
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-5 * a.abs().max(b.abs()).max(1e-12)
    }

    fn assert_vec_close(a: &VecField4, b: &VecField4, tol: f32, what: &str) {
        for c in 0..4 {
            for (i, (x, y)) in a.comp(c).iter().zip(b.comp(c)).enumerate() {
                assert!(
                    (x - y).abs() <= tol * (1.0 + y.abs()),
                    "{what}: component {c} cell {i}: {x} vs {y}"
                );
            }
        }
    }

    /// Every kernel against the f32 kernels of [`ustep`] on the f16 values (within f16's
    /// rounding of the output), and the AVX lanes against the portable ones, and the
    /// whole-block form against the partial-block one, bit for bit.
    #[test]
    fn kernels_are_the_f32_kernels_rounded_and_every_form_gives_the_same_bits() {
        // β_time = 0 and not: t's lane has its own diagonal.
        for beta_time in [0.0, 0.9] {
            kernels_match_with(OpParams { beta_time, ..P });
        }
    }

    fn kernels_match_with(p: OpParams) {
        let mut isas = vec![(Isa::Portable, false), (Isa::Portable, true)];
        if Isa::best() != Isa::Portable {
            isas.push((Isa::best(), false));
            isas.push((Isa::best(), true));
        }
        for d in grids() {
            let g = field(d, 1);
            let xh = HalfVecField4::from_f32(&field(d, 2));
            let x32 = xh.to_f32();
            let b = field(d, 3);
            let mut outs: Vec<Vec<(HalfVecField4, Vec<f64>)>> = vec![];
            for &(isa, partial) in &isas {
                PARTIAL_ONLY.with(|p| p.set(partial));
                PORTABLE_ONLY.with(|p| p.set(isa == Isa::Portable));
                let mut res = vec![];
                // apply
                let mut q = HalfVecField4::zeros(d);
                let dq = apply(&g, p, &xh, &mut q);
                let mut q32 = VecField4::zeros(d);
                let dq32 = ustep::apply(&g, p, &x32, &mut q32);
                assert_vec_close(&q.to_f32(), &q32, 1e-3, "apply");
                assert!((dq - dq32).abs() <= 1e-3 * dq32.abs(), "{dq} {dq32}");
                res.push((q, vec![dq]));
                // residual, scaled
                let mut r = HalfVecField4::zeros(d);
                let rr = residual(&g, p, &b, &x32, 0.25, &mut r);
                let mut r32 = VecField4::zeros(d);
                ustep::residual(&g, p, &b, &x32, &mut r32);
                for c in 0..4 {
                    r32.comp_mut(c).iter_mut().for_each(|v| *v *= 0.25);
                }
                assert_vec_close(&r.to_f32(), &r32, 1e-3, "residual");
                let stored = r.to_f32();
                assert!(close(rr, crate::kernels::dot::dot(&stored, &stored)));
                res.push((r.clone(), vec![rr]));
                // precondition
                let mut z = HalfVecField4::zeros(d);
                let [rz, rr2] = precondition(&g, p, &r, &mut z);
                let mut z32 = VecField4::zeros(d);
                ustep::precondition(&g, p, &stored, &mut z32);
                assert_vec_close(&z.to_f32(), &z32, 1e-3, "precondition");
                let zs = z.to_f32();
                assert!(close(rz, crate::kernels::dot::dot(&stored, &zs)), "{rz}");
                assert!(close(rr2, rr));
                res.push((z.clone(), vec![rz, rr2]));
                // update
                let (mut x, mut r2, mut z2) = (b.clone(), r.clone(), z.clone());
                let qh = res[0].0.clone();
                let [urz, urr] = cg_update(&g, p, 0.3, 0.6, &xh, &qh, &mut x, &mut r2, &mut z2);
                let mut xe = b.clone();
                for c in 0..4 {
                    for (o, v) in xe.comp_mut(c).iter_mut().zip(x32.comp(c)) {
                        *o += 0.6 * v;
                    }
                }
                assert_eq!(x, xe, "update's x");
                let qf = qh.to_f32();
                let mut re = stored.clone();
                for c in 0..4 {
                    for (o, v) in re.comp_mut(c).iter_mut().zip(qf.comp(c)) {
                        *o -= 0.3 * v;
                    }
                }
                assert_eq!(r2, HalfVecField4::from_f32(&re), "update's r");
                let mut z3 = HalfVecField4::zeros(d);
                let [prz, prr] = precondition(&g, p, &r2, &mut z3);
                assert_eq!(z2, z3, "update's z");
                assert!(close(urz, prz) && close(urr, prr));
                res.push((r2, vec![urz, urr]));
                res.push((z2, vec![]));
                // xpay
                let mut dd = xh.clone();
                xpay(&z, 0.5, &mut dd);
                let (zf, xf) = (z.to_f32(), xh.to_f32());
                let mut de = zf.clone();
                for c in 0..4 {
                    for (o, v) in de.comp_mut(c).iter_mut().zip(xf.comp(c)) {
                        *o += 0.5 * v;
                    }
                }
                assert_eq!(dd, HalfVecField4::from_f32(&de), "xpay");
                res.push((dd, vec![]));
                // to_half
                let mut h = HalfVecField4::zeros(d);
                let hh = to_half(&b, 0.5, &mut h);
                let mut be = b.clone();
                for c in 0..4 {
                    be.comp_mut(c).iter_mut().for_each(|v| *v *= 0.5);
                }
                assert_eq!(h, HalfVecField4::from_f32(&be), "to_half");
                let hs = h.to_f32();
                assert!(close(hh, crate::kernels::dot::dot(&hs, &hs)));
                let mut back = VecField4::zeros(d);
                from_half(&h, 2.0, &mut back);
                assert_vec_close(&back, &b, 1e-3, "from_half");
                res.push((h, vec![hh]));
                outs.push(res);
            }
            PARTIAL_ONLY.with(|p| p.set(false));
            PORTABLE_ONLY.with(|p| p.set(false));
            for o in &outs[1..] {
                for (k, (a, b)) in o.iter().zip(&outs[0]).enumerate() {
                    assert_eq!(a.0, b.0, "{d}: output {k} differs between forms");
                    assert_eq!(a.1, b.1, "{d}: sums {k} differ between forms");
                }
            }
        }
    }

    /// The reductions do not depend on the number of threads.
    #[test]
    fn sums_do_not_depend_on_the_thread_count() {
        let d = Dims::new(16, 8, 6, 5);
        let g = field(d, 4);
        let x = HalfVecField4::from_f32(&field(d, 5));
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut q = HalfVecField4::zeros(d);
                apply(&g, P, &x, &mut q)
            })
        };
        assert_eq!(run(1).to_bits(), run(3).to_bits());
    }
}
