//! [`CpuBackend`]: the [`Backend`](crate::Backend) families over the rayon kernels of
//! [`crate::kernels`], one impl per family.

use rayon::prelude::*;

use crate::backend::{
    Buffers, CgBatch, CgState, Lent, LevelSetOps, LinearOps, MemoryOps, SamplingOps, VStepOps,
};
use crate::error::Result;
use crate::field::{Dims, Field4, Frames, HalfVecField4, VecField4};
use crate::kernels::{self, splat::SplatBuffers, ustep::OpParams};
use crate::solve::PcgWork;

/// The reference backend: host memory, rayon threads.
#[derive(Clone, Copy, Debug, Default)]
pub struct CpuBackend;

impl Buffers for CpuBackend {
    type Scalar = Field4;
    type Vector = VecField4;
    type Mask = Vec<u8>;
    type Splat = SplatBuffers;
    type HalfVector = HalfVecField4;
}

impl MemoryOps for CpuBackend {
    fn describe(&self) -> String {
        format!("cpu (rayon, {} threads)", rayon::current_num_threads())
    }
    fn scalar(&self, dims: Dims) -> Result<Field4> {
        Ok(Field4::zeros(dims))
    }
    fn vector(&self, dims: Dims) -> Result<VecField4> {
        Ok(VecField4::zeros(dims))
    }
    fn mask(&self, dims: Dims) -> Result<Vec<u8>> {
        Ok(vec![0; dims.len()])
    }
    fn half_vector(&self, dims: Dims) -> Result<HalfVecField4> {
        Ok(HalfVecField4::zeros(dims))
    }
    fn half_dims(&self, v: &HalfVecField4) -> Dims {
        v.dims()
    }
    fn scalar_dims(&self, s: &Field4) -> Dims {
        s.dims()
    }
    fn vector_dims(&self, v: &VecField4) -> Dims {
        v.dims()
    }
    fn upload_scalar(&self, f: &Field4) -> Result<Field4> {
        Ok(f.clone())
    }
    fn upload_scalar_owned(&self, f: Field4) -> Result<Field4> {
        Ok(f)
    }
    fn upload_vector(&self, f: &VecField4) -> Result<VecField4> {
        Ok(f.clone())
    }
    fn upload_vector_owned(&self, f: VecField4) -> Result<VecField4> {
        Ok(f)
    }
    fn lend_vector<'a>(&self, f: &'a VecField4) -> Result<Lent<'a, VecField4>>
    where
        VecField4: 'a,
    {
        Ok(Lent::Borrowed(f))
    }
    fn lend_frames<'a>(
        &self,
        f: &'a Field4,
        _range: std::ops::Range<usize>,
    ) -> Result<(Lent<'a, Field4>, usize)>
    where
        Field4: 'a,
    {
        Ok((Lent::Borrowed(f), 0))
    }
    fn download_scalar(&self, s: &Field4) -> Result<Field4> {
        Ok(s.clone())
    }
    fn download_vector(&self, v: &VecField4) -> Result<VecField4> {
        Ok(v.clone())
    }
    fn download_scalar_owned(&self, s: Field4) -> Result<Field4> {
        Ok(s)
    }
    fn download_vector_owned(&self, v: VecField4) -> Result<VecField4> {
        Ok(v)
    }
    fn copy_vector(&self, src: &VecField4, dst: &mut VecField4) {
        for c in 0..4 {
            dst.comp_mut(c)
                .par_chunks_mut(1 << 14)
                .zip(src.comp(c).par_chunks(1 << 14))
                .for_each(|(d, s)| d.copy_from_slice(s));
        }
    }
    fn zero_vector(&self, dst: &mut VecField4) {
        for c in 0..4 {
            dst.comp_mut(c)
                .par_chunks_mut(1 << 14)
                .for_each(|d| d.fill(0.0));
        }
    }
    /// Frees the composition's scratch ([`kernels::compose::release_scratch`]).
    fn end_level(&self) {
        kernels::compose::release_scratch();
    }
    fn check_memory(&self, bytes: u64) -> Result<()> {
        check_host_memory(bytes, "the CPU backend")
    }
    fn mask_bytes(&self) -> u64 {
        1
    }
    /// Every kernel has finished when it returns.
    fn finish(&self) {}
    fn check(&self) -> Result<()> {
        Ok(())
    }
}

