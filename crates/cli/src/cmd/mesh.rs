//! `l0flow mesh ANIM -o DIR`: one closed surface mesh per frame (OBJ or PLY), named
//! `mesh_####.obj` like the frames, in Blender's axes (z up) and default 2 m domain, for
//! Blender's and Houdini's file-sequence importers.

use std::path::PathBuf;

use clap::Args;
use l0flow_core::io::mesh;

use super::results::{write_meshes, Format};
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
    /// Edge of one cell in scene units (default: Blender's 2 m domain over the longest
    /// axis, i.e. 2 / cells).
    #[arg(long, value_name = "SIZE")]
    pub cell_size: Option<f32>,
    /// The domain's low corner X,Y,Z (default: the domain centred at the origin).
    #[arg(long, value_name = "X,Y,Z", value_delimiter = ',')]
    pub origin: Option<Vec<f32>>,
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
    let d = anim.field.dims();
    let mut at = mesh::Placement::blender_default([d.nx, d.ny, d.nz]);
    if let Some(c) = a.cell_size {
        anyhow::ensure!(c > 0.0 && c.is_finite(), "--cell-size {c} must be positive");
        at = mesh::Placement {
            origin: [0, 1, 2].map(|k| -0.5 * [d.nx, d.ny, d.nz][k] as f32 * c),
            cell: c,
        };
    }
    if let Some(o) = &a.origin {
        anyhow::ensure!(o.len() == 3, "--origin takes three numbers, X,Y,Z");
        at.origin = [o[0], o[1], o[2]];
    }
    let written = write_meshes(&a.output, ext, &anim.field, first, at)?;
    if v != Verbosity::Quiet {
        println!("{} meshes in {}", written.len(), a.output.display());
    }
    Ok(())
}
