// Dot product of two vector fields: per-workgroup partial sums (reduce.wgsl finishes).
// CPU twin: kernels::dot::dot.

@group(0) @binding(1) var<storage, read> ax: array<f32>;
@group(0) @binding(2) var<storage, read> ay: array<f32>;
@group(0) @binding(3) var<storage, read> az: array<f32>;
@group(0) @binding(4) var<storage, read> at: array<f32>;
@group(0) @binding(5) var<storage, read> bx: array<f32>;
@group(0) @binding(6) var<storage, read> by: array<f32>;
@group(0) @binding(7) var<storage, read> bz: array<f32>;
@group(0) @binding(8) var<storage, read> bt: array<f32>;
@group(0) @binding(9) var<storage, read_write> partials: array<vec4<f32>>;

@compute @workgroup_size(256)
fn dot_partials(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    var v = 0.0;
    if (i < P.n) {
        v = ax[i] * bx[i] + ay[i] * by[i] + az[i] * bz[i] + at[i] * bt[i];
    }
    let s = reduce_group(lid, vec4<f32>(v, 0.0, 0.0, 0.0));
    if (lid == 0u) { partials[group_id(wid, nwg)] = s; }
}
