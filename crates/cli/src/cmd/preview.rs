//! `l0flow preview ANIM... -o sheet.png`: a contact sheet, one row per animation.

use std::path::PathBuf;

use clap::Args;
use l0flow_core::io::preview::{contact_sheet, SheetOptions, View};

use super::LoadArgs;

#[derive(Debug, Args)]
pub struct PreviewArgs {
    /// Animations, one row each (same size).
    #[arg(required = true)]
    pub anims: Vec<PathBuf>,
    /// Output PNG.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Frames per row (evenly spaced).
    #[arg(long, default_value_t = 6)]
    pub columns: usize,
    /// Pixels per cell.
    #[arg(long, default_value_t = 4)]
    pub scale: usize,
    /// Show the mid-y slice instead of the silhouette (minimum over y).
    #[arg(long)]
    pub slice: bool,
    #[command(flatten)]
    pub load: LoadArgs,
}

pub fn run(a: PreviewArgs) -> anyhow::Result<()> {
    let anims = a
        .anims
        .iter()
        .map(|p| a.load.load(p))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let d = anims[0].field.dims();
    if let Some((p, x)) = a
        .anims
        .iter()
        .zip(&anims)
        .find(|(_, x)| x.field.dims() != d)
    {
        anyhow::bail!(
            "{}: is {} but {} is {}",
            p.display(),
            x.field.dims(),
            a.anims[0].display(),
            d
        );
    }
    let names: Vec<String> = a.anims.iter().map(|p| p.display().to_string()).collect();
    let rows: Vec<(&str, &l0flow_core::Field4)> = names
        .iter()
        .map(|s| s.as_str())
        .zip(anims.iter().map(|x| &x.field))
        .collect();
    let opt = SheetOptions {
        columns: a.columns,
        scale: a.scale,
        view: if a.slice {
            View::MidSlice
        } else {
            View::Silhouette
        },
    };
    contact_sheet(&a.output, &rows, &opt)?;
    println!("wrote {}", a.output.display());
    Ok(())
}
