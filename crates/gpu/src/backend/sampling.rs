//! The sampling kernels: `grad.wgsl`, `warp.wgsl`, `resample.wgsl`, `compose.wgsl`.

use super::*;

impl SamplingOps for GpuBackend {
    fn gradient(&self, psi: &GpuScalar, out: &mut GpuVector) {
        let mut b = vec![&psi.buf];
        b.extend(out.refs());
        self.run("gradient", Params::grid(psi.dims), &[], &b);
    }

    fn warp(&self, psi: &GpuScalar, u: &GpuVector, alpha: f32, out: &mut GpuScalar) {
        self.warp_frames(psi, u, alpha, Frames::whole(psi.dims.nt), out)
    }

    fn warp_frames(
        &self,
        psi: &GpuScalar,
        u: &GpuVector,
        alpha: f32,
        f: Frames,
        out: &mut GpuScalar,
    ) {
        let (ds, d) = (psi.dims, u.dims);
        assert!(
            out.dims == d && (ds.nx, ds.ny, ds.nz) == (d.nx, d.ny, d.nz) && f.fits(ds.nt, d.nt),
            "warp_frames: blocks {ds} and {d}, {f:?}"
        );
        let mut b = vec![&psi.buf];
        b.extend(u.refs());
        b.push(&out.buf);
        let p = Params::grid(d).second(ds).frames(f);
        self.run("warp", p, &[("alpha", alpha)], &b);
    }

    fn rewarp_frames(
        &self,
        psi: &GpuScalar,
        u: &GpuVector,
        moved: &GpuVector,
        alpha: f32,
        f: Frames,
        out: &mut GpuScalar,
    ) {
        let (ds, d) = (psi.dims, u.dims);
        assert!(
            out.dims == d
                && moved.dims == d
                && (ds.nx, ds.ny, ds.nz) == (d.nx, d.ny, d.nz)
                && f.fits(ds.nt, d.nt),
            "rewarp_frames: blocks {ds} and {d}, {f:?}"
        );
        let mut b = vec![&psi.buf];
        b.extend(u.refs());
        b.push(&out.buf);
        b.extend(moved.refs());
        let p = Params::grid(d).second(ds).frames(f);
        self.run("rewarp", p, &[("alpha", alpha)], &b);
    }

    fn restrict(&self, fine: &GpuScalar, scale: f32, coarse: &mut GpuScalar) {
        assert_eq!(fine.dims.halved(), coarse.dims, "restrict: dims");
        let p = Params::grid(coarse.dims).second(fine.dims);
        self.run(
            "restrict_level",
            p,
            &[("scale", scale)],
            &[&fine.buf, &coarse.buf],
        );
    }

    fn restrict_vector(&self, fine: &GpuVector, scale: f32, coarse: &mut GpuVector) {
        assert_eq!(fine.dims.halved(), coarse.dims, "restrict_vector: dims");
        let p = Params::grid(coarse.dims).second(fine.dims);
        // The scalar restriction once per component buffer (restrict_level).
        for c in 0..4 {
            self.run(
                "restrict_level",
                p,
                &[("scale", scale)],
                &[&fine.comps[c], &coarse.comps[c]],
            );
        }
    }

    fn prolong(&self, coarse: &GpuVector, fine: &mut GpuVector) {
        assert_eq!(fine.dims.halved(), coarse.dims, "prolong: dims");
        let p = Params::grid(fine.dims).second(coarse.dims);
        self.run("prolong_level", p, &[], &vec_bufs(&[coarse, fine]));
    }

    fn compose(&self, u1: &GpuVector, du: &GpuVector, out: &mut GpuVector) {
        self.run(
            "compose",
            Params::grid(u1.dims),
            &[],
            &vec_bufs(&[u1, du, out]),
        );
    }
}
