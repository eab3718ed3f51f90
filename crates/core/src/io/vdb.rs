//! OpenVDB level sets (`.vdb`): one frame per file, through the `vdb-rs` crate (a pure
//! Rust reader of OpenVDB's file format, blosc and zip included, float and half float).
//!
//! Two producers are handled:
//! - **Blender / mantaflow** (`fluid_data_####.vdb` in a liquid cache's `data/`, or files
//!   holding only its `phi`): the grid `phi` is stored densely (every voxel active), its
//!   values are in *cells* (mantaflow's convention), and the metadata
//!   `file_base_resolution` gives the domain; voxel (i, j, k) is cell (x, y, z), z up.
//! - **Other level sets** (Houdini's per-frame SDF VDBs, pyopenvdb, ...): a sparse narrow
//!   band in world units. Values are converted to cells by the (uniform) voxel size, the
//!   domain is the bounding box of the active voxels, and the voxels outside the band are
//!   filled with ± the band's width, the sign taken from the band around them.
//!
//! Why the sign is reconstructed: `vdb-rs` 0.6 reads inactive values as 0 (its own
//! "proper background value support" is a to-do), so the inside of a sparse level set
//! would read as "on the surface". Each connected region of inactive voxels is therefore
//! given the sign of the active voxels that bound it.

use std::collections::VecDeque;
use std::io::BufReader;
use std::path::Path;

use vdb_rs::{Map, MetadataValue, VdbLevel, VdbReader};

use crate::error::{Error, Result};

/// One frame read from a `.vdb` file: x fastest, then y, then z, values in cells.
#[derive(Clone, Debug)]
pub struct VdbFrame {
    /// Cells along x, y, z.
    pub dims: [usize; 3],
    /// Index-space position of cell (0, 0, 0).
    pub origin: [i32; 3],
    /// The level-set values in cells, `dims[0]·dims[1]·dims[2]` of them, x fastest.
    pub data: Vec<f32>,
    /// The grid read (`phi`, `surface`, ...).
    pub grid: String,
    /// Blender/mantaflow's dense layout (values were already in cells).
    pub mantaflow: bool,
    /// Stored as half floats.
    pub half: bool,
    /// Width of the narrow band in cells (the fill value outside it).
    pub band: f32,
}

/// The largest frame accepted (cells): 1024³.
const MAX_FRAME_CELLS: u64 = 1 << 30;

/// Reads the level set of one `.vdb` file.
pub fn read(path: &Path) -> Result<VdbFrame> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    guarded(path, || decode(path, BufReader::new(file)))
}

/// Decodes the bytes of a `.vdb` file; `path` only names it in errors (fuzzed: `fuzz/`).
pub fn decode_bytes(path: &Path, bytes: &[u8]) -> Result<VdbFrame> {
    guarded(path, || decode(path, std::io::Cursor::new(bytes)))
}

fn guarded(path: &Path, f: impl FnOnce() -> Result<VdbFrame>) -> Result<VdbFrame> {
    // vdb-rs asserts on some malformed input: a panic there is a bad file, not a crash.
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|_| {
        Err(Error::file(
            path,
            "the OpenVDB reader failed on this file (corrupt, or a layout vdb-rs does not support)",
        ))
    })
}

fn choose_grid(path: &Path, names: &[String]) -> Result<String> {
    for want in ["phi", "surface", "sdf", "density"] {
        if names.iter().any(|n| n == want) {
            return Ok(want.to_string());
        }
    }
    if names.len() == 1 {
        return Ok(names[0].clone());
    }
    let mut sorted = names.to_vec();
    sorted.sort();
    Err(Error::file(
        path,
        format!(
            "no level-set grid named phi or surface (the file holds: {})",
            sorted.join(", ")
        ),
    ))
}

