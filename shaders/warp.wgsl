// Semi-Lagrangian warp W(psi, u, alpha)(p) = psi(p - alpha u(p)), quadrilinear, clamped
// (docs/method.md §2), between blocks of one animation: u and dst hold frames P.t_out.. (the grid
// P.n*), psi frames P.t_src.. (P.mt of them), of P.t_all in all; the whole animation is
// t_src = t_out = 0, mt = t_all = nt. CPU twins: kernels::warp::warp_frames (and warp, its
// whole-animation case). rewarp writes only the cells whose flow moved (m* non-zero), the
// others kept: CPU twin kernels::warp::rewarp_frames.

// The kernel scalars, by name (common.wgsl's Params slots a–d).
fn alpha() -> f32 { return P.a; }

@group(0) @binding(1) var<storage, read> psi: array<f32>;
@group(0) @binding(2) var<storage, read> ux: array<f32>;
@group(0) @binding(3) var<storage, read> uy: array<f32>;
@group(0) @binding(4) var<storage, read> uz: array<f32>;
@group(0) @binding(5) var<storage, read> ut: array<f32>;
@group(0) @binding(6) var<storage, read_write> dst: array<f32>;
@group(0) @binding(7) var<storage, read> mx: array<f32>;
@group(0) @binding(8) var<storage, read> my: array<f32>;
@group(0) @binding(9) var<storage, read> mz: array<f32>;
@group(0) @binding(10) var<storage, read> mt: array<f32>;

// psi(p - alpha u(p)) at cell i of the output block.
fn warped_at(i: u32) -> f32 {
    let q = coords(i);
    let c = vec4<f32>(vec3<f32>(q.xyz), f32(q.w + P.t_out));
    let pos = c - alpha() * vec4<f32>(ux[i], uy[i], uz[i], ut[i]);
    let s = stencil_in_frames(pos, vec4<u32>(P.nx, P.ny, P.nz, P.mt), P.t_src, P.t_all);
    var acc = 0.0;
    for (var k = 0u; k < 8u; k++) {
        acc += s.w[k] * ((1.0 - s.fx) * psi[s.row[k] + s.x0] + s.fx * psi[s.row[k] + s.x1]);
    }
    return acc;
}

@compute @workgroup_size(256)
fn warp(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    dst[i] = warped_at(i);
}

@compute @workgroup_size(256)
fn rewarp(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    if (all(vec4<f32>(mx[i], my[i], mz[i], mt[i]) == vec4<f32>(0.0))) { return; }
    dst[i] = warped_at(i);
}
