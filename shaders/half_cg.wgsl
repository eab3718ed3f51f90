// PCG's kernels on 16-bit vectors (docs/method.md §4.3): r, z, d, q are IEEE binary16, two cells a
// u32 word (cell 2w in the low half, 2w + 1 in the high half: pack2x16float's order), x,
// b and g are f32, and every operation is f32. PCG is memory bound, and 16-bit storage
// moves 144 bytes a cell an iteration instead of 224.
// One invocation per word. A word's two cells may lie in different rows (or planes), so
// each has its own coordinates; neighbours are read by unpacking the word that holds
// them. The cell past the end of an odd grid is always stored as 0, so it adds nothing to
// a sum and a NaN scalar cannot leak into it. Sums are of the stored (rounded) values, as
// in the CPU twins.
// CPU twins: kernels::half_cg::{to_half, from_half, apply, residual, precondition,
// cg_update, xpay}; the device-side CG steps' twin is solve::pcg::cg_iterations_on_host,
// with α and β from cg.wgsl's cg_alpha and cg_beta (st is its state buffer).
// beta_t = β_T, beta = β, beta_time = β_time (t's extra Tikhonov), inv_scale and scale: what the stored values are divided and
// multiplied by, alpha / alpha_x: the update's steps of r and x, beta_d: β of d = z + β d.

// The kernel scalars, by name (common.wgsl's Params slots a–d).
fn beta_t() -> f32 { return P.a; }
fn beta() -> f32 { return P.b; }
fn inv_scale() -> f32 { return P.c; }
fn beta_time() -> f32 { return P.d; }
fn scale() -> f32 { return P.a; }
fn alpha() -> f32 { return P.a; }
fn alpha_x() -> f32 { return P.a; }
fn beta_d() -> f32 { return P.a; }

@group(0) @binding(1) var<storage, read> g0: array<f32>;
@group(0) @binding(2) var<storage, read> g1: array<f32>;
@group(0) @binding(3) var<storage, read> g2: array<f32>;
@group(0) @binding(4) var<storage, read> g3: array<f32>;
// f: an f32 input (the residual's x, to_half's source).
@group(0) @binding(5) var<storage, read> f0: array<f32>;
@group(0) @binding(6) var<storage, read> f1: array<f32>;
@group(0) @binding(7) var<storage, read> f2: array<f32>;
@group(0) @binding(8) var<storage, read> f3: array<f32>;
// b: the right-hand side.
@group(0) @binding(9) var<storage, read> b0: array<f32>;
@group(0) @binding(10) var<storage, read> b1: array<f32>;
@group(0) @binding(11) var<storage, read> b2: array<f32>;
@group(0) @binding(12) var<storage, read> b3: array<f32>;
// h: a 16-bit input (neighbours too).
@group(0) @binding(13) var<storage, read> h0: array<u32>;
@group(0) @binding(14) var<storage, read> h1: array<u32>;
@group(0) @binding(15) var<storage, read> h2: array<u32>;
@group(0) @binding(16) var<storage, read> h3: array<u32>;
// o: a 16-bit output (also read by the in-place updates).
@group(0) @binding(17) var<storage, read_write> o0: array<u32>;
@group(0) @binding(18) var<storage, read_write> o1: array<u32>;
@group(0) @binding(19) var<storage, read_write> o2: array<u32>;
@group(0) @binding(20) var<storage, read_write> o3: array<u32>;
// y: an f32 output (x, from_half's destination).
@group(0) @binding(21) var<storage, read_write> y0: array<f32>;
@group(0) @binding(22) var<storage, read_write> y1: array<f32>;
@group(0) @binding(23) var<storage, read_write> y2: array<f32>;
@group(0) @binding(24) var<storage, read_write> y3: array<f32>;
@group(0) @binding(25) var<storage, read_write> partials: array<vec4<f32>>;
@group(0) @binding(26) var<storage, read_write> st: array<vec4<f32>>;

fn words() -> u32 { return (P.n + 1u) / 2u; }

