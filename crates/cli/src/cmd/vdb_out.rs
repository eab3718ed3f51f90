//! `--format vdb` for `interpolate` and `resample`: the options and the file names.
//!
//! - `--vdb-layout dense` (default): Blender's liquid cache, `data/fluid_data_####.vdb`
//!   with the float grid `phi` in cells, so a domain baked with *Format: OpenVDB, Is
//!   Resumable* meshes the in-between once its `data/` files are replaced.
//! - `--vdb-layout sparse`: `surface.####.vdb` (or the input's grid name), a narrow-band
//!   level set in world units, for Houdini and OpenVDB tools.
//!
//! The voxel size and placement come from the input when it was OpenVDB (a Blender cache
//! keeps its transform and metadata), else from Blender's default 2 m domain, and
//! `--cell-size`/`--origin` override both.

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use l0flow_core::io::vdb::{self, VdbCompression, VdbLayout, VdbWriteOptions};
use l0flow_core::io::VdbSpace;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Layout {
    /// Blender's liquid cache: data/fluid_data_####.vdb, grid phi in cells, all voxels active.
    Dense,
    /// A narrow-band level set in world units (Houdini, OpenVDB): NAME.####.vdb.
    Sparse,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Compression {
    /// blosc (LZ4), Blender's and OpenVDB's default.
    Blosc,
    /// zlib.
    Zip,
    /// Uncompressed.
    None,
}

/// The OpenVDB output options (used with `--format vdb`).
#[derive(Debug, Clone, Args)]
pub struct VdbOutArgs {
    /// With --format vdb: dense (Blender's cache) or sparse (narrow band, world units).
    #[arg(long, value_enum, default_value_t = Layout::Dense)]
    pub vdb_layout: Layout,
    /// With --format vdb: store half floats (Blender's default "Data Depth: Half").
    #[arg(long)]
    pub vdb_half: bool,
    /// With --format vdb: compression of the values.
    #[arg(long, value_enum, default_value_t = Compression::Blosc)]
    pub vdb_compression: Compression,
    /// With --format vdb: edge of one voxel in world units (default: the input's, or
    /// Blender's 2 m domain over the longest axis).
    #[arg(long, value_name = "SIZE")]
    pub cell_size: Option<f64>,
    /// With --format vdb: the domain's low corner X,Y,Z in world units (default: the
    /// input's placement, or a domain centred at the origin; Blender's layout has none).
    #[arg(
        long,
        value_name = "X,Y,Z",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub origin: Option<Vec<f64>>,
}

impl Default for VdbOutArgs {
    /// The options with no `--vdb-*` flag given (the defaults stay with the flags).
    fn default() -> Self {
        #[derive(clap::Parser)]
        struct Line {
            #[command(flatten)]
            vdb: VdbOutArgs,
        }
        <Line as clap::Parser>::parse_from(["vdb"]).vdb
    }
}

impl VdbOutArgs {
    /// The writer's options for frames of `dims` cells made from an input placed at
    /// `source` (None: not OpenVDB), whose cells are `grow` times smaller than the output's
    /// (1 for an in-between; the input/output ratio for a resample).
    pub fn options(
        &self,
        source: Option<&VdbSpace>,
        dims: [usize; 3],
        grow: f64,
    ) -> anyhow::Result<VdbWriteOptions> {
        let sparse = self.vdb_layout == Layout::Sparse;
        let mut o = if sparse {
            VdbWriteOptions::sparse(dims)
        } else {
            VdbWriteOptions::blender(dims)
        };
        o.half = self.vdb_half;
        o.compression = match self.vdb_compression {
            Compression::Blosc => VdbCompression::Blosc,
            Compression::Zip => VdbCompression::Zip,
            Compression::None => VdbCompression::None,
        };
        if let Some(s) = source {
            o.voxel_size = s.voxel_size * grow;
            if sparse {
                if !s.mantaflow {
                    o.grid = s.grid.clone();
                }
                // The same domain: its low corner stays where it was.
                let low = [0, 1, 2]
                    .map(|k| s.translation[k] + s.voxel_size * (s.index_origin[k] as f64 - 0.5));
                if grow == 1.0 {
                    o.translation = s.translation;
                    o.index_origin = s.index_origin;
                } else {
                    o.translation = low.map(|l| l + 0.5 * o.voxel_size);
                    o.index_origin = [0; 3];
                }
            }
        }
        if let Some(c) = self.cell_size {
            anyhow::ensure!(c > 0.0 && c.is_finite(), "--cell-size {c} must be positive");
            o.voxel_size = c;
            if sparse {
                o.translation = [0, 1, 2].map(|k| -0.5 * dims[k] as f64 * c + 0.5 * c);
                o.index_origin = [0; 3];
            }
        }
        if let Some(org) = &self.origin {
            anyhow::ensure!(
                org.len() == 3 && org.iter().all(|v| v.is_finite()),
                "--origin takes three numbers, X,Y,Z"
            );
            o.translation = [0, 1, 2].map(|k| org[k] + 0.5 * o.voxel_size);
            o.index_origin = [0; 3];
        }
        Ok(o)
    }
}

/// The folder of one α's frames under `alpha_dir` (`OUT/alpha_0.50`): Blender's `data/`
/// for the dense layout, `alpha_dir` itself for the sparse one.
pub fn alpha_frames_dir(alpha_dir: &Path, opts: &VdbWriteOptions) -> PathBuf {
    match opts.layout {
        VdbLayout::Blender => alpha_dir.join("data"),
        VdbLayout::Sparse => alpha_dir.to_path_buf(),
    }
}

/// The file of frame `number` in `dir`: Blender's `fluid_data_####.vdb`, or Houdini's
/// `name.####.vdb`.
pub fn frame_path(dir: &Path, opts: &VdbWriteOptions, number: usize) -> PathBuf {
    match opts.layout {
        VdbLayout::Blender => dir.join(format!("fluid_data_{number:04}.vdb")),
        VdbLayout::Sparse => dir.join(format!("{}.{number:04}.vdb", opts.grid)),
    }
}

/// Writes frame `number` (`dims` cells) into `dir`.
pub fn write_frame(
    dir: &Path,
    opts: &VdbWriteOptions,
    number: usize,
    dims: [usize; 3],
    values: &[f32],
) -> l0flow_core::Result<PathBuf> {
    let p = frame_path(dir, opts, number);
    vdb::write(&p, dims, values, opts)?;
    Ok(p)
}