fn decode<R: std::io::Read + std::io::Seek>(path: &Path, input: R) -> Result<VdbFrame> {
    let bad = |p: String| Error::file(path, p);
    let mut reader = VdbReader::new(input).map_err(|e| {
        bad(format!(
            "not a readable OpenVDB file ({e}; truncated or corrupt?)"
        ))
    })?;
    let name = choose_grid(path, &reader.available_grids())?;
    let grid = reader.read_grid::<f32>(&name).map_err(|e| {
        bad(format!(
            "cannot read grid {name} ({e}; truncated or corrupt?)"
        ))
    })?;
    let ty = &grid.descriptor.grid_type;
    if !ty.starts_with("Tree_float_") {
        return Err(bad(format!("grid {name} is a {ty}, not a float level set")));
    }
    let half = ty.ends_with("HalfFloat");
    let meta = &grid.descriptor.meta_data.0;
    let base = match meta.get("file_base_resolution") {
        Some(MetadataValue::Vec3i(v)) => Some([v.x, v.y, v.z]),
        _ => None,
    };
    // vdb-rs reads the scale maps only (and refuses files with other transforms).
    let voxel = match &grid.transform {
        Map::UniformScaleMap { voxel_size, .. } | Map::ScaleTranslateMap { voxel_size, .. } => {
            [voxel_size.x, voxel_size.y, voxel_size.z]
        }
    };
    // Mantaflow stores phi in cells; other producers in world units.
    let scale = if base.is_some() {
        1.0
    } else {
        if (voxel[0] - voxel[1]).abs() > 1e-6 * voxel[0]
            || (voxel[0] - voxel[2]).abs() > 1e-6 * voxel[0]
        {
            return Err(bad(format!(
                "voxels are {}x{}x{}: a level set in cells needs cubic voxels",
                voxel[0], voxel[1], voxel[2]
            )));
        }
        if voxel[0].is_nan() || voxel[0] <= 0.0 {
            return Err(bad(format!("voxel size {} is not positive", voxel[0])));
        }
        (1.0 / voxel[0]) as f32
    };
    let items: Vec<([i32; 3], i32, f32)> = grid
        .iter()
        .map(|(p, v, level)| {
            let size = match level {
                VdbLevel::Voxel => 1,
                VdbLevel::Node3 => 8,
                VdbLevel::Node4 => 128,
            };
            ([p.x as i32, p.y as i32, p.z as i32], size, v * scale)
        })
        .collect();
    let (origin, dims) = match base {
        Some(b) => {
            if b.iter().any(|&n| n < 1) {
                return Err(bad(format!(
                    "file_base_resolution {b:?} is not a grid size"
                )));
            }
            ([0, 0, 0], [b[0] as usize, b[1] as usize, b[2] as usize])
        }
        None => {
            if items.is_empty() {
                return Err(bad(format!("grid {name} has no active voxels")));
            }
            let mut lo = [i32::MAX; 3];
            let mut hi = [i32::MIN; 3];
            for (p, s, _) in &items {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k] + s - 1);
                }
            }
            (lo, [0, 1, 2].map(|k| (hi[k] - lo[k] + 1) as usize))
        }
    };
    let cells = dims.iter().map(|&n| n as u64).product::<u64>();
    if cells > MAX_FRAME_CELLS {
        return Err(bad(format!(
            "grid {name} spans {}x{}x{} cells, more than l0flow reads in one frame",
            dims[0], dims[1], dims[2]
        )));
    }
    let mut data = vec![f32::NAN; cells as usize];
    let mut band = 0.0f32;
    for (p, s, v) in &items {
        band = band.max(v.abs());
        let (a, b): (Vec<i32>, Vec<i32>) = (0..3)
            .map(|k| {
                let a = (p[k] - origin[k]).max(0);
                let b = (p[k] - origin[k] + s).min(dims[k] as i32);
                (a, b)
            })
            .unzip();
        for z in a[2]..b[2] {
            for y in a[1]..b[1] {
                let row = (z as usize * dims[1] + y as usize) * dims[0];
                for x in a[0]..b[0] {
                    data[row + x as usize] = *v;
                }
            }
        }
    }
    let band = band.max(1.0);
    fill_inactive(&mut data, dims, band);
    Ok(VdbFrame {
        dims,
        origin,
        data,
        grid: name,
        mantaflow: base.is_some(),
        half,
        band,
    })
}

/// Gives every connected region of unset (NaN) cells the sign of the set cells around it
/// (the majority, ties outside) and the magnitude `band`.
fn fill_inactive(data: &mut [f32], dims: [usize; 3], band: f32) {
    let (nx, ny, nz) = (dims[0], dims[1], dims[2]);
    let mut region = vec![u32::MAX; data.len()];
    let mut queue = VecDeque::new();
    let mut members = Vec::new();
    for seed in 0..data.len() {
        if !data[seed].is_nan() || region[seed] != u32::MAX {
            continue;
        }
        let (mut inside, mut outside) = (0usize, 0usize);
        region[seed] = seed as u32;
        queue.push_back(seed);
        members.clear();
        while let Some(i) = queue.pop_front() {
            members.push(i);
            let (x, y, z) = (i % nx, (i / nx) % ny, i / (nx * ny));
            let mut visit = |j: usize| {
                let v = data[j];
                if v.is_nan() {
                    if region[j] == u32::MAX {
                        region[j] = seed as u32;
                        queue.push_back(j);
                    }
                } else if v < 0.0 {
                    inside += 1;
                } else {
                    outside += 1;
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < nx {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - nx);
            }
            if y + 1 < ny {
                visit(i + nx);
            }
            if z > 0 {
                visit(i - nx * ny);
            }
            if z + 1 < nz {
                visit(i + nx * ny);
            }
        }
        let v = if inside > outside { -band } else { band };
        for &i in &members {
            data[i] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inactive_regions_take_the_sign_of_their_band() {
        // A 1D-ish shell: inside region bounded by negative values, outside by positive.
        let dims = [7, 1, 1];
        let n = f32::NAN;
        let mut d = vec![n, 0.5, -0.5, n, -0.5, 0.5, n];
        fill_inactive(&mut d, dims, 3.0);
        assert_eq!(d, vec![3.0, 0.5, -0.5, -3.0, -0.5, 0.5, 3.0]);
    }
}
