//! `l0flow demo`: the README's first command. Registers the small real pair bundled in
//! the repo both ways, interpolates α = 0.5, and writes everything into `./l0flow-demo/`.

use std::path::{Path, PathBuf};

use clap::Args;
use l0flow_core::{interpolate, io::preview, Params};

use super::register::{write_registration, RegisterJob};
use super::results::{write_result, Format};
use super::{ensure_dir, load_pair, LoadArgs};
use crate::backend::{with_backend, BackendChoice};
use crate::output::Verbosity;

/// The bundled pair: `data/droplets/{A,B}` (32³ × 32 frames, real mantaflow bakes).
pub fn bundled_data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/droplets")
}

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Folder holding A/ and B/ (default: the pair bundled in the repo).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Output folder.
    #[arg(short, long, default_value = "l0flow-demo")]
    pub output: PathBuf,
    /// Compute backend.
    #[arg(long, value_enum, default_value_t = BackendChoice::Cpu)]
    pub backend: BackendChoice,
}

pub fn run(a: DemoArgs, v: Verbosity) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let data = a.data.clone().unwrap_or_else(bundled_data);
    let (pa, pb) = (data.join("A"), data.join("B"));
    let (fa, fb) = load_pair(&LoadArgs::default(), &pa, &pb)?;
    ensure_dir(&a.output)?;
    let params = Params::default();
    let mut written = Vec::new();
    let mut flows = Vec::new();
    for (name, s, t) in [("a2b", &fa, &fb), ("b2a", &fb, &fa)] {
        if v != Verbosity::Quiet {
            eprintln!("== register {name}");
        }
        let reg = with_backend(
            a.backend,
            RegisterJob {
                source: std::borrow::Cow::Borrowed(&s.field),
                target: std::borrow::Cow::Borrowed(&t.field),
                params: &params,
                verbosity: v,
                profile: false,
                events: None,
            },
        )?;
        let out = a.output.join(format!("{name}.npz"));
        let rp = write_registration(&out, &reg, s.field.dims())?;
        println!(
            "{name}: error {:.4} % -> {:.4} % in {:.1} s",
            reg.report.initial_error, reg.report.final_error, reg.report.seconds
        );
        written.push(out);
        written.push(rp);
        flows.push(reg.u);
    }
    let mut half = interpolate::interpolate(
        &l0flow_core::cpu::CpuBackend,
        &fa.field,
        &fb.field,
        &flows[0],
        Some(&flows[1]),
        0.5,
    )?;
    // As `interpolate` does by default: the liquid volume of each frame kept.
    l0flow_core::levelset::volume::keep_blended_volume(&mut half, &fa.field, &fb.field, 0.5);
    let dir = write_result(&a.output, Format::Uni, 0.5, &half, fa.source.first_frame)?;
    written.push(dir);
    let meshes = write_result(&a.output, Format::Obj, 0.5, &half, fa.source.first_frame)?;
    written.push(meshes.join("mesh_####.obj"));
    let sheet = a.output.join("sheet.png");
    preview::contact_sheet(
        &sheet,
        &[("A", &fa.field), ("alpha 0.5", &half), ("B", &fb.field)],
        &preview::SheetOptions::default(),
    )?;
    written.push(sheet);
    println!("wrote (in {:.1} s):", t0.elapsed().as_secs_f64());
    for p in written {
        println!("  {}", p.display());
    }
    Ok(())
}
