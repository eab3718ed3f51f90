// Composition of backward maps (docs/method.md §5): out(p) = du(p) + u1(p - du(p)).
// CPU twin: kernels::compose::compose.

@group(0) @binding(1) var<storage, read> ax: array<f32>;
@group(0) @binding(2) var<storage, read> ay: array<f32>;
@group(0) @binding(3) var<storage, read> az: array<f32>;
@group(0) @binding(4) var<storage, read> at: array<f32>;
@group(0) @binding(5) var<storage, read> dx: array<f32>;
@group(0) @binding(6) var<storage, read> dy: array<f32>;
@group(0) @binding(7) var<storage, read> dz: array<f32>;
@group(0) @binding(8) var<storage, read> dt: array<f32>;
@group(0) @binding(9) var<storage, read_write> ox: array<f32>;
@group(0) @binding(10) var<storage, read_write> oy: array<f32>;
@group(0) @binding(11) var<storage, read_write> oz: array<f32>;
@group(0) @binding(12) var<storage, read_write> ot: array<f32>;

// du(p) + u1(p - du(p)) at cell i.
fn composed_at(i: u32) -> vec4<f32> {
    let v = vec4<f32>(dx[i], dy[i], dz[i], dt[i]);
    let s = stencil(vec4<f32>(coords(i)) - v, dims());
    var acc = vec4<f32>(0.0);
    for (var k = 0u; k < 8u; k++) {
        let r0 = s.row[k] + s.x0;
        let r1 = s.row[k] + s.x1;
        let w0 = 1.0 - s.fx;
        acc += s.w[k] * vec4<f32>(
            w0 * ax[r0] + s.fx * ax[r1],
            w0 * ay[r0] + s.fx * ay[r1],
            w0 * az[r0] + s.fx * az[r1],
            w0 * at[r0] + s.fx * at[r1]);
    }
    return v + acc;
}

@compute @workgroup_size(256)
fn compose(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    // No increment: the lookup is at the cell itself (the CPU twin copies such rows).
    let v = vec4<f32>(dx[i], dy[i], dz[i], dt[i]);
    if (all(v == vec4<f32>(0.0))) {
        ox[i] = ax[i] + v.x;
        oy[i] = ay[i] + v.y;
        oz[i] = az[i] + v.z;
        ot[i] = at[i] + v.w;
        return;
    }
    let u = composed_at(i);
    ox[i] = u.x;
    oy[i] = u.y;
    oz[i] = u.z;
    ot[i] = u.w;
}
