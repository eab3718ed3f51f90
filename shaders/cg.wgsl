// PCG with its scalars on the device, so that a batch of iterations needs one read-back
// (docs/method.md §4.3): α and β; the vector steps that read them are half_cg.wgsl's (PCG's vectors
// are 16-bit). CPU twin: solve::pcg::cg_iterations_on_host (the host loop over
// apply_half, cg_update_half and xpay_half), which stops after the same iteration.
//
// st[0] = (r·z, r·r, α, β); st[1] = (stop, iterations, target r·r, d·Ad at breakdown).
// stop: 0 running, 1 converged, 2 breakdown. Once stopped, every kernel is a no-op, so
// the iterations left in a batch change nothing.

@group(0) @binding(1) var<storage, read> dq_sum: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> rz_sum: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> st: array<vec4<f32>>;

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
