//! The α = 0.5 in-between of a pair against its simulated half-way take M (the error of docs/method.md §6
//! and M's separate pieces), for every scheme, from flows made by `l0flow register`:
//! the rows of docs/quality.md's in-between table at any size.
//!
//! ```sh
//! cargo run --release --example inbetween_quality -- PAIR_DIR a2b.npz b2a.npz [ALPHA]
//! ```
//!
//! `PAIR_DIR` holds `A/`, `B/` and `M/` (any format `l0flow` reads). Prints one line per
//! in-between: error vs M (%), M's separate-piece cells covered (pieces ≥ 8 cells), the
//! share of M's pieces of ≥ 32 cells at least half covered, and the liquid volume against
//! (V_A + V_B)/2 (mean and worst frame), with the seconds it took (CPU backend).

use std::path::PathBuf;
use std::time::Instant;

use l0flow::core::interpolate::{interpolate_with, Scheme};
use l0flow::core::io::{load, npy, LoadOptions};
use l0flow::core::levelset::{pieces, volume};
use l0flow::core::{cpu::CpuBackend, kernels, Field4};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        return Err("usage: inbetween_quality PAIR_DIR a2b.npz b2a.npz [ALPHA]".into());
    }
    let dir = PathBuf::from(&args[0]);
    let alpha: f32 = args.get(3).map_or(Ok(0.5), |a| a.parse())?;
    let opts = LoadOptions::default();
    let a = load(&dir.join("A"), opts.clone())?.field;
    let b = load(&dir.join("B"), opts.clone())?.field;
    let m = load(&dir.join("M"), opts)?.field;
    let u12 = npy::read_flow(args[1].as_ref())?;
    let u21 = npy::read_flow(args[2].as_ref())?;
    let want = volume::blended_volumes(
        &volume::frame_volumes(&a),
        &volume::frame_volumes(&b),
        alpha,
    );
    let row = |name: &str, f: &Field4, secs: f64| {
        let p = pieces(f, &m);
        let pct = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.1}", 100.0 * v));
        let got = volume::frame_volumes(f);
        let (mean, worst) = volume::deviation(&got, &want);
        println!(
            "{name:<30} error {:.4} %  pieces {:>5} % / {:>5} % of {}  volume {:+.1} % (worst {:.1} %)  {secs:.1} s",
            kernels::metric::error(f, &m),
            pct(p.class(8).and_then(|c| c.recall)),
            pct(p.class(32).and_then(|c| c.half_covered)),
            p.class(32).map_or(0, |c| c.pieces),
            100.0 * mean,
            100.0 * worst
        );
    };
    let mut fade = Field4::zeros(a.dims());
    kernels::blend::blend(&a, &b, alpha, &mut fade);
    row("cross-fade", &fade, 0.0);
    for (name, scheme, two_way) in [
        ("scaled warp, two-way", Scheme::Scaled, true),
        ("material, one-way", Scheme::Material, false),
        ("material, two-way, as made", Scheme::Material, true),
    ] {
        let t0 = Instant::now();
        let f = interpolate_with(
            &CpuBackend,
            &a,
            &b,
            &u12,
            two_way.then_some(&u21),
            alpha,
            scheme,
        )?;
        row(name, &f, t0.elapsed().as_secs_f64());
        if two_way && scheme == Scheme::Material {
            // The frames' volume alone, then what `interpolate` does: the drops' first.
            let mut frames_only = f.clone();
            volume::keep_volume(&mut frames_only, &want, volume::MAX_SHIFT);
            row(
                "material, two-way, frames' volume kept",
                &frames_only,
                t0.elapsed().as_secs_f64(),
            );
            let mut kept = f;
            volume::keep_blended_volume(&mut kept, &a, &b, alpha);
            row(
                "material, two-way, volume kept (default)",
                &kept,
                t0.elapsed().as_secs_f64(),
            );
        }
    }
    // Design variants (docs/defaults.md §11): the two directions as two one-way in-betweens
    // blended, instead of one merged flow; and the flows without their t component.
    let t0 = Instant::now();
    let ab = interpolate_with(&CpuBackend, &a, &b, &u12, None, alpha, Scheme::Material)?;
    let ba = interpolate_with(
        &CpuBackend,
        &b,
        &a,
        &u21,
        None,
        1.0 - alpha,
        Scheme::Material,
    )?;
    let mut avg = Field4::zeros(a.dims());
    kernels::blend::blend(&ab, &ba, alpha, &mut avg);
    row(
        "variant: two one-ways blended",
        &avg,
        t0.elapsed().as_secs_f64(),
    );
    let t0 = Instant::now();
    let (mut v12, mut v21) = (u12.clone(), u21.clone());
    v12.comp_mut(3).fill(0.0);
    v21.comp_mut(3).fill(0.0);
    let f = interpolate_with(
        &CpuBackend,
        &a,
        &b,
        &v12,
        Some(&v21),
        alpha,
        Scheme::Material,
    )?;
    row(
        "variant: t component zeroed",
        &f,
        t0.elapsed().as_secs_f64(),
    );
    Ok(())
}
