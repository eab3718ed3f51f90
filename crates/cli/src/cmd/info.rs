//! `l0flow info ANIM`.

use std::path::PathBuf;

use clap::Args;

use super::LoadArgs;

#[derive(Debug, Args)]
pub struct InfoArgs {
    /// A folder of phi_####.uni frames (or a Blender cache folder), a .npy or a .npz.
    pub anim: PathBuf,
    #[command(flatten)]
    pub load: LoadArgs,
    /// Print JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: InfoArgs) -> anyhow::Result<()> {
    let anim = a.load.load(&a.anim)?;
    let f = &anim.field;
    let d = f.dims();
    let (lo, hi) = f.min_max();
    let inside = f.data().iter().filter(|&&v| v < 0.0).count() as f64 / d.len() as f64;
    let s = &anim.source;
    if a.json {
        let j = serde_json::json!({
            "path": s.path, "format": s.format, "folder": s.folder,
            "dims": {"x": d.nx, "y": d.ny, "z": d.nz, "t": d.nt},
            "frames": {"first": s.first_frame, "last": s.last_frame, "count": d.nt},
            "min": lo, "max": hi, "inside_fraction": inside,
            "grid_type": s.grid_type, "sanitized": s.sanitized,
        });
        println!("{}", serde_json::to_string_pretty(&j)?);
        return Ok(());
    }
    println!("{}", s.path.display());
    println!("  format     {}", s.format);
    if let Some(folder) = &s.folder {
        println!("  folder     {}", folder.display());
    }
    println!(
        "  grid       {} x {} x {} cells (x, y, z; z up)",
        d.nx, d.ny, d.nz
    );
    println!(
        "  frames     {} ({} .. {})",
        d.nt, s.first_frame, s.last_frame
    );
    println!("  values     {lo} .. {hi}");
    println!("  liquid     {:.2} % of cells (phi < 0)", 100.0 * inside);
    if !s.grid_type.is_empty() {
        println!("  grid type  {}", s.grid_type.join(" | "));
    }
    Ok(())
}
