//! The u-step and CG: `ustep.wgsl`, `rhs.wgsl`, `vecops.wgsl`, `dot.wgsl`, `cg.wgsl`.

use super::*;

impl LinearOps for GpuBackend {
    fn data_rhs(&self, g: &GpuVector, psi_s: &GpuScalar, psi_t: &GpuScalar, b: &mut GpuVector) {
        let mut bufs = g.refs().to_vec();
        bufs.push(&psi_s.buf);
        bufs.push(&psi_t.buf);
        bufs.extend(b.refs());
        self.run("data_rhs", Params::grid(g.dims), &[], &bufs);
    }

    fn apply(&self, g: &GpuVector, p: OpParams, x: &GpuVector, out: &mut GpuVector) -> f64 {
        let pr = Params::grid(g.dims);
        self.run_reduce("apply", pr, &op_scalars(p), &vec_bufs(&[g, x, out]))[0]
    }

    fn residual(
        &self,
        g: &GpuVector,
        p: OpParams,
        b: &GpuVector,
        x: &GpuVector,
        r: &mut GpuVector,
    ) -> f64 {
        let pr = Params::grid(g.dims);
        self.run_reduce("residual", pr, &op_scalars(p), &vec_bufs(&[g, x, b, r]))[0]
    }

    fn precondition(
        &self,
        g: &GpuVector,
        p: OpParams,
        r: &GpuVector,
        z: &mut GpuVector,
    ) -> [f64; 2] {
        let pr = Params::grid(g.dims);
        let s = self.run_reduce("precondition", pr, &op_scalars(p), &vec_bufs(&[g, r, z]));
        [s[0], s[1]]
    }

    fn cg_update(
        &self,
        g: &GpuVector,
        p: OpParams,
        alpha: f32,
        d: &GpuVector,
        q: &GpuVector,
        x: &mut GpuVector,
        r: &mut GpuVector,
        z: &mut GpuVector,
    ) -> [f64; 2] {
        let grid = Params::grid(g.dims);
        self.run("axpy", grid, &[("alpha", alpha)], &vec_bufs(&[d, x]));
        self.run("axpy", grid, &[("alpha", -alpha)], &vec_bufs(&[q, r]));
        self.precondition(g, p, r, z)
    }

    /// The whole batch is one submission and one 32-byte read-back: α, β and the stop
    /// test live on the device (`cg.wgsl`), so no iteration waits for the host.
    fn cg_iterations(
        &self,
        g: &GpuVector,
        p: OpParams,
        s: CgState,
        target: f64,
        n: usize,
        x: &mut GpuVector,
        w: &mut LinearWork<Self::Vector>,
    ) -> CgBatch {
        // The largest f32 not above the target: the device's r·r is an f32, so it meets
        // this exactly when the host's test `r·r ≤ target` holds, and both stop together.
        let mut t32 = target as f32;
        if t32 as f64 > target && t32 > 0.0 {
            t32 = f32::from_bits(t32.to_bits() - 1);
        }
        let init: [f32; 8] = [s.rz as f32, s.rr as f32, 0.0, 0.0, 0.0, 0.0, t32, 0.0];
        self.ctx
            .queue
            .write_buffer(&self.cg_state, 0, bytemuck::cast_slice(&init));
        let grid = Params::grid(g.dims);
        let op = op_scalars(p);
        let cells = g.dims.len();
        let st = &self.cg_state;
        let mut enc = self.encoder();
        for _ in 0..n {
            self.encode_reduce(
                &mut enc,
                "apply",
                grid,
                &op,
                &vec_bufs(&[g, &w.d, &w.q]),
                &self.dq_sum,
            );
            self.encode(&mut enc, "cg_alpha", grid, &[], &[&self.dq_sum, st], 1);
            self.encode(
                &mut enc,
                "cg_step_x",
                grid,
                &[],
                &with_state(&[&w.d, x], st),
                cells,
            );
            self.encode(
                &mut enc,
                "cg_step_r",
                grid,
                &[],
                &with_state(&[&w.q, &w.r], st),
                cells,
            );
            self.encode_reduce(
                &mut enc,
                "precondition",
                grid,
                &op,
                &vec_bufs(&[g, &w.r, &w.z]),
                &self.rz_sum,
            );
            self.encode(&mut enc, "cg_beta", grid, &[], &[&self.rz_sum, st], 1);
            self.encode(
                &mut enc,
                "cg_direction",
                grid,
                &[],
                &with_state(&[&w.z, &w.d], st),
                cells,
            );
        }
        enc.copy_buffer_to_buffer(st, 0, &self.readback, 0, 32);
        self.ctx.queue.submit([enc.finish()]);
        let bytes = self.read_buffer(&self.readback, 32);
        let v: &[f32] = bytemuck::cast_slice(&bytes);
        CgBatch {
            iterations: v[5] as usize,
            state: CgState {
                rz: v[0] as f64,
                rr: v[1] as f64,
            },
            breakdown: (v[4] == 2.0).then_some(v[7] as f64),
        }
    }

    fn xpay(&self, z: &GpuVector, beta: f32, d: &mut GpuVector) {
        self.run(
            "xpay",
            Params::grid(z.dims),
            &[("beta", beta)],
            &vec_bufs(&[z, d]),
        );
    }

    fn dot(&self, a: &GpuVector, b: &GpuVector) -> f64 {
        self.run_reduce(
            "dot_partials",
            Params::grid(a.dims),
            &[],
            &vec_bufs(&[a, b]),
        )[0]
    }

    fn mean_vector(&self, a: &GpuVector, b: &GpuVector, out: &mut GpuVector) {
        // out = b, then out = (a + out) / 2.
        self.copy_vector(b, out);
        self.run(
            "mean_vector",
            Params::grid(a.dims),
            &[],
            &vec_bufs(&[a, out]),
        );
    }

    fn jacobi_sweep(
        &self,
        g: &GpuVector,
        p: OpParams,
        omega: f32,
        b: &GpuVector,
        x: &GpuVector,
        out: &mut GpuVector,
    ) {
        let [beta_t, beta] = op_scalars(p);
        self.run(
            "jacobi_sweep",
            Params::grid(g.dims),
            &[beta_t, beta, ("omega", omega)],
            &vec_bufs(&[g, x, b, out]),
        );
    }

    fn all_finite(&self, v: &GpuVector) -> bool {
        // |v|² is finite exactly when every component is.
        self.dot(v, v).is_finite()
    }
}

/// The u-step operator's scalars, by the names its kernels give them.
fn op_scalars(p: OpParams) -> [(&'static str, f32); 2] {
    [("beta_t", p.beta_t), ("beta", p.beta)]
}
