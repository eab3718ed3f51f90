// 4D gradient, central differences, one-sided at borders. CPU twin: kernels::grad::gradient.

@group(0) @binding(1) var<storage, read> f: array<f32>;
@group(0) @binding(2) var<storage, read_write> gx: array<f32>;
@group(0) @binding(3) var<storage, read_write> gy: array<f32>;
@group(0) @binding(4) var<storage, read_write> gz: array<f32>;
@group(0) @binding(5) var<storage, read_write> gt: array<f32>;

fn diff1(i: u32, c: u32, n: u32, s: u32) -> f32 {
    if (n <= 1u) { return 0.0; }
    if (c == 0u) { return f[i + s] - f[i]; }
    if (c == n - 1u) { return f[i] - f[i - s]; }
    return 0.5 * (f[i + s] - f[i - s]);
}

@compute @workgroup_size(256)
fn gradient(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = cell_id(wid, nwg, lid);
    if (i >= P.n) { return; }
    let c = coords(i);
    let d = dims();
    let s = strides();
    gx[i] = diff1(i, c.x, d.x, s.x);
    gy[i] = diff1(i, c.y, d.y, s.y);
    gz[i] = diff1(i, c.z, d.z, s.z);
    gt[i] = diff1(i, c.w, d.w, s.w);
}