// Whether word w's high cell lies past the grid's end.
fn high_is_pad(w: u32) -> bool { return 2u * w + 1u >= P.n; }

// A word's two values packed, its pad cell as 0.
fn put(w: u32, v: vec2<f32>) -> u32 {
    return pack2x16float(select(v, vec2<f32>(v.x, 0.0), high_is_pad(w)));
}

fn gat(i: u32) -> vec4<f32> { return vec4<f32>(g0[i], g1[i], g2[i], g3[i]); }
fn fat(i: u32) -> vec4<f32> { return vec4<f32>(f0[i], f1[i], f2[i], f3[i]); }
fn bat(i: u32) -> vec4<f32> { return vec4<f32>(b0[i], b1[i], b2[i], b3[i]); }

fn hat(i: u32) -> vec4<f32> {
    let w = i >> 1u;
    let k = i & 1u;
    return vec4<f32>(
        unpack2x16float(h0[w])[k],
        unpack2x16float(h1[w])[k],
        unpack2x16float(h2[w])[k],
        unpack2x16float(h3[w])[k],
    );
}

// The two cells of a word, as 4-vectors.
struct Pair { lo: vec4<f32>, hi: vec4<f32>, }

fn pair_of(u0: vec2<f32>, u1: vec2<f32>, u2: vec2<f32>, u3: vec2<f32>) -> Pair {
    return Pair(vec4<f32>(u0.x, u1.x, u2.x, u3.x), vec4<f32>(u0.y, u1.y, u2.y, u3.y));
}

fn h_pair(w: u32) -> Pair {
    return pair_of(
        unpack2x16float(h0[w]),
        unpack2x16float(h1[w]),
        unpack2x16float(h2[w]),
        unpack2x16float(h3[w]),
    );
}

