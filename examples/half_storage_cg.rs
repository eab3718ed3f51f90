//! Measures the performance issue's first lever, "fewer bytes a cell": block-Jacobi PCG
//! with its vectors stored in 16 bits (f16 or bf16) and its arithmetic in f32, against the
//! shipped f32 PCG, on a real u-step system, CPU: time per iteration, iterations to a
//! relative residual, and how far the solution lands from the f32 one.
//!
//! ```sh
//! cargo run --release --example half_storage_cg -- A_DIR B_DIR
//! ```
//!
//! The system is the finest level's first one, as in `multigrid_preconditioner.rs`:
//! band-clamped A and B (band 5), `g` the gradient of A, right-hand side `g (A − B)`,
//! `β_T = 0.01`, `β = 0.5`. The 16-bit solver keeps `g`, `r`, `z`, `d` and `q` in 16 bits
//! and the iterate `x` in f32 (224 → 136 bytes a cell per iteration, counted as
//! `l0flow bench` counts the f32 one). Two forms of its kernels, both compiled for AVX2 +
//! F16C: one converts runs of cells to f32 scratch, runs the operator's per-cell formula
//! and converts back (f16 and bf16); one converts eight cells at a time in registers (f16).
//! They are a measurement, not the product's kernels (no GPU twin; the sums are not in the
//! shipped kernels' order). BENCHMARKS.md, session 19, has the numbers.

// The kernels index several component arrays by the same cell index.
#![allow(clippy::needless_range_loop)]

fn main() {
    #[cfg(target_arch = "x86_64")]
    x86::main();
    #[cfg(not(target_arch = "x86_64"))]
    eprintln!("half_storage_cg measures x86-64 kernels (AVX2 + F16C); nothing to do here");
}

#[cfg(target_arch = "x86_64")]
#[path = "support/ustep_system.rs"]
mod ustep_system;

