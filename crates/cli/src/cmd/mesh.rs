//! `l0flow mesh ANIM -o DIR`: one closed surface mesh per frame (OBJ or PLY), named
//! `mesh_####.obj` like the frames, in Blender's axes (z up) and default 2 m domain, for
//! Blender's and Houdini's file-sequence importers.

use std::path::PathBuf;

use clap::Args;

use super::interpolate::{write_meshes, Format};
use super::{ensure_dir, LoadArgs};
use crate::output::Verbosity;

#[derive(Debug, Args)]
pub struct MeshArgs {
    /// Animation (folder of frames, Blender cache folder, .npy or .npz).
    pub anim: PathBuf,
    /// Output folder (created).
    #[arg(short, long)]
    pub output: PathBuf,
    /// obj or ply.
    #[arg(long, value_enum, default_value_t = Format::Obj)]
    pub format: Format,
    #[command(flatten)]
    pub load: LoadArgs,
}

pub fn run(a: MeshArgs, v: Verbosity) -> anyhow::Result<()> {
    let ext = a
        .format
        .mesh_ext()
        .ok_or_else(|| anyhow::anyhow!("--format must be obj or ply for meshes"))?;
    let anim = a.load.load(&a.anim)?;
    ensure_dir(&a.output)?;
    let first = if anim.source.folder.is_some() {
        anim.source.first_frame
    } else {
        1
    };
    let written = write_meshes(&a.output, ext, &anim.field, first)?;
    if v != Verbosity::Quiet {
        println!("{} meshes in {}", written.len(), a.output.display());
    }
    Ok(())
}