impl SamplingOps for CpuBackend {
    fn gradient(&self, psi: &Field4, out: &mut VecField4) {
        kernels::grad::gradient(psi, out)
    }
    fn warp(&self, psi: &Field4, u: &VecField4, alpha: f32, out: &mut Field4) {
        kernels::warp::warp(psi, u, alpha, out)
    }
    fn warp_frames(&self, psi: &Field4, u: &VecField4, alpha: f32, f: Frames, out: &mut Field4) {
        kernels::warp::warp_frames(psi, u, alpha, f, out)
    }
    fn rewarp_frames(
        &self,
        psi: &Field4,
        u: &VecField4,
        moved: &VecField4,
        alpha: f32,
        f: Frames,
        out: &mut Field4,
    ) {
        kernels::warp::rewarp_frames(psi, u, moved, alpha, f, out)
    }
    fn restrict(&self, fine: &Field4, scale: f32, coarse: &mut Field4) {
        kernels::resample::restrict(fine, scale, coarse)
    }
    fn restrict_vector(&self, fine: &VecField4, scale: f32, coarse: &mut VecField4) {
        kernels::resample::restrict_vector(fine, scale, coarse)
    }
    fn prolong(&self, coarse: &VecField4, fine: &mut VecField4) {
        kernels::resample::prolong(coarse, fine)
    }
    fn compose(&self, u1: &VecField4, du: &VecField4, out: &mut VecField4) {
        kernels::compose::compose(u1, du, out)
    }
}

impl LinearOps for CpuBackend {
    fn data_rhs(&self, g: &VecField4, s: &Field4, t: &Field4, b: &mut VecField4) {
        kernels::rhs::data_rhs(g, s, t, b)
    }
    fn apply(&self, g: &VecField4, p: OpParams, x: &VecField4, out: &mut VecField4) -> f64 {
        kernels::ustep::apply(g, p, x, out)
    }
    fn residual(
        &self,
        g: &VecField4,
        p: OpParams,
        b: &VecField4,
        x: &VecField4,
        r: &mut VecField4,
    ) -> f64 {
        kernels::ustep::residual(g, p, b, x, r)
    }
    fn precondition(
        &self,
        g: &VecField4,
        p: OpParams,
        r: &VecField4,
        z: &mut VecField4,
    ) -> [f64; 2] {
        kernels::ustep::precondition(g, p, r, z)
    }
    fn cg_update(
        &self,
        g: &VecField4,
        p: OpParams,
        alpha: f32,
        d: &VecField4,
        q: &VecField4,
        x: &mut VecField4,
        r: &mut VecField4,
        z: &mut VecField4,
    ) -> [f64; 2] {
        kernels::ustep::cg_update(g, p, alpha, d, q, x, r, z)
    }
    fn cg_iterations(
        &self,
        g: &VecField4,
        p: OpParams,
        s: CgState,
        target: f64,
        n: usize,
        x: &mut VecField4,
        w: &mut PcgWork<HalfVecField4>,
    ) -> CgBatch {
        crate::solve::pcg::cg_iterations_on_host(self, g, p, s, target, n, x, w)
    }
    fn to_half(&self, src: &VecField4, inv_scale: f32, dst: &mut HalfVecField4) -> f64 {
        kernels::half_cg::to_half(src, inv_scale, dst)
    }
    fn from_half(&self, src: &HalfVecField4, scale: f32, dst: &mut VecField4) {
        kernels::half_cg::from_half(src, scale, dst)
    }
    fn apply_half(
        &self,
        g: &VecField4,
        p: OpParams,
        d: &HalfVecField4,
        q: &mut HalfVecField4,
    ) -> f64 {
        kernels::half_cg::apply(g, p, d, q)
    }
    fn residual_half(
        &self,
        g: &VecField4,
        p: OpParams,
        b: &VecField4,
        x: &VecField4,
        inv_scale: f32,
        r: &mut HalfVecField4,
    ) -> f64 {
        kernels::half_cg::residual(g, p, b, x, inv_scale, r)
    }
    fn precondition_half(
        &self,
        g: &VecField4,
        p: OpParams,
        r: &HalfVecField4,
        z: &mut HalfVecField4,
    ) -> [f64; 2] {
        kernels::half_cg::precondition(g, p, r, z)
    }
    fn cg_update_half(
        &self,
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
        kernels::half_cg::cg_update(g, p, alpha, alpha_x, d, q, x, r, z)
    }
    fn xpay_half(&self, z: &HalfVecField4, beta: f32, d: &mut HalfVecField4) {
        kernels::half_cg::xpay(z, beta, d)
    }
    fn xpay(&self, z: &VecField4, beta: f32, d: &mut VecField4) {
        kernels::vecops::xpay(z, beta, d)
    }
    fn axpy_vector(&self, alpha: f32, x: &VecField4, y: &mut VecField4) {
        kernels::vecops::axpy(alpha, x, y)
    }
    fn dot(&self, a: &VecField4, b: &VecField4) -> f64 {
        kernels::dot::dot(a, b)
    }
    fn mean_vector(&self, a: &VecField4, b: &VecField4, out: &mut VecField4) {
        kernels::vecops::mean_vector(a, b, out)
    }
    fn jacobi_sweep(
        &self,
        g: &VecField4,
        p: OpParams,
        omega: f32,
        b: &VecField4,
        x: &VecField4,
        out: &mut VecField4,
    ) {
        kernels::ustep::jacobi_sweep(g, p, omega, b, x, out)
    }
    fn all_finite(&self, v: &VecField4) -> bool {
        kernels::vecops::all_finite(v)
    }
}

