//! Level sets: `band.wgsl`, `metric.wgsl`, `blend.wgsl`, `project.wgsl`, `splat.wgsl`.

use super::*;

impl LevelSetOps for GpuBackend {
    fn clamp_band(&self, psi: &GpuScalar, band: f32, out: &mut GpuScalar) {
        self.run(
            "clamp_band",
            Params::grid(psi.dims),
            &[("band", band)],
            &[&psi.buf, &out.buf],
        );
    }

    fn error(&self, a: &GpuScalar, b: &GpuScalar) -> f64 {
        let s = self.run_reduce(
            "error_partials",
            Params::grid(a.dims),
            &[],
            &[&a.buf, &b.buf],
        );
        100.0 * s[0] / a.dims.len() as f64
    }

    fn blend(&self, a: &GpuScalar, b: &GpuScalar, alpha: f32, out: &mut GpuScalar) {
        self.run(
            "blend",
            Params::grid(a.dims),
            &[("alpha", alpha)],
            &[&a.buf, &b.buf, &out.buf],
        );
    }

    fn project_step(
        &self,
        warped: &GpuScalar,
        target: &GpuScalar,
        band: f32,
        max_step: f32,
        out: &mut GpuVector,
    ) {
        let mut b = vec![&warped.buf, &target.buf];
        b.extend(out.refs());
        self.run(
            "project_step",
            Params::grid(warped.dims),
            &[("band", band), ("max_step", max_step)],
            &b,
        );
    }

    fn splat(&self, dims: Dims, ceiling: f32) -> Result<GpuSplat> {
        Self::check_cells(dims)?;
        let bytes = 4 * dims.len() as u64;
        let b = |label| self.alloc(label, bytes, None);
        let s = GpuSplat {
            key: b("splat key")?,
            acc: [
                b("splat sum x")?,
                b("splat sum y")?,
                b("splat sum z")?,
                b("splat sum t")?,
            ],
            weight: b("splat weight")?,
            dims,
            ceiling,
            extra: Vec::new(),
            scratch: None,
        };
        // New buffers are zeroed; the key starts at "no source", not 0.
        self.run("splat_clear", Params::grid(dims), &[], &s.all());
        Ok(s)
    }

    fn splat_key(&self, s: &mut GpuSplat, psi: &GpuScalar, u: &GpuVector, shift: f32, f: Frames) {
        let mut b = vec![&psi.buf];
        b.extend(u.refs());
        b.push(&s.key);
        let p = Self::splat_params(s, psi, u, f);
        let scalars = [("shift", shift), ("ceiling", s.ceiling)];
        self.run("splat_key", p, &scalars, &b);
    }

    fn splat_accumulate(
        &self,
        s: &mut GpuSplat,
        psi: &GpuScalar,
        u: &GpuVector,
        shift: f32,
        gain: f32,
        accept: f32,
        f: Frames,
    ) {
        let mut b = vec![&psi.buf];
        b.extend(u.refs());
        b.extend(s.all());
        let p = Self::splat_params(s, psi, u, f);
        let scalars = [
            ("shift", shift),
            ("gain", gain),
            ("accept", accept),
            ("ceiling", s.ceiling),
        ];
        self.run("splat_accumulate", p, &scalars, &b);
    }

    fn splat_key_list(
        &self,
        s: &mut GpuSplat,
        psi: &GpuScalar,
        at: &GpuVector,
        u: &GpuVector,
        shift: f32,
        f: Frames,
    ) {
        let mut b = vec![&psi.buf];
        b.extend(u.refs());
        b.push(&s.key);
        b.extend(at.refs());
        let (p, n) = Self::splat_list_params(s, psi, at, u, f);
        let scalars = [("shift", shift), ("ceiling", s.ceiling)];
        self.run_cells("splat_key_list", p, &scalars, &b, n);
    }

