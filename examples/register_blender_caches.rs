//! Register two Blender (mantaflow UNI) liquid caches and write the half-way take.
//!
//! ```sh
//! cargo run --release --example register_blender_caches -- takeA/cache takeB/cache out/
//! ```
use l0flow::core::io::{self, anim, npy};
use l0flow::core::levelset::volume;
use l0flow::core::{cpu::CpuBackend, interpolate::interpolate, pipeline::register, Params};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [a, b, out] = args.as_slice() else {
        return Err("usage: register_blender_caches CACHE_A CACHE_B OUT_DIR".into());
    };
    // A Blender cache folder (or its data/ folder) of phi_####.uni frames.
    let a = io::load(a.as_ref(), Default::default())?;
    let b = io::load(b.as_ref(), Default::default())?;
    let params = Params::default();
    let ab = register(&CpuBackend, &a.field, &b.field, &params, &mut |_| {})?;
    let ba = register(&CpuBackend, &b.field, &a.field, &params, &mut |_| {})?;
    println!(
        "A→B error {:.3}% → {:.3}%",
        ab.report.initial_error, ab.report.final_error
    );
    println!(
        "B→A error {:.3}% → {:.3}%",
        ba.report.initial_error, ba.report.final_error
    );
    let out = std::path::Path::new(out);
    std::fs::create_dir_all(out)?;
    npy::write_flow(&out.join("a2b.npz"), &ab.u)?;
    npy::write_flow(&out.join("b2a.npz"), &ba.u)?;
    // The half-way take, as a Blender cache: out/half/data/phi_####.uni
    // (with each frame's liquid volume kept, as `l0flow interpolate` does by default)
    let mut half = interpolate(&CpuBackend, &a.field, &b.field, &ab.u, Some(&ba.u), 0.5)?;
    volume::keep_blended_volume(&mut half, &a.field, &b.field, 0.5);
    anim::write_uni_sequence(&out.join("half/data"), &half, a.source.first_frame)?;
    println!("wrote {}", out.join("half/data").display());
    Ok(())
}
