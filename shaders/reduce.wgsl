// Second stage of every reduction: one workgroup sums P.count partials (vec4 each) in a
// fixed order — invocation k takes partials k, k + 256, … sequentially, then a tree — so
// the result does not depend on scheduling.

@group(0) @binding(1) var<storage, read> partials: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> result: array<vec4<f32>>;

@compute @workgroup_size(256)
fn reduce(@builtin(local_invocation_index) lid: u32) {
    var acc = vec4<f32>(0.0);
    for (var k = lid; k < P.count; k += WG) {
        acc += partials[k];
    }
    let s = reduce_group(lid, acc);
    if (lid == 0u) { result[0] = s; }
}
