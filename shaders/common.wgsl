// Shared prelude of every l0flow kernel: the uniform block, indexing, interpolation taps.
// Storage order (docs/method.md §1): idx = ((t*nz + z)*ny + y)*nx + x. Vector fields are one buffer
// per component (x, y, z, t). One invocation per cell, 256 per workgroup; the grid of
// workgroups is 2D when a dispatch needs more than 65 535 of them.

struct Params {
    // The grid this dispatch writes.
    nx: u32, ny: u32, nz: u32, nt: u32,
    // Number of cells of that grid.
    n: u32,
    // A second grid: the one the dispatch reads when it differs (restrict: the fine input;
    // prolong: the coarse input).
    mx: u32, my: u32, mz: u32,
    mt: u32,
    // Number of partial sums to reduce (reduce.wgsl).
    count: u32,
    // Blocks of one animation (warp.wgsl, splat.wgsl; CPU twin: field::Frames): the
    // animation frames of the source block's and the output block's first frames.
    t_src: u32, t_out: u32,
    // Kernel scalars. Kernels read them by name, through accessors each kernel file
    // declares (`fn alpha() -> f32 { return P.a; }`), never as P.a..P.d; the registry
    // (crates/gpu/src/registry.rs) names them for the Rust side, and its tests check both.
    a: f32, b: f32, c: f32, d: f32,
    // Frames of the whole animation (the blocks' kernels), 0 elsewhere.
    t_all: u32,
    pad0: u32, pad1: u32, pad2: u32,
}

@group(0) @binding(0) var<uniform> P: Params;

const WG: u32 = 256u;

fn cell_id(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wid.y * nwg.x + wid.x) * WG + lid;
}

fn group_id(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.y * nwg.x + wid.x;
}

fn coords(i: u32) -> vec4<u32> {
    let x = i % P.nx;
    let r = i / P.nx;
    let y = r % P.ny;
    let r2 = r / P.ny;
    return vec4<u32>(x, y, r2 % P.nz, r2 / P.nz);
}

fn dims() -> vec4<u32> {
    return vec4<u32>(P.nx, P.ny, P.nz, P.nt);
}

fn strides() -> vec4<u32> {
    return vec4<u32>(1u, P.nx, P.nx * P.ny, P.nx * P.ny * P.nz);
}

// Two interpolation taps along one axis and the weight of the second, for a coordinate
// clamped to [0, n - 1] (the CPU twin is kernels::taps).
struct Taps {
    i0: u32,
    i1: u32,
    f: f32,
}

fn taps(pos: f32, n: u32) -> Taps {
    if (n <= 1u) {
        return Taps(0u, 0u, 0.0);
    }
    let p = clamp(pos, 0.0, f32(n - 1u));
    let i0 = min(u32(floor(p)), n - 2u);
    return Taps(i0, i0 + 1u, p - f32(i0));
}

// A quadrilinear sample at `pos` on grid `d`, as 8 rows of two x-taps, in the CPU twin's
// summation order (t, then z, then y): value = Σ_k w[k]·((1 − fx)·f[row[k] + x0] + fx·f[row[k] + x1]).
struct Stencil {
    row: array<u32, 8>,
    w: array<f32, 8>,
    x0: u32,
    x1: u32,
    fx: f32,
}

fn stencil(pos: vec4<f32>, d: vec4<u32>) -> Stencil {
    return stencil_in_frames(pos, d, 0u, d.w);
}

// The stencil with t in the time of an animation of `nt` frames, on a block of it (`d`)
// that holds frames `first..`: the whole animation's t taps, indexed in the block (CPU
// twin: Stencil::in_frames).
fn stencil_in_frames(pos: vec4<f32>, d: vec4<u32>, first: u32, nt: u32) -> Stencil {
    let tx = taps(pos.x, d.x);
    let ty = taps(pos.y, d.y);
    let tz = taps(pos.z, d.z);
    var tt = taps(pos.w, nt);
    let last = max(d.w, 1u) - 1u;
    tt.i0 = min(tt.i0 - min(tt.i0, first), last);
    tt.i1 = min(tt.i1 - min(tt.i1, first), last);
    var s: Stencil;
    s.x0 = tx.i0;
    s.x1 = tx.i1;
    s.fx = tx.f;
    var k = 0u;
    for (var a = 0u; a < 2u; a++) {
        let t = select(tt.i0, tt.i1, a == 1u);
        let wt = select(1.0 - tt.f, tt.f, a == 1u);
        for (var b = 0u; b < 2u; b++) {
            let z = select(tz.i0, tz.i1, b == 1u);
            let wtz = wt * select(1.0 - tz.f, tz.f, b == 1u);
            for (var c = 0u; c < 2u; c++) {
                let y = select(ty.i0, ty.i1, c == 1u);
                s.row[k] = ((t * d.z + z) * d.y + y) * d.x;
                s.w[k] = wtz * select(1.0 - ty.f, ty.f, c == 1u);
                k += 1u;
            }
        }
    }
    return s;
}

// Workgroup reduction of up to four sums; invocation 0 writes the group's partial.
var<workgroup> red: array<vec4<f32>, 256>;

fn reduce_group(lid: u32, v: vec4<f32>) -> vec4<f32> {
    red[lid] = v;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s / 2u) {
        if (lid < s) {
            red[lid] = red[lid] + red[lid + s];
        }
        workgroupBarrier();
    }
    return red[0];
}
