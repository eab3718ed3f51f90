// Element-wise vector-field operations of the drivers and of CG.
// CPU twins: kernels::vecops::{mean_vector, xpay}; axpy is the x/r part of
// kernels::ustep::cg_update.

// The kernel scalars, by name: beta for xpay, alpha for axpy (common.wgsl's Params slots a–d).
fn beta() -> f32 { return P.a; }
fn alpha() -> f32 { return P.a; }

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

// b = a + beta * b  (CG direction update d = z + beta d: a = z, b = d)
@compute @workgroup_size(256)
fn xpay(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    bx[i] = ax[i] + beta() * bx[i];
    by[i] = ay[i] + beta() * by[i];
    bz[i] = az[i] + beta() * bz[i];
    bt[i] = at[i] + beta() * bt[i];
}

// b = b + alpha * a  (x += alpha d, or r += (-alpha) q)
@compute @workgroup_size(256)
fn axpy(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    bx[i] = bx[i] + alpha() * ax[i];
    by[i] = by[i] + alpha() * ay[i];
    bz[i] = bz[i] + alpha() * az[i];
    bt[i] = bt[i] + alpha() * at[i];
}

// b = b + alpha * a as a backend operation of its own (the drivers' linear combinations of
// flows; CPU twin kernels::vecops::axpy).
@compute @workgroup_size(256)
fn axpy_vector(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    bx[i] = bx[i] + alpha() * ax[i];
    by[i] = by[i] + alpha() * ay[i];
    bz[i] = bz[i] + alpha() * az[i];
    bt[i] = bt[i] + alpha() * at[i];
}