    fn splat_accumulate_list(
        &self,
        s: &mut GpuSplat,
        psi: &GpuScalar,
        at: &GpuVector,
        u: &GpuVector,
        shift: f32,
        gain: f32,
        accept: f32,
        f: Frames,
    ) {
        let mut b = vec![&psi.buf];
        b.extend(u.refs());
        b.extend(s.all());
        b.extend(at.refs());
        let (p, n) = Self::splat_list_params(s, psi, at, u, f);
        let scalars = [
            ("shift", shift),
            ("gain", gain),
            ("accept", accept),
            ("ceiling", s.ceiling),
        ];
        self.run_cells("splat_accumulate_list", p, &scalars, &b, n);
    }

    fn splat_fields(&self, dims: Dims, ceiling: f32, fields: usize) -> Result<GpuSplat> {
        let mut s = self.splat(dims, ceiling)?;
        let bytes = 4 * dims.len() as u64;
        let b = |label| self.alloc(label, bytes, None);
        for _ in 0..fields {
            // New buffers are zeroed: the sums start at 0.
            s.extra.push([
                b("splat field sum x")?,
                b("splat field sum y")?,
                b("splat field sum z")?,
                b("splat field sum t")?,
            ]);
        }
        if fields > 1 {
            s.scratch = Some(b("splat field weight scratch")?);
        }
        Ok(s)
    }

    fn splat_carry(
        &self,
        s: &mut GpuSplat,
        psi: &GpuScalar,
        land: &GpuVector,
        carried: &[Option<&GpuVector>],
        accept: f32,
    ) {
        assert_eq!(carried.len(), s.extra.len(), "splat_carry: carried fields");
        let f = Frames::whole(psi.dims.nt);
        let p = Self::splat_params(s, psi, land, f);
        // A field without a carried one carries `land` itself: `land − 0`.
        let zero = carried.iter().any(Option::is_none).then(|| {
            self.vector(land.dims)
                .expect("a zero field for splat_carry")
        });
        let scalars = [
            ("shift", 1.0),
            ("gain", 1.0),
            ("accept", accept),
            ("ceiling", s.ceiling),
        ];
        // One pass a field (the shader binds one field's sums); the weights once, from the
        // first pass: the others add the same ones into a scratch buffer.
        for (k, c) in carried.iter().enumerate() {
            let c = c.or(zero.as_ref()).unwrap();
            let mut b = vec![&psi.buf];
            b.extend(land.refs());
            b.push(&s.key);
            b.extend(s.extra[k].iter());
            b.push(if k == 0 {
                &s.weight
            } else {
                s.scratch.as_ref().unwrap()
            });
            b.extend(c.refs());
            self.run("splat_carry", p, &scalars, &b);
        }
    }

    fn splat_resolve_field(&self, s: &GpuSplat, k: usize, out: &mut GpuVector) {
        let mut b: Vec<&wgpu::Buffer> = s.extra[k].iter().collect();
        b.push(&s.weight);
        b.extend(out.refs());
        self.run("splat_resolve", Params::grid(s.dims), &[], &b);
    }

    fn splat_resolve(&self, s: &GpuSplat, out: &mut GpuVector) {
        let mut b: Vec<&wgpu::Buffer> = s.all()[1..].to_vec();
        b.extend(out.refs());
        self.run("splat_resolve", Params::grid(s.dims), &[], &b);
    }

    fn fill_holes(&self, src: &GpuVector, fallback: Option<&GpuVector>, out: &mut GpuVector) {
        // Binding order: out, src, fallback.
        let mut b = out.refs().to_vec();
        b.extend(src.refs());
        // Without a fallback the shader never reads it (last_pass = 0): bind the source
        // there.
        b.extend(fallback.unwrap_or(src).refs());
        let last = if fallback.is_some() { 1.0 } else { 0.0 };
        self.run(
            "fill_holes",
            Params::grid(src.dims),
            &[("last_pass", last)],
            &b,
        );
    }

    fn fill_holes_passes(
        &self,
        u: &mut GpuVector,
        passes: usize,
        fallback: &GpuVector,
    ) -> Result<()> {
        let mut tmp = self.vector(u.dims)?;
        for k in 0..passes {
            let last = k + 1 == passes;
            self.fill_holes(u, last.then_some(fallback), &mut tmp);
            std::mem::swap(u, &mut tmp);
        }
        Ok(())
    }
}
