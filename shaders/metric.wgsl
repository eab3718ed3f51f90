// Error (docs/method.md §6): partial sums of h(a, b) per workgroup (reduce.wgsl finishes the sum).
// CPU twin: kernels::metric::error.

@group(0) @binding(1) var<storage, read> fa: array<f32>;
@group(0) @binding(2) var<storage, read> fb: array<f32>;
@group(0) @binding(3) var<storage, read_write> partials: array<vec4<f32>>;

fn h(s1: f32, s2: f32) -> f32 {
    if (sign(s1) == sign(s2)) { return 0.0; }
    return min(1.0, abs(s1 - s2));
}

@compute @workgroup_size(256)
fn error_partials(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    var v = 0.0;
    if (i < P.n) { v = h(fa[i], fb[i]); }
    let s = reduce_group(lid, vec4<f32>(v, 0.0, 0.0, 0.0));
    if (lid == 0u) { partials[group_id(wid, nwg)] = s; }
}
