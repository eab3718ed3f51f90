//! `l0flow preview ANIM... -o sheet.png`: a contact sheet, one row per animation.

use std::path::PathBuf;

use clap::Args;
use l0flow_core::io::preview::{self, contact_sheet, SheetOptions, View};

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
    /// Also write float OpenEXR slices (mid-y, x–z, z up; channel phi) of the sheet's
    /// frames into this folder: ROW_NAME_####.exr.
    #[arg(long, value_name = "DIR")]
    pub exr: Option<PathBuf>,
    /// With --exr: add the deformation of this flow file (channels u.x, u.y, u.z, u.t,
    /// u.mag) to the first animation's slices.
    #[arg(long, value_name = "FLOW.npz", requires = "exr")]
    pub flow: Option<PathBuf>,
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
    if let Some(dir) = &a.exr {
        super::ensure_dir(dir)?;
        let flow = match &a.flow {
            Some(p) => Some(super::flows::load_flow(p, d)?),
            None => None,
        };
        let frames = preview::sheet_frames(d.nt, a.columns);
        let mut n = 0;
        for (k, (p, x)) in a.anims.iter().zip(&anims).enumerate() {
            let stem = p
                .file_name()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| format!("anim{k}"));
            let first = if x.source.folder.is_some() {
                x.source.first_frame
            } else {
                0
            };
            for &t in &frames {
                let path = dir.join(format!("{k}_{stem}_{:04}.exr", first as usize + t));
                let u = if k == 0 { flow.as_ref() } else { None };
                l0flow_core::io::exr::write_slice(&path, &x.field, t, u)?;
                n += 1;
            }
        }
        println!("wrote {n} OpenEXR slices in {}", dir.display());
    }
    Ok(())
}
