// The forward splat of docs/method.md §7 (CPU twin: kernels::splat, which documents the method).
// A source cell p lands at p - shift·u(p) and reaches the 2^4 cells around it with
// quadrilinear weights. splat_key keeps each cell's lowest psi (atomicMin on an
// order-preserving u32); splat_accumulate adds, in fixed point, w·gain·u and w of the
// sources within `accept` cells of it; splat_resolve takes the mean (NaN where none
// landed); fill_holes fills a hole from its face neighbours, or from the fallback on the
// last pass (spatial neighbours only: a frame fills from itself). Integer sums make the result independent of the order sources land in.
// splat_key and splat_accumulate run over the source block (the grid P.n*, frames
// P.t_src..) into the accumulators of the output block (frames P.t_out.., P.mt of them), of
// P.t_all frames in all; splat_key_list and splat_accumulate_list the same from a list of
// P.count sources (their cells in at_*); splat_clear, splat_resolve and fill_holes over the
// output block.
// last_pass() is 1 on the last fill_holes pass.

// The kernel scalars, by name (common.wgsl's Params slots a–d).
fn shift() -> f32 { return P.a; }
fn gain() -> f32 { return P.b; }
fn accept() -> f32 { return P.c; }
fn last_pass() -> f32 { return P.d; }
// The sources' ceiling (splat key and accumulation passes): those at it write no key, and
// a cell without one counts as keyed at it (kernels::splat::SplatBuffers::with_ceiling).
fn ceiling() -> f32 { return P.d; }

@group(0) @binding(1) var<storage, read> psi: array<f32>;
@group(0) @binding(2) var<storage, read> ux: array<f32>;
@group(0) @binding(3) var<storage, read> uy: array<f32>;
@group(0) @binding(4) var<storage, read> uz: array<f32>;
@group(0) @binding(5) var<storage, read> ut: array<f32>;
@group(0) @binding(6) var<storage, read_write> key: array<atomic<u32>>;
@group(0) @binding(7) var<storage, read_write> acc_x: array<atomic<i32>>;
@group(0) @binding(8) var<storage, read_write> acc_y: array<atomic<i32>>;
@group(0) @binding(9) var<storage, read_write> acc_z: array<atomic<i32>>;
@group(0) @binding(10) var<storage, read_write> acc_t: array<atomic<i32>>;
@group(0) @binding(11) var<storage, read_write> weight: array<atomic<i32>>;
@group(0) @binding(12) var<storage, read_write> out_x: array<f32>;
@group(0) @binding(13) var<storage, read_write> out_y: array<f32>;
@group(0) @binding(14) var<storage, read_write> out_z: array<f32>;
@group(0) @binding(15) var<storage, read_write> out_t: array<f32>;
@group(0) @binding(16) var<storage, read> src_x: array<f32>;
@group(0) @binding(17) var<storage, read> src_y: array<f32>;
@group(0) @binding(18) var<storage, read> src_z: array<f32>;
@group(0) @binding(19) var<storage, read> src_t: array<f32>;
@group(0) @binding(20) var<storage, read> fb_x: array<f32>;
@group(0) @binding(21) var<storage, read> fb_y: array<f32>;
@group(0) @binding(22) var<storage, read> fb_z: array<f32>;
@group(0) @binding(23) var<storage, read> fb_t: array<f32>;
// The listed sources' cells (splat_key_list, splat_accumulate_list): x, y, z and t in the
// animation's time, whole numbers; psi and u hold their level set and flow.
@group(0) @binding(24) var<storage, read> at_x: array<f32>;
@group(0) @binding(25) var<storage, read> at_y: array<f32>;
@group(0) @binding(26) var<storage, read> at_z: array<f32>;
@group(0) @binding(27) var<storage, read> at_t: array<f32>;
// The field a splat_carry pass carries against: a source carries u − car (the in-between
// of many takes, kernels::splat::splat_carry).
@group(0) @binding(28) var<storage, read> car_x: array<f32>;
@group(0) @binding(29) var<storage, read> car_y: array<f32>;
@group(0) @binding(30) var<storage, read> car_z: array<f32>;
@group(0) @binding(31) var<storage, read> car_t: array<f32>;

