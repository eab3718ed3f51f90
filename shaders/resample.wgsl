// Pyramid resampling. CPU twins: kernels::resample::{restrict, prolong}.
// Coarse cell c covers fine cells 2c and 2c + 1 on every axis of more than one cell.

// The kernel scalars, by name (common.wgsl's Params slots a–d).
fn scale() -> f32 { return P.a; }

@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

fn kids(c: u32, n: u32) -> vec2<u32> {
    if (n > 1u) { return vec2<u32>(2u * c, min(2u * c + 1u, n - 1u)); }
    return vec2<u32>(0u, 0u);
}

// Output: the coarse grid (P.n*); P.m*: the fine grid; scale: 0.5 for an SDF.
// coarse(c) = scale * mean of the children of c.
@compute @workgroup_size(256)
fn restrict_level(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    let c = coords(i);
    let kt = kids(c.w, P.mt);
    let kz = kids(c.z, P.mz);
    let ky = kids(c.y, P.my);
    let kx = kids(c.x, P.mx);
    var acc = 0.0;
    var count = 0u;
    for (var t = kt.x; t <= kt.y; t++) {
        for (var z = kz.x; z <= kz.y; z++) {
            for (var y = ky.x; y <= ky.y; y++) {
                for (var x = kx.x; x <= kx.y; x++) {
                    acc += src[((t * P.mz + z) * P.my + y) * P.mx + x];
                    count += 1u;
                }
            }
        }
    }
    dst[i] = scale() * acc / f32(count);
}

@group(0) @binding(3) var<storage, read> cx: array<f32>;
@group(0) @binding(4) var<storage, read> cy: array<f32>;
@group(0) @binding(5) var<storage, read> cz: array<f32>;
@group(0) @binding(6) var<storage, read> ct: array<f32>;
@group(0) @binding(7) var<storage, read_write> fx: array<f32>;
@group(0) @binding(8) var<storage, read_write> fy: array<f32>;
@group(0) @binding(9) var<storage, read_write> fz: array<f32>;
@group(0) @binding(10) var<storage, read_write> ft: array<f32>;

fn to_coarse(f: u32, n: u32) -> f32 {
    if (n > 1u) { return (f32(f) + 0.5) * 0.5 - 0.5; }
    return 0.0;
}

fn gain(n: u32) -> f32 {
    return select(1.0, 2.0, n > 1u);
}

// Output: the fine grid (P.n*); P.m*: the coarse grid.
// fine(f) = 2 * u_coarse((f + 0.5)/2 - 0.5), per component (x1 on an axis of one cell).
@compute @workgroup_size(256)
fn prolong_level(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    let c = coords(i);
    let pos = vec4<f32>(to_coarse(c.x, P.nx), to_coarse(c.y, P.ny), to_coarse(c.z, P.nz), to_coarse(c.w, P.nt));
    let s = stencil(pos, vec4<u32>(P.mx, P.my, P.mz, P.mt));
    var acc = vec4<f32>(0.0);
    let w0 = 1.0 - s.fx;
    for (var k = 0u; k < 8u; k++) {
        let r0 = s.row[k] + s.x0;
        let r1 = s.row[k] + s.x1;
        acc += s.w[k] * vec4<f32>(
            w0 * cx[r0] + s.fx * cx[r1],
            w0 * cy[r0] + s.fx * cy[r1],
            w0 * cz[r0] + s.fx * cz[r1],
            w0 * ct[r0] + s.fx * ct[r1]);
    }
    fx[i] = gain(P.nx) * acc.x;
    fy[i] = gain(P.ny) * acc.y;
    fz[i] = gain(P.nz) * acc.z;
    ft[i] = gain(P.nt) * acc.w;
}
