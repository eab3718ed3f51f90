//! Device buffers: allocation, transfers, copies, and the queue's housekeeping.

use super::*;

impl MemoryOps for GpuBackend {
    fn describe(&self) -> String {
        self.ctx.describe()
    }

    fn scalar(&self, dims: Dims) -> Result<GpuScalar> {
        Self::check_cells(dims)?;
        Ok(GpuScalar {
            buf: self.alloc("scalar field", 4 * dims.len() as u64, None)?,
            dims,
        })
    }

    fn vector(&self, dims: Dims) -> Result<GpuVector> {
        Self::check_cells(dims)?;
        let b = 4 * dims.len() as u64;
        Ok(GpuVector {
            comps: [
                self.alloc("vector field", b, None)?,
                self.alloc("vector field", b, None)?,
                self.alloc("vector field", b, None)?,
                self.alloc("vector field", b, None)?,
            ],
            dims,
        })
    }

    fn mask(&self, dims: Dims) -> Result<GpuMask> {
        Self::check_cells(dims)?;
        Ok(GpuMask {
            buf: self.alloc("v-step mask", 4 * dims.len() as u64, None)?,
        })
    }

    fn half_vector(&self, dims: Dims) -> Result<GpuHalfVector> {
        Self::check_cells(dims)?;
        // wgpu zero-fills new buffers, so the pad cell of an odd grid starts at 0.
        let b = 4 * words(dims).max(1) as u64;
        Ok(GpuHalfVector {
            bufs: [
                self.alloc("16-bit vector field", b, None)?,
                self.alloc("16-bit vector field", b, None)?,
                self.alloc("16-bit vector field", b, None)?,
                self.alloc("16-bit vector field", b, None)?,
            ],
            dims,
        })
    }

    fn scalar_dims(&self, s: &GpuScalar) -> Dims {
        s.dims
    }

    fn vector_dims(&self, v: &GpuVector) -> Dims {
        v.dims
    }

    fn half_dims(&self, v: &GpuHalfVector) -> Dims {
        v.dims
    }

    fn upload_scalar(&self, f: &Field4) -> Result<GpuScalar> {
        Self::check_cells(f.dims())?;
        let bytes: &[u8] = bytemuck::cast_slice(f.data());
        Ok(GpuScalar {
            buf: self.alloc("scalar field", bytes.len() as u64, Some(bytes))?,
            dims: f.dims(),
        })
    }

    fn upload_scalar_owned(&self, f: Field4) -> Result<GpuScalar> {
        self.upload_scalar(&f)
    }

    fn upload_vector_owned(&self, f: VecField4) -> Result<GpuVector> {
        self.upload_vector(&f)
    }

    fn upload_vector(&self, f: &VecField4) -> Result<GpuVector> {
        Self::check_cells(f.dims())?;
        let up = |c: usize| {
            let bytes: &[u8] = bytemuck::cast_slice(f.comp(c));
            self.alloc("vector field", bytes.len() as u64, Some(bytes))
        };
        Ok(GpuVector {
            comps: [up(0)?, up(1)?, up(2)?, up(3)?],
            dims: f.dims(),
        })
    }

    fn lend_frames<'a>(
        &self,
        f: &'a Field4,
        range: std::ops::Range<usize>,
    ) -> Result<(Lent<'a, GpuScalar>, usize)>
    where
        GpuScalar: 'a,
    {
        let d = f.dims();
        let dims = Dims {
            nt: range.len(),
            ..d
        };
        Self::check_cells(dims)?;
        let n = d.frame_len();
        let bytes: &[u8] = bytemuck::cast_slice(&f.data()[range.start * n..range.end * n]);
        let buf = self.alloc("scalar field", bytes.len() as u64, Some(bytes))?;
        Ok((Lent::Owned(GpuScalar { buf, dims }), range.start))
    }

    fn download_scalar(&self, s: &GpuScalar) -> Result<Field4> {
        let data = self.download(&s.buf, s.dims.len());
        self.ctx.check()?;
        Field4::from_vec(s.dims, data)
    }

    fn download_vector(&self, v: &GpuVector) -> Result<VecField4> {
        let n = v.dims.len();
        let comps = [
            self.download(&v.comps[0], n),
            self.download(&v.comps[1], n),
            self.download(&v.comps[2], n),
            self.download(&v.comps[3], n),
        ];
        self.ctx.check()?;
        VecField4::from_components(v.dims, comps)
    }

    fn copy_vector(&self, src: &GpuVector, dst: &mut GpuVector) {
        let mut enc = self.encoder();
        for c in 0..4 {
            enc.copy_buffer_to_buffer(
                &src.comps[c],
                0,
                &dst.comps[c],
                0,
                4 * src.dims.len() as u64,
            );
        }
        self.ctx.queue.submit([enc.finish()]);
    }

    fn zero_vector(&self, dst: &mut GpuVector) {
        let mut enc = self.encoder();
        for c in 0..4 {
            enc.clear_buffer(&dst.comps[c], 0, None);
        }
        self.ctx.queue.submit([enc.finish()]);
    }

    fn end_level(&self) {
        self.bind_groups.borrow_mut().clear();
    }

    fn check_memory(&self, bytes: u64) -> Result<()> {
        // wgpu cannot report free device memory; a software adapter uses host memory.
        if crate::context::is_software(&self.ctx.info) {
            return l0flow_core::cpu::check_host_memory(
                bytes,
                &format!("the software GPU {}", self.ctx.info.name),
            );
        }
        Ok(())
    }

    fn mask_bytes(&self) -> u64 {
        4
    }

    fn finish(&self) {
        let _ = self.ctx.device.poll(wgpu::PollType::wait_indefinitely());
    }

    fn check(&self) -> Result<()> {
        self.ctx.check()
    }
}