const NO_KEY: u32 = 0xffffffffu;
const FIX: f32 = 16384.0;

fn ordered(f: f32) -> u32 {
    let b = bitcast<u32>(f);
    return select(b | 0x80000000u, ~b, (b & 0x80000000u) != 0u);
}

fn unordered(k: u32) -> f32 {
    return bitcast<f32>(select(~k, k & 0x7fffffffu, (k & 0x80000000u) != 0u));
}

fn fixp(x: f32) -> i32 {
    return i32(floor(x * FIX + 0.5));
}

fn flow(i: u32) -> vec4<f32> {
    return vec4<f32>(ux[i], uy[i], uz[i], ut[i]);
}

// Corner k (bit a = the upper tap on axis a) of a source at pos (t in the animation's
// time, of P.t_all frames): its cell in the output block (frames P.t_out.., P.mt of them),
// and its weight (0 when outside the animation's grid or the block). Weight = wt·wz·wy·wx,
// as the CPU twin multiplies it.
struct Corner {
    idx: u32,
    w: f32,
}

fn corner(pos: vec4<f32>, k: u32) -> Corner {
    let n = vec4<u32>(P.nx, P.ny, P.nz, P.t_all);
    var c4 = vec4<i32>(0);
    var w = 1.0;
    var inside = true;
    for (var j = 0u; j < 4u; j++) {
        let a = 3u - j;
        let bit = (k >> a) & 1u;
        var c = 0i;
        var wa = select(1.0, 0.0, bit == 1u);
        if (n[a] > 1u) {
            let p = clamp(pos[a], -2.0, f32(n[a]) + 1.0);
            let fl = floor(p);
            let f = p - fl;
            c = i32(fl) + i32(bit);
            wa = select(1.0 - f, f, bit == 1u);
        }
        inside = inside && c >= 0 && c < i32(n[a]);
        w = w * wa;
        c4[a] = c;
    }
    let t = c4.w - i32(P.t_out);
    inside = inside && t >= 0 && t < i32(P.mt);
    if (!inside || !(w > 0.0)) {
        return Corner(0u, 0.0);
    }
    let idx = ((u32(t) * P.nz + u32(c4.z)) * P.ny + u32(c4.y)) * P.nx + u32(c4.x);
    return Corner(idx, w);
}

// The source at cell i of the source block (frames P.t_src..) lands at p − shift·u(p), t in
// the animation's time.
fn landing(i: u32) -> vec4<f32> {
    let q = coords(i);
    let c = vec4<f32>(vec3<f32>(q.xyz), f32(q.w + P.t_src));
    return c - shift() * flow(i);
}

// A source a frame or more outside the output block has no weighted corner in it (most
// sources of a window): its corners are skipped.
fn misses_block(pos: vec4<f32>) -> bool {
    let first = f32(P.t_out);
    let last = f32(P.t_out + P.mt) - 1.0;
    return P.t_all > 1u && (pos.w < first - 1.0 || pos.w > last + 1.0);
}

@compute @workgroup_size(256)
fn splat_clear(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    atomicStore(&key[i], NO_KEY);
    atomicStore(&acc_x[i], 0);
    atomicStore(&acc_y[i], 0);
    atomicStore(&acc_z[i], 0);
    atomicStore(&acc_t[i], 0);
    atomicStore(&weight[i], 0);
}

// The key pass of one source landing at pos with level set v: each reached cell keeps the
// lowest v.
fn key_source(pos: vec4<f32>, v: f32) {
    if (v >= ceiling() || misses_block(pos)) { return; }
    let k = ordered(v);
    for (var c = 0u; c < 16u; c++) {
        let q = corner(pos, c);
        if (q.w > 0.0) {
            atomicMin(&key[q.idx], k);
        }
    }
}

