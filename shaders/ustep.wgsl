// The u-step (docs/method.md §4.3): A u = (g gᵀ + T) u + β L u, T = diag(β_T, β_T, β_T,
// β_T + β_time), its block-Jacobi inverse (Sherman–Morrison), the residual and a damped
// Jacobi sweep (the data right-hand side is rhs.wgsl).
// CPU twins: kernels::ustep::{apply, residual, precondition, jacobi_sweep}.
// beta_t = β_T, beta = β, omega = ω (Jacobi), beta_time = β_time (t's extra Tikhonov).

// The kernel scalars, by name (common.wgsl's Params slots a–d).
fn beta_t() -> f32 { return P.a; }
fn beta() -> f32 { return P.b; }
fn omega() -> f32 { return P.c; }
fn beta_time() -> f32 { return P.d; }

@group(0) @binding(1) var<storage, read> g0: array<f32>;
@group(0) @binding(2) var<storage, read> g1: array<f32>;
@group(0) @binding(3) var<storage, read> g2: array<f32>;
@group(0) @binding(4) var<storage, read> g3: array<f32>;
// x: the vector the operator reads (neighbours too).
@group(0) @binding(5) var<storage, read> x0: array<f32>;
@group(0) @binding(6) var<storage, read> x1: array<f32>;
@group(0) @binding(7) var<storage, read> x2: array<f32>;
@group(0) @binding(8) var<storage, read> x3: array<f32>;
// b: a second input (right-hand side).
@group(0) @binding(9) var<storage, read> b0: array<f32>;
@group(0) @binding(10) var<storage, read> b1: array<f32>;
@group(0) @binding(11) var<storage, read> b2: array<f32>;
@group(0) @binding(12) var<storage, read> b3: array<f32>;
// o: the output.
@group(0) @binding(13) var<storage, read_write> o0: array<f32>;
@group(0) @binding(14) var<storage, read_write> o1: array<f32>;
@group(0) @binding(15) var<storage, read_write> o2: array<f32>;
@group(0) @binding(16) var<storage, read_write> o3: array<f32>;
@group(0) @binding(17) var<storage, read_write> partials: array<vec4<f32>>;

fn gat(i: u32) -> vec4<f32> { return vec4<f32>(g0[i], g1[i], g2[i], g3[i]); }
fn xat(i: u32) -> vec4<f32> { return vec4<f32>(x0[i], x1[i], x2[i], x3[i]); }
fn bat(i: u32) -> vec4<f32> { return vec4<f32>(b0[i], b1[i], b2[i], b3[i]); }
fn store(i: u32, v: vec4<f32>) { o0[i] = v.x; o1[i] = v.y; o2[i] = v.z; o3[i] = v.w; }

// (Σ_n x_n, deg) over the grid neighbours, in the CPU twin's order (axis, then −, +).
struct Nb { sum: vec4<f32>, deg: f32, }

fn neighbours(i: u32) -> Nb {
    let c = coords(i);
    let d = dims();
    let s = strides();
    var sum = vec4<f32>(0.0);
    var deg = 0.0;
    for (var a = 0u; a < 4u; a++) {
        if (c[a] > 0u) { sum += xat(i - s[a]); deg += 1.0; }
        if (c[a] + 1u < d[a]) { sum += xat(i + s[a]); deg += 1.0; }
    }
    return Nb(sum, deg);
}

fn degree(i: u32) -> f32 {
    let c = coords(i);
    let d = dims();
    var k = 0.0;
    for (var a = 0u; a < 4u; a++) {
        k += select(0.0, 1.0, c[a] > 0u) + select(0.0, 1.0, c[a] + 1u < d[a]);
    }
    return k;
}

// (g gᵀ + diag(a, a, a, a_t))⁻¹ y, ρ = a / a_t weighing t's lane (the CPU twin's
// ustep::block_inverse).
fn block_inverse(g: vec4<f32>, a: f32, a_t: f32, y: vec4<f32>) -> vec4<f32> {
    let gr = g * vec4<f32>(1.0, 1.0, 1.0, a / a_t);
    return (y - g * (dot(gr, y) / (a + dot(gr, g)))) / vec4<f32>(a, a, a, a_t);
}

// The Tikhonov weights of the four components.
fn tikhonov() -> vec4<f32> {
    return vec4<f32>(beta_t(), beta_t(), beta_t(), beta_t() + beta_time());
}

fn apply_at(i: u32) -> vec4<f32> {
    let nb = neighbours(i);
    let gi = gat(i);
    let xi = xat(i);
    return gi * dot(gi, xi) + tikhonov() * xi + beta() * (nb.deg * xi - nb.sum);
}

// o = A x; partials: x·o
@compute @workgroup_size(256)
fn apply(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    var v = 0.0;
    if (i < P.n) {
        let ax = apply_at(i);
        store(i, ax);
        v = dot(xat(i), ax);
    }
    let s = reduce_group(lid, vec4<f32>(v, 0.0, 0.0, 0.0));
    if (lid == 0u) { partials[group_id(wid, nwg)] = s; }
}

// o = b − A x; partials: o·o
@compute @workgroup_size(256)
fn residual(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    var v = 0.0;
    if (i < P.n) {
        let r = bat(i) - apply_at(i);
        store(i, r);
        v = dot(r, r);
    }
    let s = reduce_group(lid, vec4<f32>(v, 0.0, 0.0, 0.0));
    if (lid == 0u) { partials[group_id(wid, nwg)] = s; }
}

// o = M⁻¹ b (b = the residual r); partials: (r·o, r·r)
@compute @workgroup_size(256)
fn precondition(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    var v = vec4<f32>(0.0);
    if (i < P.n) {
        let a = beta_t() + beta() * degree(i);
        let r = bat(i);
        let z = block_inverse(gat(i), a, a + beta_time(), r);
        store(i, z);
        v = vec4<f32>(dot(r, z), dot(r, r), 0.0, 0.0);
    }
    let s = reduce_group(lid, v);
    if (lid == 0u) { partials[group_id(wid, nwg)] = s; }
}

// o = (1 − ω) x + ω M⁻¹ (b + β Σ_n x_n)
@compute @workgroup_size(256)
fn jacobi_sweep(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    let nb = neighbours(i);
    let a = beta_t() + beta() * nb.deg;
    let xn = block_inverse(gat(i), a, a + beta_time(), bat(i) + beta() * nb.sum);
    store(i, (1.0 - omega()) * xat(i) + omega() * xn);
}
