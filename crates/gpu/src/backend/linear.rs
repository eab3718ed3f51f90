//! The u-step and CG: `ustep.wgsl`, `rhs.wgsl`, `vecops.wgsl`, `dot.wgsl`, `cg.wgsl`,
//! `half_cg.wgsl` (PCG's kernels on 16-bit vectors).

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
        w: &mut PcgWork<GpuHalfVector>,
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
        let nw = words(g.dims);
        let st = &self.cg_state;
        let apply = comp_bufs(&[g.refs(), w.d.refs(), w.q.refs()]);
        let step_x = with_state(&[w.d.refs(), x.refs()], st);
        let step_r = with_state(&[w.q.refs(), w.r.refs()], st);
        let precondition = comp_bufs(&[g.refs(), w.r.refs(), w.z.refs()]);
        let direction = with_state(&[w.z.refs(), w.d.refs()], st);
        // x is f32 and unscaled: x += α·scale·d (scale a power of two, so exact).
        let scale = [("scale", w.scale)];
        let mut enc = self.encoder();
        for _ in 0..n {
            self.encode_reduce(&mut enc, "apply_half", grid, &op, &apply, &self.dq_sum, nw);
            self.encode(&mut enc, "cg_alpha", grid, &[], &[&self.dq_sum, st], 1);
            self.encode(&mut enc, "cg_step_x_half", grid, &scale, &step_x, nw);
            self.encode(&mut enc, "cg_step_r_half", grid, &[], &step_r, nw);
            self.encode_reduce(
                &mut enc,
                "precondition_half",
                grid,
                &op,
                &precondition,
                &self.rz_sum,
                nw,
            );
            self.encode(&mut enc, "cg_beta", grid, &[], &[&self.rz_sum, st], 1);
            self.encode(&mut enc, "cg_direction_half", grid, &[], &direction, nw);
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

    fn to_half(&self, src: &GpuVector, inv_scale: f32, dst: &mut GpuHalfVector) -> f64 {
        let bufs = comp_bufs(&[src.refs(), dst.refs()]);
        self.run_reduce_words("to_half", dst.dims, &[("inv_scale", inv_scale)], &bufs)[0]
    }

    fn from_half(&self, src: &GpuHalfVector, scale: f32, dst: &mut GpuVector) {
        let bufs = comp_bufs(&[src.refs(), dst.refs()]);
        self.run_words("from_half", src.dims, &[("scale", scale)], &bufs);
    }

    fn apply_half(
        &self,
        g: &GpuVector,
        p: OpParams,
        d: &GpuHalfVector,
        q: &mut GpuHalfVector,
    ) -> f64 {
        let bufs = comp_bufs(&[g.refs(), d.refs(), q.refs()]);
        self.run_reduce_words("apply_half", g.dims, &op_scalars(p), &bufs)[0]
    }

    fn residual_half(
        &self,
        g: &GpuVector,
        p: OpParams,
        b: &GpuVector,
        x: &GpuVector,
        inv_scale: f32,
        r: &mut GpuHalfVector,
    ) -> f64 {
        let [beta_t, beta, beta_time] = op_scalars(p);
        let scalars = [beta_t, beta, ("inv_scale", inv_scale), beta_time];
        let bufs = comp_bufs(&[g.refs(), x.refs(), b.refs(), r.refs()]);
        self.run_reduce_words("residual_half", g.dims, &scalars, &bufs)[0]
    }

    fn precondition_half(
        &self,
        g: &GpuVector,
        p: OpParams,
        r: &GpuHalfVector,
        z: &mut GpuHalfVector,
    ) -> [f64; 2] {
        let bufs = comp_bufs(&[g.refs(), r.refs(), z.refs()]);
        let s = self.run_reduce_words("precondition_half", g.dims, &op_scalars(p), &bufs);
        [s[0], s[1]]
    }

    /// One submission: the x and r steps, then the preconditioner and its sums.
    fn cg_update_half(
        &self,
        g: &GpuVector,
        p: OpParams,
        alpha: f32,
        alpha_x: f32,
        d: &GpuHalfVector,
        q: &GpuHalfVector,
        x: &mut GpuVector,
        r: &mut GpuHalfVector,
        z: &mut GpuHalfVector,
    ) -> [f64; 2] {
        let grid = Params::grid(g.dims);
        let nw = words(g.dims);
        let mut enc = self.encoder();
        let step_x = comp_bufs(&[d.refs(), x.refs()]);
        self.encode(
            &mut enc,
            "update_x_half",
            grid,
            &[("alpha_x", alpha_x)],
            &step_x,
            nw,
        );
        let step_r = comp_bufs(&[q.refs(), r.refs()]);
        self.encode(
            &mut enc,
            "update_r_half",
            grid,
            &[("alpha", alpha)],
            &step_r,
            nw,
        );
        let bufs = comp_bufs(&[g.refs(), r.refs(), z.refs()]);
        let op = op_scalars(p);
        let dest = &self.result;
        self.encode_reduce(&mut enc, "precondition_half", grid, &op, &bufs, dest, nw);
        let s = self.finish_reduce(enc);
        [s[0], s[1]]
    }

    fn xpay_half(&self, z: &GpuHalfVector, beta: f32, d: &mut GpuHalfVector) {
        let bufs = comp_bufs(&[z.refs(), d.refs()]);
        self.run_words("xpay_half", z.dims, &[("beta_d", beta)], &bufs);
    }

    fn xpay(&self, z: &GpuVector, beta: f32, d: &mut GpuVector) {
        self.run(
            "xpay",
            Params::grid(z.dims),
            &[("beta", beta)],
            &vec_bufs(&[z, d]),
        );
    }

    fn axpy_vector(&self, alpha: f32, x: &GpuVector, y: &mut GpuVector) {
        self.run(
            "axpy_vector",
            Params::grid(x.dims),
            &[("alpha", alpha)],
            &vec_bufs(&[x, y]),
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
        let [beta_t, beta, beta_time] = op_scalars(p);
        self.run(
            "jacobi_sweep",
            Params::grid(g.dims),
            &[beta_t, beta, ("omega", omega), beta_time],
            &vec_bufs(&[g, x, b, out]),
        );
    }

    fn all_finite(&self, v: &GpuVector) -> bool {
        // |v|² is finite exactly when every component is.
        self.dot(v, v).is_finite()
    }
}

/// The u-step operator's scalars, by the names its kernels give them.
fn op_scalars(p: OpParams) -> [(&'static str, f32); 3] {
    [
        ("beta_t", p.beta_t),
        ("beta", p.beta),
        ("beta_time", p.beta_time),
    ]
}
