// The projection step (docs/method.md §5): a bounded, per-cell correction δ that moves the warped
// source's surface onto the target's. CPU twin: kernels::project::project_step.

// The kernel scalars, by name (common.wgsl's Params slots a–d).
fn band() -> f32 { return P.a; }
fn max_step() -> f32 { return P.b; }

@group(0) @binding(1) var<storage, read> w: array<f32>;
@group(0) @binding(2) var<storage, read> tg: array<f32>;
@group(0) @binding(3) var<storage, read_write> ox: array<f32>;
@group(0) @binding(4) var<storage, read_write> oy: array<f32>;
@group(0) @binding(5) var<storage, read_write> oz: array<f32>;
@group(0) @binding(6) var<storage, read_write> ot: array<f32>;

fn diff1(i: u32, c: u32, n: u32, s: u32) -> f32 {
    if (n <= 1u) { return 0.0; }
    if (c == 0u) { return w[i + s] - w[i]; }
    if (c == n - 1u) { return w[i] - w[i - s]; }
    return 0.5 * (w[i + s] - w[i - s]);
}

@compute @workgroup_size(256)
fn project_step(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    let c = coords(i);
    let d = dims();
    let s = strides();
    let wi = w[i];
    let ti = tg[i];
    let g = vec3<f32>(diff1(i, c.x, d.x, s.x), diff1(i, c.y, d.y, s.y), diff1(i, c.z, d.z, s.z));
    let g2 = g.x * g.x + g.y * g.y + g.z * g.z;
    let near = min(abs(wi), abs(ti)) < band();
    var k = 0.0;
    if (near && g2 > 0.04) { k = (wi - ti) / g2; }
    ox[i] = clamp(k * g.x, -max_step(), max_step());
    oy[i] = clamp(k * g.y, -max_step(), max_step());
    oz[i] = clamp(k * g.z, -max_step(), max_step());
    ot[i] = 0.0;
}
