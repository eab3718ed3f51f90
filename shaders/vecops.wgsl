// Element-wise vector-field operations of the drivers and of CG.
// CPU twins: CpuBackend::mean_vector, kernels::ustep::{xpay, cg_update (its x/r part)}.

@group(0) @binding(1) var<storage, read> ax: array<f32>;
@group(0) @binding(2) var<storage, read> ay: array<f32>;
@group(0) @binding(3) var<storage, read> az: array<f32>;
@group(0) @binding(4) var<storage, read> at: array<f32>;
@group(0) @binding(5) var<storage, read_write> bx: array<f32>;
@group(0) @binding(6) var<storage, read_write> by: array<f32>;
@group(0) @binding(7) var<storage, read_write> bz: array<f32>;
@group(0) @binding(8) var<storage, read_write> bt: array<f32>;

// b = (a + b) / 2
@compute @workgroup_size(256)
fn mean_vector(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    bx[i] = 0.5 * (ax[i] + bx[i]);
    by[i] = 0.5 * (ay[i] + by[i]);
    bz[i] = 0.5 * (az[i] + bz[i]);
    bt[i] = 0.5 * (at[i] + bt[i]);
}

// b = a + P.a * b  (CG direction update d = z + beta d: a = z, b = d)
@compute @workgroup_size(256)
fn xpay(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    bx[i] = ax[i] + P.a * bx[i];
    by[i] = ay[i] + P.a * by[i];
    bz[i] = az[i] + P.a * bz[i];
    bt[i] = at[i] + P.a * bt[i];
}

// b = b + P.a * a  (x += alpha d, or r += (-alpha) q)
@compute @workgroup_size(256)
fn axpy(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    bx[i] = bx[i] + P.a * ax[i];
    by[i] = by[i] + P.a * ay[i];
    bz[i] = bz[i] + P.a * az[i];
    bt[i] = bt[i] + P.a * at[i];
}
