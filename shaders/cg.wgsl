// PCG with its scalars on the device, so that a batch of iterations needs one read-back
// (SPEC §4.3). CPU twin: solve::pcg::cg_iterations_on_host (the host loop over apply,
// cg_update and xpay), which stops after the same iteration.
//
// st[0] = (r·z, r·r, α, β); st[1] = (stop, iterations, target r·r, d·Ad at breakdown).
// stop: 0 running, 1 converged, 2 breakdown. Once stopped, every kernel is a no-op, so
// the iterations left in a batch change nothing.

@group(0) @binding(1) var<storage, read> dq_sum: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> rz_sum: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> a0: array<f32>;
@group(0) @binding(4) var<storage, read> a1: array<f32>;
@group(0) @binding(5) var<storage, read> a2: array<f32>;
@group(0) @binding(6) var<storage, read> a3: array<f32>;
@group(0) @binding(7) var<storage, read_write> b0: array<f32>;
@group(0) @binding(8) var<storage, read_write> b1: array<f32>;
@group(0) @binding(9) var<storage, read_write> b2: array<f32>;
@group(0) @binding(10) var<storage, read_write> b3: array<f32>;
@group(0) @binding(11) var<storage, read_write> st: array<vec4<f32>>;

// α = r·z / d·Ad, after q = A d and its reduction into dq_sum.
@compute @workgroup_size(1)
fn cg_alpha() {
    // (P.n: an empty grid has nothing to solve; reading P also keeps the uniform bound.)
    if (st[1].x != 0.0 || P.n == 0u) { return; }
    let dq = dq_sum[0].x;
    if (!(dq > 0.0)) {
        // A is SPD: d·Ad ≤ 0 means d vanished or the numbers broke down.
        st[1].x = 2.0;
        st[1].w = dq;
        return;
    }
    st[0].z = st[0].x / dq;
}

// β = r·z_new / r·z, after the update and the preconditioner's reduction into rz_sum.
@compute @workgroup_size(1)
fn cg_beta() {
    if (st[1].x != 0.0 || P.n == 0u) { return; }
    let rz_new = rz_sum[0].x;
    let rr_new = rz_sum[0].y;
    st[0].w = rz_new / st[0].x;
    st[0].x = rz_new;
    st[0].y = rr_new;
    st[1].y = st[1].y + 1.0;
    if (rr_new <= st[1].z) { st[1].x = 1.0; }
}

// x += α d  (a = d, b = x). Two entry points rather than one with the sign in P: a batch
// encodes both in one submission, and a kernel's uniform block holds one value per
// submission.
@compute @workgroup_size(256)
fn cg_step_x(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n || st[1].x != 0.0) { return; }
    let alpha = st[0].z;
    b0[i] = b0[i] + alpha * a0[i];
    b1[i] = b1[i] + alpha * a1[i];
    b2[i] = b2[i] + alpha * a2[i];
    b3[i] = b3[i] + alpha * a3[i];
}

// r −= α q  (a = q, b = r)
@compute @workgroup_size(256)
fn cg_step_r(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n || st[1].x != 0.0) { return; }
    let alpha = -st[0].z;
    b0[i] = b0[i] + alpha * a0[i];
    b1[i] = b1[i] + alpha * a1[i];
    b2[i] = b2[i] + alpha * a2[i];
    b3[i] = b3[i] + alpha * a3[i];
}

// d = z + β d  (a = z, b = d)
@compute @workgroup_size(256)
fn cg_direction(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n || st[1].x != 0.0) { return; }
    let beta = st[0].w;
    b0[i] = a0[i] + beta * b0[i];
    b1[i] = a1[i] + beta * b1[i];
    b2[i] = a2[i] + beta * b2[i];
    b3[i] = a3[i] + beta * b3[i];
}
