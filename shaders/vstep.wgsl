// The L0 v-step (docs/method.md §4.2): the kept-cell mask of the hard threshold, and b += β_A Dᵀv
// with v = mask · D u. CPU twins: kernels::vstep::{vstep_mask, add_dtv}.
// threshold = β_S/β_A (vstep_mask), beta_a = β_A (add_dtv).

// The kernel scalars, by name: threshold for vstep_mask, beta_a for add_dtv (common.wgsl's Params slots a–d).
fn threshold() -> f32 { return P.a; }
fn beta_a() -> f32 { return P.a; }

@group(0) @binding(1) var<storage, read> u0: array<f32>;
@group(0) @binding(2) var<storage, read> u1: array<f32>;
@group(0) @binding(3) var<storage, read> u2: array<f32>;
@group(0) @binding(4) var<storage, read> u3: array<f32>;
@group(0) @binding(5) var<storage, read_write> mask_out: array<u32>;
@group(0) @binding(6) var<storage, read_write> partials: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read> mask_in: array<u32>;
@group(0) @binding(8) var<storage, read_write> b0: array<f32>;
@group(0) @binding(9) var<storage, read_write> b1: array<f32>;
@group(0) @binding(10) var<storage, read_write> b2: array<f32>;
@group(0) @binding(11) var<storage, read_write> b3: array<f32>;

fn uat(i: u32) -> vec4<f32> { return vec4<f32>(u0[i], u1[i], u2[i], u3[i]); }

// mask = Σ_{a,c} (D_a u_c)² > threshold; partials: number of kept cells
@compute @workgroup_size(256)
fn vstep_mask(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    var kept = 0.0;
    if (i < P.n) {
        let c = coords(i);
        let d = dims();
        let s = strides();
        let here = uat(i);
        var e = 0.0;
        for (var a = 0u; a < 4u; a++) {
            if (c[a] + 1u < d[a]) {
                let j = uat(i + s[a]) - here;
                e += dot(j, j);
            }
        }
        let m = select(0u, 1u, e > threshold());
        mask_out[i] = m;
        kept = f32(m);
    }
    let s = reduce_group(lid, vec4<f32>(kept, 0.0, 0.0, 0.0));
    if (lid == 0u) { partials[group_id(wid, nwg)] = s; }
}

// b += β_A Σ_a ([p_a > 0] v_a(p − e_a) − v_a(p)), v_a(q) = mask_q (u(q + e_a) − u(q))
@compute @workgroup_size(256)
fn add_dtv(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    let c = coords(i);
    let d = dims();
    let s = strides();
    let here = uat(i);
    var acc = vec4<f32>(0.0);
    for (var a = 0u; a < 4u; a++) {
        if (c[a] > 0u && mask_in[i - s[a]] != 0u) {
            acc += here - uat(i - s[a]);
        }
        if (c[a] + 1u < d[a] && mask_in[i] != 0u) {
            acc -= uat(i + s[a]) - here;
        }
    }
    let v = beta_a() * acc;
    b0[i] += v.x;
    b1[i] += v.y;
    b2[i] += v.z;
    b3[i] += v.w;
}
