// The data right-hand side b = g (ψs − ψt). CPU twin: kernels::rhs::data_rhs.

@group(0) @binding(1) var<storage, read> g0: array<f32>;
@group(0) @binding(2) var<storage, read> g1: array<f32>;
@group(0) @binding(3) var<storage, read> g2: array<f32>;
@group(0) @binding(4) var<storage, read> g3: array<f32>;
@group(0) @binding(5) var<storage, read> ps: array<f32>;
@group(0) @binding(6) var<storage, read> pt: array<f32>;
@group(0) @binding(7) var<storage, read_write> o0: array<f32>;
@group(0) @binding(8) var<storage, read_write> o1: array<f32>;
@group(0) @binding(9) var<storage, read_write> o2: array<f32>;
@group(0) @binding(10) var<storage, read_write> o3: array<f32>;

@compute @workgroup_size(256)
fn data_rhs(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    let r = ps[i] - pt[i];
    o0[i] = g0[i] * r;
    o1[i] = g1[i] * r;
    o2[i] = g2[i] * r;
    o3[i] = g3[i] * r;
}
