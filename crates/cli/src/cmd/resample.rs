//! `l0flow resample ANIM --grid XxYxZxT -o DIR`: an animation on another grid, written
//! frame by frame as `phi_####.uni` (a box filter where an axis shrinks, linear where it
//! grows, level-set values rescaled to the new cells). For previews of a heavy cache, or
//! to make a cache of another resolution of the same domain. `--format vdb` writes
//! OpenVDB instead (see `vdb_out`), the voxel size scaled with the grid.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use l0flow_core::io::uni;
use l0flow_core::{resolution, Dims};

use super::vdb_out::{self, VdbOutArgs};
use super::{ensure_dir, LoadArgs};
use crate::output::Verbosity;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// phi_####.uni (mantaflow, Blender's UNI cache).
    Uni,
    /// OpenVDB: fluid_data_####.vdb (Blender), or NAME.####.vdb with --vdb-layout sparse.
    Vdb,
}

#[derive(Debug, Args)]
pub struct ResampleArgs {
    /// Animation (folder of phi_####.uni, Blender cache folder, .npy or .npz).
    pub anim: PathBuf,
    /// The new grid, XxYxZxT.
    #[arg(long, value_name = "XxYxZxT", value_parser = resolution::parse_grid)]
    pub grid: Dims,
    /// Output folder for the frames (created).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Uni)]
    pub format: Format,
    #[command(flatten)]
    pub vdb: VdbOutArgs,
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
    let from = r.dims();
    let vdb_opts = match a.format {
        Format::Uni => None,
        Format::Vdb => {
            // A level set in cells needs cubic cells: one scale on all axes.
            let grow = [(from.nx, g.nx), (from.ny, g.ny), (from.nz, g.nz)]
                .map(|(f, t)| f as f64 / t as f64);
            anyhow::ensure!(
                grow.iter().all(|s| (s / grow[0] - 1.0).abs() < 1e-9),
                "--format vdb needs cubic cells: {from} -> {g} scales the axes by {:.4}, {:.4}, {:.4}",
                grow[0],
                grow[1],
                grow[2]
            );
            Some(
                a.vdb
                    .options(r.source.vdb.as_ref(), [g.nx, g.ny, g.nz], grow[0])?,
            )
        }
    };
    let mut written = 0;
    let bar = crate::output::frame_bar(g.nt as u64, "resample", v);
    resolution::resample_frames(&mut r, g, |t, f| {
        bar.inc(1);
        let number = first as usize + t;
        match &vdb_opts {
            Some(o) => {
                vdb_out::write_frame(&a.output, o, number, [g.nx, g.ny, g.nz], &f)?;
            }
            None => {
                let p = a.output.join(format!("phi_{number:04}.uni"));
                uni::write(&p, [g.nx, g.ny, g.nz], &f)?;
            }
        }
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
