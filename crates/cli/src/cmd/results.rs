//! Writing in-between animations (`interpolate`, `demo`, `mesh`): the output formats and
//! the files of one α.

use std::path::{Path, PathBuf};

use clap::ValueEnum;
use l0flow_core::io::{anim, mesh, npy};
use l0flow_core::Field4;

use super::vdb_out;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// One phi_####.uni per frame, in a Blender cache layout: OUT/alpha_0.50/data/.
    Uni,
    /// One (T, Z, Y, X) float32 array per α: OUT/alpha_0.50.npy.
    Npy,
    /// One closed surface mesh per frame (Wavefront OBJ): OUT/alpha_0.50/mesh_####.obj,
    /// in Blender's axes and default 2 m domain.
    Obj,
    /// The same as binary PLY: OUT/alpha_0.50/mesh_####.ply.
    Ply,
    /// One OpenVDB level set per frame: Blender's OUT/alpha_0.50/data/fluid_data_####.vdb,
    /// or with --vdb-layout sparse OUT/alpha_0.50/surface.####.vdb (see --vdb-*).
    Vdb,
}

impl Format {
    /// The mesh file extension, for the mesh formats.
    pub fn mesh_ext(self) -> Option<&'static str> {
        match self {
            Format::Obj => Some("obj"),
            Format::Ply => Some("ply"),
            _ => None,
        }
    }
}

/// Writes the mesh of one frame (`dims` cells) as `dir/mesh_####.ext`, placed by `at`
/// (default: Blender's default domain).
pub fn write_mesh_frame(
    dir: &Path,
    ext: &str,
    frame_number: usize,
    dims: [usize; 3],
    values: &[f32],
    at: Option<mesh::Placement>,
) -> l0flow_core::Result<PathBuf> {
    let at = at.unwrap_or_else(|| mesh::Placement::blender_default(dims));
    let m = mesh::surface_mesh(values, dims, at);
    let p = dir.join(format!("mesh_{frame_number:04}.{ext}"));
    if ext == "obj" {
        m.write_obj(&p)?;
    } else {
        m.write_ply(&p)?;
    }
    Ok(p)
}

/// The folder (uni) or file (npy) name of one α.
pub fn alpha_name(alpha: f32) -> String {
    format!("alpha_{alpha:.2}")
}

/// Writes one in-between animation; returns what was written.
pub fn write_result(
    out: &Path,
    format: Format,
    alpha: f32,
    field: &Field4,
    first_frame: u32,
) -> anyhow::Result<PathBuf> {
    let spin = crate::output::spinner(format!("writing {}", alpha_name(alpha)));
    let written = write_result_quietly(out, format, alpha, field, first_frame);
    spin.finish_and_clear();
    written
}

fn write_result_quietly(
    out: &Path,
    format: Format,
    alpha: f32,
    field: &Field4,
    first_frame: u32,
) -> anyhow::Result<PathBuf> {
    Ok(match format {
        Format::Uni => {
            let dir = out.join(alpha_name(alpha)).join("data");
            anim::write_uni_sequence(&dir, field, first_frame)?;
            dir
        }
        Format::Npy => {
            let p = out.join(format!("{}.npy", alpha_name(alpha)));
            npy::write_field(&p, field)?;
            p
        }
        Format::Vdb => {
            let d = field.dims();
            let opts = l0flow_core::io::vdb::VdbWriteOptions::blender([d.nx, d.ny, d.nz]);
            write_vdb_sequence(&out.join(alpha_name(alpha)), field, first_frame, &opts)?
        }
        Format::Obj | Format::Ply => {
            let dir = out.join(alpha_name(alpha));
            std::fs::create_dir_all(&dir).map_err(|e| l0flow_core::Error::io(&dir, e))?;
            let at = mesh::Placement::blender_default([
                field.dims().nx,
                field.dims().ny,
                field.dims().nz,
            ]);
            write_meshes(&dir, format.mesh_ext().unwrap(), field, first_frame, at)?;
            dir
        }
    })
}

/// Writes one `.vdb` per frame of `field` (frames numbered from `first`) under
/// `alpha_dir`, in parallel; returns the folder of the frames.
pub fn write_vdb_sequence(
    alpha_dir: &Path,
    field: &Field4,
    first: u32,
    opts: &l0flow_core::io::vdb::VdbWriteOptions,
) -> anyhow::Result<PathBuf> {
    use rayon::prelude::*;
    let dir = vdb_out::alpha_frames_dir(alpha_dir, opts);
    std::fs::create_dir_all(&dir).map_err(|e| l0flow_core::Error::io(&dir, e))?;
    let d = field.dims();
    (0..d.nt)
        .into_par_iter()
        .map(|t| {
            let n = first as usize + t;
            vdb_out::write_frame(&dir, opts, n, [d.nx, d.ny, d.nz], field.frame(t))
        })
        .collect::<l0flow_core::Result<Vec<_>>>()?;
    Ok(dir)
}

/// Writes one mesh per frame of `field` into `dir` (frames numbered from `first`), in
/// parallel.
pub fn write_meshes(
    dir: &Path,
    ext: &str,
    field: &Field4,
    first: u32,
    at: mesh::Placement,
) -> anyhow::Result<Vec<PathBuf>> {
    use rayon::prelude::*;
    let d = field.dims();
    Ok((0..d.nt)
        .into_par_iter()
        .map(|t| {
            write_mesh_frame(
                dir,
                ext,
                first as usize + t,
                [d.nx, d.ny, d.nz],
                field.frame(t),
                Some(at),
            )
        })
        .collect::<l0flow_core::Result<Vec<_>>>()?)
}