/// Everything: the 16-bit kernels use x86-64 intrinsics.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::time::Instant;

    use half::{bf16, f16};
    use rayon::prelude::*;

    use l0flow::core::backend::prelude::*;
    use l0flow::core::kernels::ustep::OpParams;
    use l0flow::core::solve::{linear_solve_from_zero, LinearWork};
    use l0flow::core::{cpu::CpuBackend, Dims, Params, VecField4};

    /// A 16-bit float the rows convert through. The conversions are inlined into the
    /// kernels, which are compiled for AVX2 + F16C (checked at start-up).
    trait Half: Copy + Default + Send + Sync + 'static {
        fn to_f32_row(src: &[Self], dst: &mut [f32]);
        fn from_f32_row(src: &[f32], dst: &mut [Self]);
    }

    impl Half for f16 {
        #[inline(always)]
        fn to_f32_row(src: &[Self], dst: &mut [f32]) {
            use std::arch::x86_64::*;
            let n = src.len().min(dst.len());
            let mut j = 0;
            while j + 8 <= n {
                // SAFETY: j + 8 ≤ n bounds both 8-lane accesses; the kernels that inline this
                // run only after `is_x86_feature_detected!("f16c")` (main).
                unsafe {
                    let h = _mm_loadu_si128(src.as_ptr().add(j) as *const __m128i);
                    _mm256_storeu_ps(dst.as_mut_ptr().add(j), _mm256_cvtph_ps(h));
                }
                j += 8;
            }
            for k in j..n {
                dst[k] = src[k].to_f32();
            }
        }
        #[inline(always)]
        fn from_f32_row(src: &[f32], dst: &mut [Self]) {
            use std::arch::x86_64::*;
            let n = src.len().min(dst.len());
            let mut j = 0;
            while j + 8 <= n {
                // SAFETY: as in `to_f32_row`.
                unsafe {
                    let v = _mm256_loadu_ps(src.as_ptr().add(j));
                    let h = _mm256_cvtps_ph::<_MM_FROUND_TO_NEAREST_INT>(v);
                    _mm_storeu_si128(dst.as_mut_ptr().add(j) as *mut __m128i, h);
                }
                j += 8;
            }
            for k in j..n {
                dst[k] = f16::from_f32(src[k]);
            }
        }
    }

    impl Half for bf16 {
        #[inline(always)]
        fn to_f32_row(src: &[Self], dst: &mut [f32]) {
            for (d, s) in dst.iter_mut().zip(src) {
                *d = f32::from_bits((s.to_bits() as u32) << 16);
            }
        }
        #[inline(always)]
        fn from_f32_row(src: &[f32], dst: &mut [Self]) {
            // Round to nearest, ties to even (finite inputs).
            for (d, s) in dst.iter_mut().zip(src) {
                let b = s.to_bits();
                *d = bf16::from_bits(((b + 0x7fff + ((b >> 16) & 1)) >> 16) as u16);
            }
        }
    }

    /// A 4-component field stored in 16 bits, one `Vec` per component.
    struct Half4<H> {
        d: Dims,
        c: [Vec<H>; 4],
    }

    impl<H: Half> Half4<H> {
        fn zeros(d: Dims) -> Self {
            Half4 {
                d,
                c: std::array::from_fn(|_| vec![H::default(); d.len()]),
            }
        }

        fn from_f32(v: &VecField4) -> Self {
            let mut h = Self::zeros(v.dims());
            for c in 0..4 {
                H::from_f32_row(v.comp(c), &mut h.c[c]);
            }
            h
        }
    }

    /// Splits four component slices into the (t, z) planes of `n` cells, zipped.
    fn planes_mut<H: Send>(
        c: &mut [Vec<H>; 4],
        n: usize,
    ) -> impl IndexedParallelIterator<Item = (usize, [&mut [H]; 4])> {
        let [a, b, cc, dd] = c;
        a.par_chunks_mut(n)
            .zip(b.par_chunks_mut(n))
            .zip(cc.par_chunks_mut(n))
            .zip(dd.par_chunks_mut(n))
            .enumerate()
            .map(|(k, (((a, b), c), d))| (k, [a, b, c, d]))
    }

    /// The (t, z) planes next to plane `k` along z and t that exist (z − 1, z + 1,
    /// t − 1, t + 1).
    fn neighbour_planes(dm: Dims, k: usize) -> Vec<usize> {
        let (nz, nt) = (dm.nz, dm.nt);
        let (t, z) = (k / nz, k % nz);
        [
            (z > 0, k.wrapping_sub(1)),
            (z + 1 < nz, k + 1),
            (t > 0, k.wrapping_sub(nz)),
            (t + 1 < nt, k + nz),
        ]
        .into_iter()
        .filter_map(|(ok, kk)| ok.then_some(kk))
        .collect()
    }

    /// `q = A d` (the operator of SPEC §4.3) with 16-bit storage; returns `d·q` (of the
    /// stored `q`). Each (t, z) plane converts its own plane of `d` and `g` and the four
    /// neighbour planes of `d` (z ± 1, t ± 1), so every value is converted up to five times.
    fn apply<H: Half>(g: &Half4<H>, p: OpParams, d: &Half4<H>, q: &mut Half4<H>) -> f64 {
        let n = d.d.nx * d.d.ny;
        planes_mut(&mut q.c, n)
            .map_init(
                || {
                    let m = RUN_CELLS.max(d.d.nx);
                    vec![0.0f32; 4 * (m + 2 * d.d.nx) + 28 * m]
                },
                // SAFETY: main checks AVX2 and F16C before any solve.
                |scr, (k, qo)| unsafe { apply_plane(g, p, d, k, qo, scr) },
            )
            .sum()
    }

    /// [`apply`] on the (t, z) plane `k`.
    #[target_feature(enable = "avx,avx2,f16c")]
    unsafe fn apply_plane<H: Half>(
        g: &Half4<H>,
        p: OpParams,
        d: &Half4<H>,
        k: usize,
        qo: [&mut [H]; 4],
        scr: &mut [f32],
    ) -> f64 {
        let dm = d.d;
        let (nx, ny) = (dm.nx, dm.ny);
        let n = nx * ny;
        let planes = neighbour_planes(dm, k);
        let rows = (RUN_CELLS / nx).max(1);
        let mut dot = 0.0f64;
        for y0 in (0..ny).step_by(rows) {
            let y1 = (y0 + rows).min(ny);
            let (ya, yb) = (y0.saturating_sub(1), (y1 + 1).min(ny));
            let (m, mh) = ((y1 - y0) * nx, (yb - ya) * nx);
            let (xs, rest) = scr.split_at_mut(4 * mh);
            let (gs, rest) = rest.split_at_mut(4 * m);
            let (nbs, rest) = rest.split_at_mut(16 * m);
            let (os, rest) = rest.split_at_mut(m);
            let (sum, rest) = rest.split_at_mut(m);
            let (deg, rest) = rest.split_at_mut(m);
            let gx = &mut rest[..m];
            let base = k * n;
            for c in 0..4 {
                H::to_f32_row(
                    &d.c[c][base + ya * nx..base + yb * nx],
                    &mut xs[c * mh..(c + 1) * mh],
                );
                H::to_f32_row(
                    &g.c[c][base + y0 * nx..base + y1 * nx],
                    &mut gs[c * m..(c + 1) * m],
                );
                for (i, &kk) in planes.iter().enumerate() {
                    let o = kk * n;
                    H::to_f32_row(
                        &d.c[c][o + y0 * nx..o + y1 * nx],
                        &mut nbs[(i * 4 + c) * m..(i * 4 + c + 1) * m],
                    );
                }
            }
            for y in y0..y1 {
                for x in 0..nx {
                    deg[(y - y0) * nx + x] = ((x > 0) as usize
                        + (x + 1 < nx) as usize
                        + (y > 0) as usize
                        + (y + 1 < ny) as usize
                        + planes.len()) as f32;
                }
            }
            let off = (y0 - ya) * nx;
            gx.fill(0.0);
            for c in 0..4 {
                let (gc, xc) = (&gs[c * m..(c + 1) * m], &xs[c * mh + off..c * mh + off + m]);
                for j in 0..m {
                    gx[j] += gc[j] * xc[j];
                }
            }
            for c in 0..4 {
                let xh = &xs[c * mh..(c + 1) * mh];
                let xc = &xh[off..off + m];
                sum.fill(0.0);
                for y in y0..y1 {
                    let r = (y - y0) * nx;
                    let (srow, xrow) = (&mut sum[r..r + nx], &xc[r..r + nx]);
                    for j in 1..nx {
                        srow[j] += xrow[j - 1];
                    }
                    for j in 0..nx - 1 {
                        srow[j] += xrow[j + 1];
                    }
                    if y > 0 {
                        let up = &xh[(y - 1 - ya) * nx..(y - ya) * nx];
                        for j in 0..nx {
                            srow[j] += up[j];
                        }
                    }
                    if y + 1 < ny {
                        let dn = &xh[(y + 1 - ya) * nx..(y + 2 - ya) * nx];
                        for j in 0..nx {
                            srow[j] += dn[j];
                        }
                    }
                }
                for i in 0..planes.len() {
                    let nb = &nbs[(i * 4 + c) * m..(i * 4 + c + 1) * m];
                    for j in 0..m {
                        sum[j] += nb[j];
                    }
                }
                let gc = &gs[c * m..(c + 1) * m];
                for j in 0..m {
                    os[j] = gc[j] * gx[j] + p.beta_t * xc[j] + p.beta * (deg[j] * xc[j] - sum[j]);
                }
                let q = &mut qo[c][y0 * nx..y1 * nx];
                H::from_f32_row(os, q);
                H::to_f32_row(q, os);
                dot += dot8(xc, os);
            }
        }
        dot
    }

    /// Cells a kernel converts and computes at a time: its scratch stays in the first-level
    /// cache (as the shipped kernels' runs do).
    const RUN_CELLS: usize = 4096;

    /// `Σ a·b` in eight f32 lanes (so that it vectorises), then f64.
    #[inline(always)]
    fn dot8(a: &[f32], b: &[f32]) -> f64 {
        let mut acc = [0.0f32; 8];
        let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
        let (ra, rb) = (ca.remainder(), cb.remainder());
        for (x, y) in ca.zip(cb) {
            for l in 0..8 {
                acc[l] += x[l] * y[l];
            }
        }
        let tail: f32 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
        acc.iter().map(|&v| v as f64).sum::<f64>() + tail as f64
    }

    /// `x += α d`, `r −= α q`, `z = M⁻¹ r` (block Jacobi, Sherman–Morrison); returns
    /// `[r·z, r·r]`.
    #[allow(clippy::too_many_arguments)]
    fn update<H: Half>(
        g: &Half4<H>,
        p: OpParams,
        alpha: f32,
        d: &Half4<H>,
        q: &Half4<H>,
        x: &mut VecField4,
        r: &mut Half4<H>,
        z: &mut Half4<H>,
    ) -> [f64; 2] {
        let n = d.d.nx * d.d.ny;
        let xs = planes_mut(x.comps_mut(), n).map(|(_, x)| x);
        planes_mut(&mut r.c, n)
            .zip(planes_mut(&mut z.c, n))
            .zip(xs)
            .map_init(
                || vec![0.0f32; 21 * RUN_CELLS],
                // SAFETY: main checks AVX2 and F16C before any solve.
                |scr, (((k, ro), (_, zo)), xo)| unsafe {
                    update_plane(g, p, alpha, d, q, k, xo, ro, zo, scr)
                },
            )
            .reduce(|| [0.0; 2], |a, b| [a[0] + b[0], a[1] + b[1]])
    }

    /// [`update`] on the (t, z) plane `k`.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx,avx2,f16c")]
    unsafe fn update_plane<H: Half>(
        g: &Half4<H>,
        p: OpParams,
        alpha: f32,
        d: &Half4<H>,
        q: &Half4<H>,
        k: usize,
        xo: [&mut [f32]; 4],
        ro: [&mut [H]; 4],
        zo: [&mut [H]; 4],
        scr: &mut [f32],
    ) -> [f64; 2] {
        let dm = d.d;
        let (nx, ny) = (dm.nx, dm.ny);
        let n = nx * ny;
        // Neighbours off the (x, y) plane, the same for every cell of it.
        let inner = neighbour_planes(dm, k).len();
        let mut acc = [0.0f64; 2];
        for j0 in (0..n).step_by(RUN_CELLS) {
            let j1 = (j0 + RUN_CELLS).min(n);
            let m = j1 - j0;
            let (ds, rest) = scr.split_at_mut(4 * m);
            let (qs, rest) = rest.split_at_mut(4 * m);
            let (gs, rest) = rest.split_at_mut(4 * m);
            let (rs, rest) = rest.split_at_mut(4 * m);
            let (zs, rest) = rest.split_at_mut(4 * m);
            let deg = &mut rest[..m];
            let base = k * n;
            for c in 0..4 {
                let cr = c * m..(c + 1) * m;
                H::to_f32_row(&d.c[c][base + j0..base + j1], &mut ds[cr.clone()]);
                H::to_f32_row(&q.c[c][base + j0..base + j1], &mut qs[cr.clone()]);
                H::to_f32_row(&g.c[c][base + j0..base + j1], &mut gs[cr.clone()]);
                H::to_f32_row(&ro[c][j0..j1], &mut rs[cr]);
            }
            for (i, dg) in deg.iter_mut().enumerate() {
                let (y, x) = ((j0 + i) / nx, (j0 + i) % nx);
                *dg = ((x > 0) as usize
                    + (x + 1 < nx) as usize
                    + (y > 0) as usize
                    + (y + 1 < ny) as usize
                    + inner) as f32;
            }
            for c in 0..4 {
                let xr = &mut xo[c][j0..j1];
                let (dc, qc) = (&ds[c * m..(c + 1) * m], &qs[c * m..(c + 1) * m]);
                let rc = &mut rs[c * m..(c + 1) * m];
                for j in 0..m {
                    xr[j] += alpha * dc[j];
                    rc[j] -= alpha * qc[j];
                }
            }
            for j in 0..m {
                let a = p.beta_t + p.beta * deg[j];
                let gv = [gs[j], gs[m + j], gs[2 * m + j], gs[3 * m + j]];
                let rv = [rs[j], rs[m + j], rs[2 * m + j], rs[3 * m + j]];
                let gy = gv[0] * rv[0] + gv[1] * rv[1] + gv[2] * rv[2] + gv[3] * rv[3];
                let gg = gv[0] * gv[0] + gv[1] * gv[1] + gv[2] * gv[2] + gv[3] * gv[3];
                let sm = gy / (a + gg);
                for c in 0..4 {
                    zs[c * m + j] = (rv[c] - gv[c] * sm) / a;
                }
            }
            for c in 0..4 {
                let cr = c * m..(c + 1) * m;
                H::from_f32_row(&rs[cr.clone()], &mut ro[c][j0..j1]);
                H::from_f32_row(&zs[cr.clone()], &mut zo[c][j0..j1]);
                // The dots of the stored values.
                H::to_f32_row(&ro[c][j0..j1], &mut rs[cr.clone()]);
                H::to_f32_row(&zo[c][j0..j1], &mut zs[cr.clone()]);
                acc[0] += dot8(&rs[cr.clone()], &zs[cr.clone()]);
                acc[1] += dot8(&rs[cr.clone()], &rs[cr]);
            }
        }
        acc
    }

    /// `d = z + β d`.
    fn xpay<H: Half>(z: &Half4<H>, beta: f32, d: &mut Half4<H>) {
        let n = d.d.nx * d.d.ny;
        planes_mut(&mut d.c, n).for_each_init(
            || vec![0.0f32; 2 * RUN_CELLS],
            // SAFETY: main checks AVX2 and F16C before any solve.
            |scr, (k, dd)| unsafe { xpay_plane(z, beta, k, n, dd, scr) },
        );
    }

    /// [`xpay`] on the (t, z) plane `k`.
    #[target_feature(enable = "avx,avx2,f16c")]
    unsafe fn xpay_plane<H: Half>(
        z: &Half4<H>,
        beta: f32,
        k: usize,
        n: usize,
        dd: [&mut [H]; 4],
        scr: &mut [f32],
    ) {
        let (zs, ds) = scr.split_at_mut(RUN_CELLS);
        for (c, dc) in dd.into_iter().enumerate() {
            for j0 in (0..n).step_by(RUN_CELLS) {
                let j1 = (j0 + RUN_CELLS).min(n);
                let m = j1 - j0;
                H::to_f32_row(&z.c[c][k * n + j0..k * n + j1], &mut zs[..m]);
                H::to_f32_row(&dc[j0..j1], &mut ds[..m]);
                for j in 0..m {
                    ds[j] = zs[j] + beta * ds[j];
                }
                H::from_f32_row(&ds[..m], &mut dc[j0..j1]);
            }
        }
    }

    /// PCG from `x = 0` with 16-bit vectors: (iterations, seconds, seconds per iteration).
    fn pcg_half<H: Half>(
        g32: &VecField4,
        p: OpParams,
        b: &VecField4,
        tol: f64,
        x: &mut VecField4,
    ) -> (usize, f64, f64) {
        let d = b.dims();
        let g = Half4::<H>::from_f32(g32);
        let mut r = Half4::<H>::from_f32(b);
        let (mut z, mut dir, mut q) = (Half4::zeros(d), Half4::zeros(d), Half4::zeros(d));
        x.fill_zero();
        // z = M⁻¹ r by an update with α = 0 (x and r unchanged).
        let [mut rz, rr0] = update(&g, p, 0.0, &dir, &q, x, &mut r, &mut z);
        xpay(&z, 0.0, &mut dir);
        let target = tol * tol * rr0;
        let (mut rr, mut k) = (rr0, 0);
        let t0 = Instant::now();
        let mut t_iter = 0.0;
        while rr > target && k < 5000 {
            let ti = Instant::now();
            let dq = apply(&g, p, &dir, &mut q);
            let alpha = (rz / dq) as f32;
            let [rz_new, rr_new] = update(&g, p, alpha, &dir, &q, x, &mut r, &mut z);
            let beta = (rz_new / rz) as f32;
            xpay(&z, beta, &mut dir);
            (rz, rr) = (rz_new, rr_new);
            k += 1;
            t_iter += ti.elapsed().as_secs_f64();
        }
        (k, t0.elapsed().as_secs_f64(), t_iter / k.max(1) as f64)
    }

    /// The f16 kernels again with the conversions in registers: each block of eight cells is
    /// loaded, converted, computed and stored without scratch (AVX2 + F16C intrinsics), the
    /// form a shipped kernel would take. Needs rows of a multiple of 8 cells.
    mod simd {
        use super::*;
        use std::arch::x86_64::*;

        type F16s = Half4<f16>;

        /// Eight f16 at `v[i..i + 8]` as f32 lanes.
        #[inline(always)]
        unsafe fn ld(v: &[f16], i: usize) -> __m256 {
            debug_assert!(i + 8 <= v.len());
            _mm256_cvtph_ps(_mm_loadu_si128(v.as_ptr().add(i) as *const __m128i))
        }

        /// Stores eight lanes as f16 at `v[i..i + 8]`; returns the stored values as f32.
        #[inline(always)]
        unsafe fn st(v: &mut [f16], i: usize, x: __m256) -> __m256 {
            debug_assert!(i + 8 <= v.len());
            let h = _mm256_cvtps_ph::<_MM_FROUND_TO_NEAREST_INT>(x);
            _mm_storeu_si128(v.as_mut_ptr().add(i) as *mut __m128i, h);
            _mm256_cvtph_ps(h)
        }

        #[inline(always)]
        unsafe fn hsum(v: __m256) -> f64 {
            let mut a = [0.0f32; 8];
            _mm256_storeu_ps(a.as_mut_ptr(), v);
            a.iter().map(|&x| x as f64).sum()
        }

        /// The lanes of the eight cells from `x0` on a row of `nx` that have an x − 1 and an
        /// x + 1 neighbour (as masks), and their degrees with `ydeg` neighbours off the row.
        #[inline(always)]
        unsafe fn row_masks(x0: usize, nx: usize, ydeg: usize) -> (__m256, __m256, __m256) {
            let lane = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
            let xs = _mm256_add_ps(lane, _mm256_set1_ps(x0 as f32));
            let lo = _mm256_cmp_ps::<_CMP_GT_OQ>(xs, _mm256_setzero_ps());
            let hi = _mm256_cmp_ps::<_CMP_LT_OQ>(xs, _mm256_set1_ps((nx - 1) as f32));
            let one = _mm256_set1_ps(1.0);
            let deg = _mm256_add_ps(
                _mm256_set1_ps(ydeg as f32),
                _mm256_add_ps(_mm256_and_ps(lo, one), _mm256_and_ps(hi, one)),
            );
            (lo, hi, deg)
        }

        /// The sums of the grid neighbours of the eight cells at `i` (cell `j` of its
        /// plane, on row `y` of a plane of `nx` × `ny`) of component data `dc`; `planes`:
        /// the first cells of the neighbour planes that exist. x − 1 and x + 1 are
        /// unaligned loads masked at the row's ends (the mask drops the cell of the next
        /// or previous row they read there).
        #[inline(always)]
        unsafe fn neighbour_sum8(
            dc: &[f16],
            i: usize,
            j: usize,
            [nx, ny, y]: [usize; 3],
            planes: &[usize],
            has_lo: __m256,
            has_hi: __m256,
        ) -> __m256 {
            let lo = if i > 0 {
                ld(dc, i - 1)
            } else {
                _mm256_setzero_ps()
            };
            let hi = if i + 9 <= dc.len() {
                ld(dc, i + 1)
            } else {
                let mut a = [0.0f32; 8];
                for (l, v) in a.iter_mut().enumerate().take(7) {
                    *v = dc[i + 1 + l].to_f32();
                }
                _mm256_loadu_ps(a.as_ptr())
            };
            let mut sum = _mm256_add_ps(_mm256_and_ps(has_lo, lo), _mm256_and_ps(has_hi, hi));
            if y > 0 {
                sum = _mm256_add_ps(sum, ld(dc, i - nx));
            }
            if y + 1 < ny {
                sum = _mm256_add_ps(sum, ld(dc, i + nx));
            }
            for &o in planes {
                sum = _mm256_add_ps(sum, ld(dc, o + j));
            }
            sum
        }

        /// `(A x)_c = g_c (g·x) + β_T x_c + β (deg x_c − Σ_n x_n)` on eight cells.
        #[inline(always)]
        unsafe fn op8(
            gc: __m256,
            gx: __m256,
            xc: __m256,
            deg: __m256,
            sum: __m256,
            [bt, b]: [__m256; 2],
        ) -> __m256 {
            _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(gc, gx), _mm256_mul_ps(bt, xc)),
                _mm256_mul_ps(b, _mm256_sub_ps(_mm256_mul_ps(deg, xc), sum)),
            )
        }

        /// `q = A d`; returns `d·q` of the stored `q`.
        pub fn apply(g: &F16s, p: OpParams, d: &F16s, q: &mut F16s, split: bool) -> f64 {
            let n = d.d.nx * d.d.ny;
            planes_mut(&mut q.c, n)
                .map_init(
                    || vec![0.0f32; 8 * SPLIT_RUN.max(d.d.nx)],
                    // SAFETY: main checks AVX2 and F16C; every block is inside the plane
                    // (rows of a multiple of 8 cells, checked in `pcg`).
                    |scr, (k, qo)| unsafe {
                        if split {
                            apply_plane_split(g, p, d, k, qo, scr)
                        } else {
                            apply_plane(g, p, d, k, qo)
                        }
                    },
                )
                .sum()
        }

        /// [`apply_plane`] streaming a few arrays at a time: per run of whole rows, each
        /// component's neighbour sums (five streams of one array) into scratch, then the
        /// operator over `g` and the scratch into `q`.
        #[target_feature(enable = "avx,avx2,f16c")]
        unsafe fn apply_plane_split(
            g: &F16s,
            p: OpParams,
            d: &F16s,
            k: usize,
            qo: [&mut [f16]; 4],
            scr: &mut [f32],
        ) -> f64 {
            let dm = d.d;
            let (nx, ny) = (dm.nx, dm.ny);
            let n = nx * ny;
            let planes: Vec<usize> = neighbour_planes(dm, k)
                .into_iter()
                .map(|kk| kk * n)
                .collect();
            let base = k * n;
            let (bt, b) = (_mm256_set1_ps(p.beta_t), _mm256_set1_ps(p.beta));
            let rows = (SPLIT_RUN / nx).max(1);
            let cap = rows * nx;
            let (xs, sums) = scr.split_at_mut(4 * cap);
            let mut dot = _mm256_setzero_ps();
            for y0 in (0..ny).step_by(rows) {
                let y1 = (y0 + rows).min(ny);
                let (j0, m) = (y0 * nx, (y1 - y0) * nx);
                for c in 0..4 {
                    let dc = &d.c[c];
                    for jj in (0..m).step_by(8) {
                        let j = j0 + jj;
                        let i = base + j;
                        let (y, x0) = (j / nx, j % nx);
                        let (has_lo, has_hi, _) = row_masks(x0, nx, 0);
                        let sum = neighbour_sum8(dc, i, j, [nx, ny, y], &planes, has_lo, has_hi);
                        _mm256_storeu_ps(sums.as_mut_ptr().add(c * cap + jj), sum);
                        _mm256_storeu_ps(xs.as_mut_ptr().add(c * cap + jj), ld(dc, i));
                    }
                }
                for jj in (0..m).step_by(8) {
                    let j = j0 + jj;
                    let i = base + j;
                    let (y, x0) = (j / nx, j % nx);
                    let ydeg = (y > 0) as usize + (y + 1 < ny) as usize + planes.len();
                    let (_, _, deg) = row_masks(x0, nx, ydeg);
                    let mut xc = [_mm256_setzero_ps(); 4];
                    let mut gc = [_mm256_setzero_ps(); 4];
                    let mut gx = _mm256_setzero_ps();
                    for c in 0..4 {
                        xc[c] = _mm256_loadu_ps(xs.as_ptr().add(c * cap + jj));
                        gc[c] = ld(&g.c[c], i);
                        gx = _mm256_add_ps(gx, _mm256_mul_ps(gc[c], xc[c]));
                    }
                    for c in 0..4 {
                        let sum = _mm256_loadu_ps(sums.as_ptr().add(c * cap + jj));
                        let v = op8(gc[c], gx, xc[c], deg, sum, [bt, b]);
                        let stored = st(qo[c], j, v);
                        dot = _mm256_add_ps(dot, _mm256_mul_ps(xc[c], stored));
                    }
                }
            }
            hsum(dot)
        }

        #[target_feature(enable = "avx,avx2,f16c")]
        unsafe fn apply_plane(
            g: &F16s,
            p: OpParams,
            d: &F16s,
            k: usize,
            qo: [&mut [f16]; 4],
        ) -> f64 {
            let dm = d.d;
            let (nx, ny) = (dm.nx, dm.ny);
            let n = nx * ny;
            let planes: Vec<usize> = neighbour_planes(dm, k)
                .into_iter()
                .map(|kk| kk * n)
                .collect();
            let base = k * n;
            let (bt, b) = (_mm256_set1_ps(p.beta_t), _mm256_set1_ps(p.beta));
            let mut dot = _mm256_setzero_ps();
            for y in 0..ny {
                let ydeg = (y > 0) as usize + (y + 1 < ny) as usize + planes.len();
                for x0 in (0..nx).step_by(8) {
                    let j = y * nx + x0;
                    let i = base + j;
                    // x neighbours: the lanes at the row's ends have one.
                    let (has_lo, has_hi, deg) = row_masks(x0, nx, ydeg);
                    let mut xc = [_mm256_setzero_ps(); 4];
                    let mut gc = [_mm256_setzero_ps(); 4];
                    let mut gx = _mm256_setzero_ps();
                    for c in 0..4 {
                        xc[c] = ld(&d.c[c], i);
                        gc[c] = ld(&g.c[c], i);
                        gx = _mm256_add_ps(gx, _mm256_mul_ps(gc[c], xc[c]));
                    }
                    for c in 0..4 {
                        let dc = &d.c[c];
                        let sum = neighbour_sum8(dc, i, j, [nx, ny, y], &planes, has_lo, has_hi);
                        let v = op8(gc[c], gx, xc[c], deg, sum, [bt, b]);
                        let stored = st(qo[c], j, v);
                        dot = _mm256_add_ps(dot, _mm256_mul_ps(xc[c], stored));
                    }
                }
            }
            hsum(dot)
        }

        /// `x += α d`, `r −= α q`, `z = M⁻¹ r`; returns `[r·z, r·r]` of the stored values.
        #[allow(clippy::too_many_arguments)]
        pub fn update(
            g: &F16s,
            p: OpParams,
            alpha: f32,
            d: &F16s,
            q: &F16s,
            x: &mut VecField4,
            r: &mut F16s,
            z: &mut F16s,
            split: bool,
        ) -> [f64; 2] {
            let n = d.d.nx * d.d.ny;
            let xs = planes_mut(x.comps_mut(), n).map(|(_, x)| x);
            planes_mut(&mut r.c, n)
                .zip(planes_mut(&mut z.c, n))
                .zip(xs)
                .map_init(
                    || vec![0.0f32; 10 * SPLIT_RUN],
                    // SAFETY: as in `apply`.
                    |scr, (((k, ro), (_, zo)), xo)| unsafe {
                        if split {
                            update_plane_split(g, p, alpha, d, q, k, xo, ro, zo, scr)
                        } else {
                            update_plane(g, p, alpha, d, q, k, xo, ro, zo)
                        }
                    },
                )
                .reduce(|| [0.0; 2], |a, b| [a[0] + b[0], a[1] + b[1]])
        }

        /// Cells of a run of [`update_plane_split`] (its scratch, 10 runs, stays in L1).
        const SPLIT_RUN: usize = 512;

        /// [`update_plane`] streaming a few arrays at a time, as the shipped f32 kernels do:
        /// per run, `x` and `r` a component a pass, then `g` (with `s` and the diagonal
        /// weights into scratch), then `z` a component a pass.
        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = "avx,avx2,f16c")]
        unsafe fn update_plane_split(
            g: &F16s,
            p: OpParams,
            alpha: f32,
            d: &F16s,
            q: &F16s,
            k: usize,
            xo: [&mut [f32]; 4],
            ro: [&mut [f16]; 4],
            zo: [&mut [f16]; 4],
            scr: &mut [f32],
        ) -> [f64; 2] {
            let dm = d.d;
            let (nx, ny) = (dm.nx, dm.ny);
            let n = nx * ny;
            // Neighbours off the (x, y) plane, the same for every cell of it.
            let inner = neighbour_planes(dm, k).len();
            let base = k * n;
            let (bt, b, al) = (
                _mm256_set1_ps(p.beta_t),
                _mm256_set1_ps(p.beta),
                _mm256_set1_ps(alpha),
            );
            let (mut arz, mut arr) = (_mm256_setzero_ps(), _mm256_setzero_ps());
            let r_ = SPLIT_RUN;
            let (rs, rest) = scr.split_at_mut(4 * r_);
            let (gs, rest) = rest.split_at_mut(4 * r_);
            let (av, sv) = rest.split_at_mut(r_);
            for j0 in (0..n).step_by(r_) {
                let m = (j0 + r_).min(n) - j0;
                for c in 0..4 {
                    let (dc, qc, xc) = (&d.c[c], &q.c[c], xo[c].as_mut_ptr());
                    for jj in (0..m).step_by(8) {
                        let (j, i) = (j0 + jj, base + j0 + jj);
                        let xp = xc.add(j);
                        _mm256_storeu_ps(
                            xp,
                            _mm256_add_ps(_mm256_loadu_ps(xp), _mm256_mul_ps(al, ld(dc, i))),
                        );
                        let rc = _mm256_sub_ps(ld(ro[c], j), _mm256_mul_ps(al, ld(qc, i)));
                        _mm256_storeu_ps(rs.as_mut_ptr().add(c * r_ + jj), st(ro[c], j, rc));
                    }
                }
                for jj in (0..m).step_by(8) {
                    let (j, i) = (j0 + jj, base + j0 + jj);
                    let (y, x0) = (j / nx, j % nx);
                    let ydeg = (y > 0) as usize + (y + 1 < ny) as usize + inner;
                    let (_, _, deg) = row_masks(x0, nx, ydeg);
                    let a = _mm256_add_ps(bt, _mm256_mul_ps(b, deg));
                    let (mut gy, mut gg) = (_mm256_setzero_ps(), _mm256_setzero_ps());
                    for c in 0..4 {
                        let gv = ld(&g.c[c], i);
                        _mm256_storeu_ps(gs.as_mut_ptr().add(c * r_ + jj), gv);
                        let rv = _mm256_loadu_ps(rs.as_ptr().add(c * r_ + jj));
                        gy = _mm256_add_ps(gy, _mm256_mul_ps(gv, rv));
                        gg = _mm256_add_ps(gg, _mm256_mul_ps(gv, gv));
                    }
                    _mm256_storeu_ps(av.as_mut_ptr().add(jj), a);
                    _mm256_storeu_ps(
                        sv.as_mut_ptr().add(jj),
                        _mm256_div_ps(gy, _mm256_add_ps(a, gg)),
                    );
                }
                for c in 0..4 {
                    for jj in (0..m).step_by(8) {
                        let rv = _mm256_loadu_ps(rs.as_ptr().add(c * r_ + jj));
                        let gv = _mm256_loadu_ps(gs.as_ptr().add(c * r_ + jj));
                        let (a, sm) = (
                            _mm256_loadu_ps(av.as_ptr().add(jj)),
                            _mm256_loadu_ps(sv.as_ptr().add(jj)),
                        );
                        let zc = _mm256_div_ps(_mm256_sub_ps(rv, _mm256_mul_ps(gv, sm)), a);
                        let zs = st(zo[c], j0 + jj, zc);
                        arz = _mm256_add_ps(arz, _mm256_mul_ps(rv, zs));
                        arr = _mm256_add_ps(arr, _mm256_mul_ps(rv, rv));
                    }
                }
            }
            [hsum(arz), hsum(arr)]
        }

        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = "avx,avx2,f16c")]
        unsafe fn update_plane(
            g: &F16s,
            p: OpParams,
            alpha: f32,
            d: &F16s,
            q: &F16s,
            k: usize,
            xo: [&mut [f32]; 4],
            ro: [&mut [f16]; 4],
            zo: [&mut [f16]; 4],
        ) -> [f64; 2] {
            let dm = d.d;
            let (nx, ny) = (dm.nx, dm.ny);
            let n = nx * ny;
            // Neighbours off the (x, y) plane, the same for every cell of it.
            let inner = neighbour_planes(dm, k).len();
            let base = k * n;
            let (bt, b, al) = (
                _mm256_set1_ps(p.beta_t),
                _mm256_set1_ps(p.beta),
                _mm256_set1_ps(alpha),
            );
            let (mut arz, mut arr) = (_mm256_setzero_ps(), _mm256_setzero_ps());
            for y in 0..ny {
                let ydeg = (y > 0) as usize + (y + 1 < ny) as usize + inner;
                for x0 in (0..nx).step_by(8) {
                    let j = y * nx + x0;
                    let i = base + j;
                    let (_, _, deg) = row_masks(x0, nx, ydeg);
                    let a = _mm256_add_ps(bt, _mm256_mul_ps(b, deg));
                    let mut rv = [_mm256_setzero_ps(); 4];
                    let mut gv = [_mm256_setzero_ps(); 4];
                    let (mut gy, mut gg) = (_mm256_setzero_ps(), _mm256_setzero_ps());
                    for c in 0..4 {
                        let dc = ld(&d.c[c], i);
                        let xp = xo[c].as_ptr().add(j) as *mut f32;
                        _mm256_storeu_ps(
                            xp,
                            _mm256_add_ps(_mm256_loadu_ps(xp), _mm256_mul_ps(al, dc)),
                        );
                        let rc = _mm256_sub_ps(ld(ro[c], j), _mm256_mul_ps(al, ld(&q.c[c], i)));
                        rv[c] = st(ro[c], j, rc);
                        gv[c] = ld(&g.c[c], i);
                        gy = _mm256_add_ps(gy, _mm256_mul_ps(gv[c], rv[c]));
                        gg = _mm256_add_ps(gg, _mm256_mul_ps(gv[c], gv[c]));
                    }
                    let sm = _mm256_div_ps(gy, _mm256_add_ps(a, gg));
                    for c in 0..4 {
                        let zc = _mm256_div_ps(_mm256_sub_ps(rv[c], _mm256_mul_ps(gv[c], sm)), a);
                        let zs = st(zo[c], j, zc);
                        arz = _mm256_add_ps(arz, _mm256_mul_ps(rv[c], zs));
                        arr = _mm256_add_ps(arr, _mm256_mul_ps(rv[c], rv[c]));
                    }
                }
            }
            [hsum(arz), hsum(arr)]
        }

        /// `d = z + β d`.
        pub fn xpay(z: &F16s, beta: f32, d: &mut F16s) {
            let n = d.d.nx * d.d.ny;
            // SAFETY: as in `apply`.
            planes_mut(&mut d.c, n).for_each(|(k, dd)| unsafe { xpay_plane(z, beta, k * n, dd) });
        }

        #[target_feature(enable = "avx,avx2,f16c")]
        unsafe fn xpay_plane(z: &F16s, beta: f32, base: usize, dd: [&mut [f16]; 4]) {
            let bv = _mm256_set1_ps(beta);
            for (c, dc) in dd.into_iter().enumerate() {
                for j in (0..dc.len()).step_by(8) {
                    let v = _mm256_add_ps(ld(&z.c[c], base + j), _mm256_mul_ps(bv, ld(dc, j)));
                    st(dc, j, v);
                }
            }
        }

        /// PCG from `x = 0` with f16 vectors and these kernels: (iterations, seconds,
        /// seconds per iteration).
        pub fn pcg(
            split: bool,
            g32: &VecField4,
            p: OpParams,
            b: &VecField4,
            tol: f64,
            x: &mut VecField4,
        ) -> (usize, f64, f64) {
            let d = b.dims();
            assert!(
                d.nx % 8 == 0,
                "the register kernels need rows of a multiple of 8 cells"
            );
            let g = F16s::from_f32(g32);
            let mut r = F16s::from_f32(b);
            let (mut z, mut dir, mut q) = (F16s::zeros(d), F16s::zeros(d), F16s::zeros(d));
            x.fill_zero();
            let [mut rz, rr0] = update(&g, p, 0.0, &dir, &q, x, &mut r, &mut z, split);
            xpay(&z, 0.0, &mut dir);
            let target = tol * tol * rr0;
            let (mut rr, mut k) = (rr0, 0);
            let t0 = Instant::now();
            let mut t_iter = 0.0;
            let mut by_kernel = [0.0f64; 3];
            while rr > target && k < 5000 {
                let ti = Instant::now();
                let dq = apply(&g, p, &dir, &mut q, split);
                let t1 = Instant::now();
                let alpha = (rz / dq) as f32;
                let [rz_new, rr_new] = update(&g, p, alpha, &dir, &q, x, &mut r, &mut z, split);
                let t2 = Instant::now();
                let beta = (rz_new / rz) as f32;
                xpay(&z, beta, &mut dir);
                by_kernel[0] += (t1 - ti).as_secs_f64();
                by_kernel[1] += (t2 - t1).as_secs_f64();
                by_kernel[2] += t2.elapsed().as_secs_f64();
                (rz, rr) = (rz_new, rr_new);
                k += 1;
                t_iter += ti.elapsed().as_secs_f64();
            }
            let per = |s: f64| 1e3 * s / k.max(1) as f64;
            println!(
                "    (f16 in registers{}, per iteration: apply {:.1} ms, update {:.1} ms, xpay {:.1} ms)",
                if split { ", few streams a pass" } else { "" },
                per(by_kernel[0]),
                per(by_kernel[1]),
                per(by_kernel[2])
            );
            (k, t0.elapsed().as_secs_f64(), t_iter / k.max(1) as f64)
        }
    }

    fn rel_diff(a: &VecField4, b: &VecField4) -> f64 {
        let (mut num, mut den) = (0.0f64, 0.0f64);
        for c in 0..4 {
            for (x, y) in a.comp(c).iter().zip(b.comp(c)) {
                num += ((x - y) as f64).powi(2);
                den += (*y as f64).powi(2);
            }
        }
        (num / den).sqrt()
    }

    pub fn main() {
        assert!(
            is_x86_feature_detected!("avx2") && is_x86_feature_detected!("f16c"),
            "this measurement needs an x86-64 CPU with AVX2 and F16C"
        );
        let super::ustep_system::System { dims: d, g, rhs, p } = super::ustep_system::from_args();
        let be = CpuBackend;
        println!(
            "{:<14} {:>6} {:>6} {:>9} {:>12} {:>14} {:>16}",
            "storage", "tol", "iters", "seconds", "ms / iter", "|x − x32|/|x32|", "true rel. res."
        );
        let mut w = LinearWork::new(&be, d).unwrap();
        let true_res = |x: &VecField4| {
            let mut r = VecField4::zeros(d);
            let rr = be.residual(&g, p, &rhs, x, &mut r);
            (rr / be.dot(&rhs, &rhs)).sqrt()
        };
        // Touch every buffer once before timing (first-touch page faults).
        let mut x32 = VecField4::zeros(d);
        let warm = Params {
            tol: 0.5,
            ..Params::default()
        };
        linear_solve_from_zero(&be, &warm, &g, p, &rhs, &mut x32, &mut w).unwrap();
        for tol in [1e-2f64, 1e-3] {
            let params = Params {
                tol: tol as f32,
                max_linear_iters: 5000,
                ..Params::default()
            };
            let t0 = Instant::now();
            let s = linear_solve_from_zero(&be, &params, &g, p, &rhs, &mut x32, &mut w).unwrap();
            let secs = t0.elapsed().as_secs_f64();
            println!(
                "{:<14} {:>6} {:>6} {:>9.3} {:>12.1} {:>14} {:>16.2e}",
                "f32 (shipped)",
                tol,
                s.iterations,
                secs,
                1e3 * secs / s.iterations.max(1) as f64,
                "-",
                true_res(&x32)
            );
            let mut xh = VecField4::zeros(d);
            for name in ["f16", "f16, registers", "f16, reg. split", "bf16"] {
                let (k, secs, per) = match name {
                    "f16" => pcg_half::<f16>(&g, p, &rhs, tol, &mut xh),
                    "bf16" => pcg_half::<bf16>(&g, p, &rhs, tol, &mut xh),
                    "f16, registers" => simd::pcg(false, &g, p, &rhs, tol, &mut xh),
                    _ => simd::pcg(true, &g, p, &rhs, tol, &mut xh),
                };
                println!(
                    "{:<14} {:>6} {:>6} {:>9.3} {:>12.1} {:>14.2e} {:>16.2e}",
                    name,
                    tol,
                    k,
                    secs,
                    1e3 * per,
                    rel_diff(&xh, &x32),
                    true_res(&xh)
                );
            }
        }
    }
}
