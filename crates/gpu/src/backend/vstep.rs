//! The L0 v-step: `vstep.wgsl`.

use super::*;

impl VStepOps for GpuBackend {
    fn vstep_mask(&self, u: &GpuVector, threshold: f32, mask: &mut GpuMask) -> usize {
        let mut b = u.refs().to_vec();
        b.push(&mask.buf);
        let s = self.run_reduce(
            "vstep_mask",
            Params::grid(u.dims),
            &[("threshold", threshold)],
            &b,
        );
        s[0].round() as usize
    }

    fn add_dtv(&self, u: &GpuVector, mask: &GpuMask, beta_a: f32, b: &mut GpuVector) {
        let mut bufs = u.refs().to_vec();
        bufs.push(&mask.buf);
        bufs.extend(b.refs());
        self.run(
            "add_dtv",
            Params::grid(u.dims),
            &[("beta_a", beta_a)],
            &bufs,
        );
    }
}