// Stores a word's two cells into o; returns what was stored (what a later read gives).
fn store_pair(w: u32, v: Pair) -> Pair {
    let p0 = put(w, vec2<f32>(v.lo.x, v.hi.x));
    let p1 = put(w, vec2<f32>(v.lo.y, v.hi.y));
    let p2 = put(w, vec2<f32>(v.lo.z, v.hi.z));
    let p3 = put(w, vec2<f32>(v.lo.w, v.hi.w));
    o0[w] = p0;
    o1[w] = p1;
    o2[w] = p2;
    o3[w] = p3;
    return pair_of(unpack2x16float(p0), unpack2x16float(p1), unpack2x16float(p2), unpack2x16float(p3));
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

// A u = (g gᵀ + β_T I) u + β (deg u − Σ_n u_n), u the 16-bit input h, neighbours in the
// CPU twin's order (axis, then −, +).
fn apply_h(i: u32) -> vec4<f32> {
    let c = coords(i);
    let d = dims();
    let s = strides();
    var sum = vec4<f32>(0.0);
    var deg = 0.0;
    for (var a = 0u; a < 4u; a++) {
        if (c[a] > 0u) { sum += hat(i - s[a]); deg += 1.0; }
        if (c[a] + 1u < d[a]) { sum += hat(i + s[a]); deg += 1.0; }
    }
    let gi = gat(i);
    let xi = hat(i);
    return gi * dot(gi, xi) + tikhonov() * xi + beta() * (deg * xi - sum);
}

// A x, x the f32 input f.
fn apply_f(i: u32) -> vec4<f32> {
    let c = coords(i);
    let d = dims();
    let s = strides();
    var sum = vec4<f32>(0.0);
    var deg = 0.0;
    for (var a = 0u; a < 4u; a++) {
        if (c[a] > 0u) { sum += fat(i - s[a]); deg += 1.0; }
        if (c[a] + 1u < d[a]) { sum += fat(i + s[a]); deg += 1.0; }
    }
    let gi = gat(i);
    let xi = fat(i);
    return gi * dot(gi, xi) + tikhonov() * xi + beta() * (deg * xi - sum);
}

// M⁻¹ r at cell i (Sherman–Morrison on the 4×4 block g gᵀ + diag(a, a, a, a_t), ρ = a / a_t
// weighing t's lane: the CPU twin's ustep::block_inverse).
fn block_inverse_at(i: u32, r: vec4<f32>) -> vec4<f32> {
    let g = gat(i);
    let a = beta_t() + beta() * degree(i);
    let a_t = a + beta_time();
    let gr = g * vec4<f32>(1.0, 1.0, 1.0, a / a_t);
    return (r - g * (dot(gr, r) / (a + dot(gr, g)))) / vec4<f32>(a, a, a, a_t);
}

// The Tikhonov weights of the four components.
fn tikhonov() -> vec4<f32> {
    return vec4<f32>(beta_t(), beta_t(), beta_t(), beta_t() + beta_time());
}

// o = inv_scale · f; partials: o·o
@compute @workgroup_size(256)
fn to_half(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w = cell_id(wid, nwg, lid);
    var v = 0.0;
    if (w < words()) {
        let i = 2u * w;
        // The pad cell reads its neighbour's value, which put() then drops.
        let j = min(i + 1u, P.n - 1u);
        let s = store_pair(w, Pair(inv_scale() * fat(i), inv_scale() * fat(j)));
        v = dot(s.lo, s.lo) + dot(s.hi, s.hi);
    }
    let r = reduce_group(lid, vec4<f32>(v, 0.0, 0.0, 0.0));
    if (lid == 0u) { partials[group_id(wid, nwg)] = r; }
}

// y = scale · h
@compute @workgroup_size(256)
fn from_half(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w = cell_id(wid, nwg, lid);
    if (w >= words()) { return; }
    let i = 2u * w;
    let v = h_pair(w);
    let lo = scale() * v.lo;
    y0[i] = lo.x;
    y1[i] = lo.y;
    y2[i] = lo.z;
    y3[i] = lo.w;
    if (!high_is_pad(w)) {
        let hi = scale() * v.hi;
        y0[i + 1u] = hi.x;
        y1[i + 1u] = hi.y;
        y2[i + 1u] = hi.z;
        y3[i + 1u] = hi.w;
    }
}

// o = A h; partials: h·o
@compute @workgroup_size(256)
fn apply_half(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w = cell_id(wid, nwg, lid);
    var v = 0.0;
    if (w < words()) {
        let i = 2u * w;
        var hi = vec4<f32>(0.0);
        if (!high_is_pad(w)) { hi = apply_h(i + 1u); }
        let q = store_pair(w, Pair(apply_h(i), hi));
        let d = h_pair(w);
        v = dot(d.lo, q.lo) + dot(d.hi, q.hi);
    }
    let r = reduce_group(lid, vec4<f32>(v, 0.0, 0.0, 0.0));
    if (lid == 0u) { partials[group_id(wid, nwg)] = r; }
}

// o = inv_scale · (b − A f); partials: o·o
@compute @workgroup_size(256)
fn residual_half(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w = cell_id(wid, nwg, lid);
    var v = 0.0;
    if (w < words()) {
        let i = 2u * w;
        let lo = (bat(i) - apply_f(i)) * inv_scale();
        var hi = vec4<f32>(0.0);
        if (!high_is_pad(w)) { hi = (bat(i + 1u) - apply_f(i + 1u)) * inv_scale(); }
        let s = store_pair(w, Pair(lo, hi));
        v = dot(s.lo, s.lo) + dot(s.hi, s.hi);
    }
    let r = reduce_group(lid, vec4<f32>(v, 0.0, 0.0, 0.0));
    if (lid == 0u) { partials[group_id(wid, nwg)] = r; }
}

// o = M⁻¹ h (h = the residual r); partials: (r·o, r·r)
@compute @workgroup_size(256)
fn precondition_half(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w = cell_id(wid, nwg, lid);
    var v = vec4<f32>(0.0);
    if (w < words()) {
        let i = 2u * w;
        let r = h_pair(w);
        var hi = vec4<f32>(0.0);
        if (!high_is_pad(w)) { hi = block_inverse_at(i + 1u, r.hi); }
        let z = store_pair(w, Pair(block_inverse_at(i, r.lo), hi));
        v = vec4<f32>(dot(r.lo, z.lo) + dot(r.hi, z.hi), dot(r.lo, r.lo) + dot(r.hi, r.hi), 0.0, 0.0);
    }
    let s = reduce_group(lid, v);
    if (lid == 0u) { partials[group_id(wid, nwg)] = s; }
}

// y += a · h at the word's cells (x += α_x d).
fn add_to_y(w: u32, a: f32) {
    let i = 2u * w;
    let v = h_pair(w);
    y0[i] = y0[i] + a * v.lo.x;
    y1[i] = y1[i] + a * v.lo.y;
    y2[i] = y2[i] + a * v.lo.z;
    y3[i] = y3[i] + a * v.lo.w;
    if (!high_is_pad(w)) {
        let j = i + 1u;
        y0[j] = y0[j] + a * v.hi.x;
        y1[j] = y1[j] + a * v.hi.y;
        y2[j] = y2[j] + a * v.hi.z;
        y3[j] = y3[j] + a * v.hi.w;
    }
}

// o −= a · h (r −= α q).
fn sub_from_o(w: u32, a: f32) {
    o0[w] = put(w, unpack2x16float(o0[w]) - a * unpack2x16float(h0[w]));
    o1[w] = put(w, unpack2x16float(o1[w]) - a * unpack2x16float(h1[w]));
    o2[w] = put(w, unpack2x16float(o2[w]) - a * unpack2x16float(h2[w]));
    o3[w] = put(w, unpack2x16float(o3[w]) - a * unpack2x16float(h3[w]));
}

// o = h + b · o (d = z + β d).
fn xpay_o(w: u32, b: f32) {
    o0[w] = put(w, unpack2x16float(h0[w]) + b * unpack2x16float(o0[w]));
    o1[w] = put(w, unpack2x16float(h1[w]) + b * unpack2x16float(o1[w]));
    o2[w] = put(w, unpack2x16float(h2[w]) + b * unpack2x16float(o2[w]));
    o3[w] = put(w, unpack2x16float(h3[w]) + b * unpack2x16float(o3[w]));
}

// The update's x step: y += alpha_x · h  (h = d, y = x). Separate from the r step, as
// in cg.wgsl: a kernel's uniform block holds one value per submission.
@compute @workgroup_size(256)
fn update_x_half(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w = cell_id(wid, nwg, lid);
    if (w >= words()) { return; }
    add_to_y(w, alpha_x());
}

// The update's r step: o −= alpha · h  (h = q, o = r).
@compute @workgroup_size(256)
fn update_r_half(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w = cell_id(wid, nwg, lid);
    if (w >= words()) { return; }
    sub_from_o(w, alpha());
}

// o = h + beta_d · o  (h = z, o = d)
@compute @workgroup_size(256)
fn xpay_half(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w = cell_id(wid, nwg, lid);
    if (w >= words()) { return; }
    xpay_o(w, beta_d());
}

// Device-side CG (cg.wgsl's state st; no-ops once it has stopped).
// x += α·scale·d  (h = d, y = x): x is not scaled, the 16-bit vectors are.
@compute @workgroup_size(256)
fn cg_step_x_half(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w = cell_id(wid, nwg, lid);
    if (w >= words() || st[1].x != 0.0) { return; }
    add_to_y(w, st[0].z * scale());
}

// r −= α q  (h = q, o = r)
@compute @workgroup_size(256)
fn cg_step_r_half(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w = cell_id(wid, nwg, lid);
    if (w >= words() || st[1].x != 0.0) { return; }
    sub_from_o(w, st[0].z);
}

// d = z + β d  (h = z, o = d)
@compute @workgroup_size(256)
fn cg_direction_half(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w = cell_id(wid, nwg, lid);
    if (w >= words() || st[1].x != 0.0) { return; }
    xpay_o(w, st[0].w);
}
