//! `l0flow resample ANIM --grid XxYxZxT -o DIR`: an animation on another grid, written
//! frame by frame as `phi_####.uni` (a box filter where an axis shrinks, linear where it
//! grows, level-set values rescaled to the new cells). For previews of a heavy cache, or
//! to make a cache of another resolution of the same domain.

use std::path::PathBuf;

use clap::Args;
use l0flow_core::io::uni;
use l0flow_core::{resolution, Dims};

use super::{ensure_dir, LoadArgs};
use crate::output::Verbosity;

#[derive(Debug, Args)]
pub struct ResampleArgs {
    /// Animation (folder of phi_####.uni, Blender cache folder, .npy or .npz).
    pub anim: PathBuf,
    /// The new grid, XxYxZxT.
    #[arg(long, value_name = "XxYxZxT", value_parser = resolution::parse_grid)]
    pub grid: Dims,
    /// Output folder for phi_####.uni (created).
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub load: LoadArgs,
}

pub fn run(a: ResampleArgs, v: Verbosity) -> anyhow::Result<()> {
    let mut r = a.load.reader(&a.anim)?;
    ensure_dir(&a.output)?;
    let first = if r.source.folder.is_some() {
        r.source.first_frame
    } else {
        1
    };
    let g = a.grid;
    let mut written = 0;
    let bar = crate::output::frame_bar(g.nt as u64, "resample", v);
    resolution::resample_frames(&mut r, g, |t, f| {
        bar.inc(1);
        let p = a.output.join(format!("phi_{:04}.uni", first as usize + t));
        uni::write(&p, [g.nx, g.ny, g.nz], &f)?;
        written += 1;
        Ok(())
    })?;
    bar.finish_and_clear();
    if v != Verbosity::Quiet {
        println!(
            "{} ({}) -> {} ({g}): {written} frames",
            a.anim.display(),
            r.dims(),
            a.output.display()
        );
    }
    Ok(())
}
