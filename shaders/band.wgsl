// Narrow-band clamp (docs/method.md §1). CPU twin: kernels::band::clamp_band.
// out = clamp(psi, -band, band)

// The kernel scalars, by name (common.wgsl's Params slots a–d).
fn band() -> f32 { return P.a; }

@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(256)
fn clamp_band(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    dst[i] = clamp(src[i], -band(), band());
}