// The accumulation pass of one source landing at pos with level set v and flow u.
fn accumulate_source(pos: vec4<f32>, v: f32, u: vec4<f32>) {
    if (misses_block(pos)) { return; }
    let g = vec4<f32>(gain() * u.x, gain() * u.y, gain() * u.z, gain() * u.w);
    for (var c = 0u; c < 16u; c++) {
        let q = corner(pos, c);
        if (!(q.w > 0.0)) { continue; }
        let kk = atomicLoad(&key[q.idx]);
        let kv = select(unordered(kk), ceiling(), kk == NO_KEY);
        if (v <= kv + accept()) {
            atomicAdd(&acc_x[q.idx], fixp(q.w * g.x));
            atomicAdd(&acc_y[q.idx], fixp(q.w * g.y));
            atomicAdd(&acc_z[q.idx], fixp(q.w * g.z));
            atomicAdd(&acc_t[q.idx], fixp(q.w * g.w));
            atomicAdd(&weight[q.idx], fixp(q.w));
        }
    }
}

@compute @workgroup_size(256)
fn splat_key(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    key_source(landing(i), psi[i]);
}

@compute @workgroup_size(256)
fn splat_accumulate(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    accumulate_source(landing(i), psi[i], flow(i));
}

// Listed source i (P.count of them) lands at at(i) − shift·u(i): where the same cell of a
// source block lands, bit for bit.
fn listed_landing(i: u32) -> vec4<f32> {
    return vec4<f32>(at_x[i], at_y[i], at_z[i], at_t[i]) - shift() * flow(i);
}

@compute @workgroup_size(256)
fn splat_key_list(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.count) { return; }
    key_source(listed_landing(i), psi[i]);
}

@compute @workgroup_size(256)
fn splat_accumulate_list(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.count) { return; }
    accumulate_source(listed_landing(i), psi[i], flow(i));
}

@compute @workgroup_size(256)
fn splat_resolve(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    let w = atomicLoad(&weight[i]);
    if (w > 0) {
        let fw = f32(w);
        out_x[i] = f32(atomicLoad(&acc_x[i])) / fw;
        out_y[i] = f32(atomicLoad(&acc_y[i])) / fw;
        out_z[i] = f32(atomicLoad(&acc_z[i])) / fw;
        out_t[i] = f32(atomicLoad(&acc_t[i])) / fw;
    } else {
        let nan = bitcast<f32>(0x7fc00000u);
        out_x[i] = nan;
        out_y[i] = nan;
        out_z[i] = nan;
        out_t[i] = nan;
    }
}

fn is_hole(v: f32) -> bool {
    // NaN without relying on the compiler keeping v != v.
    return (bitcast<u32>(v) & 0x7fffffffu) > 0x7f800000u;
}

@compute @workgroup_size(256)
fn fill_holes(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    var v = vec4<f32>(src_x[i], src_y[i], src_z[i], src_t[i]);
    if (is_hole(v.x)) {
        let c = coords(i);
        let n = dims();
        let st = strides();
        var sum = vec4<f32>(0.0);
        var count = 0u;
        for (var a = 0u; a < 3u; a++) {
            for (var up = 0u; up < 2u; up++) {
                let ok = select(c[a] > 0u, c[a] + 1u < n[a], up == 1u);
                if (!ok) { continue; }
                let j = select(i - st[a], i + st[a], up == 1u);
                if (!is_hole(src_x[j])) {
                    sum = sum + vec4<f32>(src_x[j], src_y[j], src_z[j], src_t[j]);
                    count += 1u;
                }
            }
        }
        if (count > 0u) {
            v = sum / f32(count);
        } else if (last_pass() > 0.5) {
            v = vec4<f32>(fb_x[i], fb_y[i], fb_z[i], fb_t[i]);
        }
    }
    out_x[i] = v.x;
    out_y[i] = v.y;
    out_z[i] = v.z;
    out_t[i] = v.w;
}

// The accumulation pass of one carried field (kernels::splat::splat_carry, which carries
// all of them in one pass; here one pass a field, into that field's sums): source i lands
// at p − shift·u(p) and carries gain·(u(p) − car(p)) (shift 1, gain 1).
@compute @workgroup_size(256)
fn splat_carry(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    let c = vec4<f32>(car_x[i], car_y[i], car_z[i], car_t[i]);
    accumulate_source(landing(i), psi[i], flow(i) - c);
}