impl VStepOps for CpuBackend {
    fn vstep_mask(&self, u: &VecField4, threshold: f32, mask: &mut Vec<u8>) -> usize {
        kernels::vstep::vstep_mask(u, threshold, mask)
    }
    fn add_dtv(&self, u: &VecField4, mask: &Vec<u8>, beta_a: f32, b: &mut VecField4) {
        kernels::vstep::add_dtv(u, mask, beta_a, b)
    }
}

impl LevelSetOps for CpuBackend {
    fn clamp_band(&self, psi: &Field4, band: f32, out: &mut Field4) {
        kernels::band::clamp_band(psi, band, out)
    }
    fn error(&self, a: &Field4, b: &Field4) -> f64 {
        kernels::metric::error(a, b)
    }
    fn blend(&self, a: &Field4, b: &Field4, alpha: f32, out: &mut Field4) {
        kernels::blend::blend(a, b, alpha, out)
    }
    fn project_step(&self, w: &Field4, t: &Field4, band: f32, max_step: f32, out: &mut VecField4) {
        kernels::project::project_step(w, t, band, max_step, out)
    }
    fn splat(&self, dims: Dims, ceiling: f32) -> Result<SplatBuffers> {
        Ok(SplatBuffers::with_ceiling(dims, ceiling))
    }
    fn splat_key(&self, s: &mut SplatBuffers, psi: &Field4, u: &VecField4, shift: f32, f: Frames) {
        kernels::splat::splat_key(s, psi, u, shift, f)
    }
    fn splat_accumulate(
        &self,
        s: &mut SplatBuffers,
        psi: &Field4,
        u: &VecField4,
        shift: f32,
        gain: f32,
        accept: f32,
        f: Frames,
    ) {
        kernels::splat::splat_accumulate(s, psi, u, shift, gain, accept, f)
    }
    fn splat_key_list(
        &self,
        s: &mut SplatBuffers,
        psi: &Field4,
        at: &VecField4,
        u: &VecField4,
        shift: f32,
        f: Frames,
    ) {
        kernels::splat::splat_key_list(s, psi, at, u, shift, f)
    }
    fn splat_accumulate_list(
        &self,
        s: &mut SplatBuffers,
        psi: &Field4,
        at: &VecField4,
        u: &VecField4,
        shift: f32,
        gain: f32,
        accept: f32,
        f: Frames,
    ) {
        kernels::splat::splat_accumulate_list(s, psi, at, u, shift, gain, accept, f)
    }
    fn splat_fields(&self, dims: Dims, ceiling: f32, fields: usize) -> Result<SplatBuffers> {
        Ok(SplatBuffers::with_fields(dims, ceiling, fields))
    }
    fn splat_carry(
        &self,
        s: &mut SplatBuffers,
        psi: &Field4,
        land: &VecField4,
        carried: &[Option<&VecField4>],
        accept: f32,
    ) {
        kernels::splat::splat_carry(s, psi, land, carried, accept)
    }
    fn splat_resolve_field(&self, s: &SplatBuffers, k: usize, out: &mut VecField4) {
        kernels::splat::splat_resolve_field(s, k, out)
    }
    fn splat_resolve(&self, s: &SplatBuffers, out: &mut VecField4) {
        kernels::splat::splat_resolve(s, out)
    }
    fn fill_holes(&self, src: &VecField4, fallback: Option<&VecField4>, out: &mut VecField4) {
        kernels::splat::fill_holes(src, fallback, out)
    }
    fn fill_holes_passes(
        &self,
        u: &mut VecField4,
        passes: usize,
        fallback: &VecField4,
    ) -> Result<()> {
        kernels::splat::fill_holes_in_place(u, passes, fallback);
        Ok(())
    }
}

/// Available host memory in bytes (Linux `MemAvailable`), if known.
pub fn available_host_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Refuses a run that needs more than the available host memory.
pub fn check_host_memory(bytes: u64, who: &str) -> Result<()> {
    if let Some(avail) = available_host_memory() {
        if bytes > avail {
            return Err(crate::Error::invalid(format!(
                "this registration needs about {:.1} GiB on {who} but only {:.1} GiB is available: \
                 register on a coarser grid (fewer cells) or free memory",
                bytes as f64 / (1u64 << 30) as f64,
                avail as f64 / (1u64 << 30) as f64
            )));
        }
    }
    Ok(())
}
