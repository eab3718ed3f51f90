// Interpolation blend (docs/method.md §7): out = (1 - alpha)·fa + alpha·fb. CPU twin: kernels::blend::blend.

// The kernel scalars, by name (common.wgsl's Params slots a–d).
fn alpha() -> f32 { return P.a; }

@group(0) @binding(1) var<storage, read> fa: array<f32>;
@group(0) @binding(2) var<storage, read> fb: array<f32>;
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(256)
fn blend(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    dst[i] = (1.0 - alpha()) * fa[i] + alpha() * fb[i];
}
