//! Animation arguments: a folder of per-frame grids or one 4D array file → a [`Field4`].
//!
//! Accepted forms (the CLI's `<ANIM>`):
//! - a folder of `phi_####.uni` frames (Blender's UNI liquid cache `data/` folder), or the
//!   cache folder that holds `data/`; frames sorted by number and required to be
//!   consecutive;
//! - a `.npy` file, or a `.npz` with an array `phi` (or a single array), float32
//!   `(T, Z, Y, X)`.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::field::{Dims, Field4};

use super::{npy, uni};

/// An inclusive range of frame numbers, `FIRST..LAST` on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FrameRange {
    /// The first frame kept.
    pub first: u32,
    /// The last frame kept (inclusive, `>= first`).
    pub last: u32,
}

impl std::str::FromStr for FrameRange {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let (a, b) = s
            .split_once("..")
            .ok_or_else(|| format!("frame range {s:?} is not FIRST..LAST (e.g. 1..32)"))?;
        let p = |v: &str| {
            v.trim()
                .trim_start_matches('=')
                .parse::<u32>()
                .map_err(|_| format!("bad frame number {v:?} in {s:?}"))
        };
        let (first, last) = (p(a)?, p(b)?);
        if last < first {
            return Err(format!("frame range {s:?} is empty (LAST < FIRST)"));
        }
        Ok(FrameRange { first, last })
    }
}

/// How to load an animation.
#[derive(Clone, Copy, Debug, Default)]
pub struct LoadOptions {
    /// Keep only these frames (frame numbers for sequences, 0-based indices for arrays).
    pub frames: Option<FrameRange>,
    /// Replace NaN/±Inf by the largest/smallest finite value instead of failing.
    pub sanitize: bool,
}

/// Where an animation came from, for `l0flow info` and the reports.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AnimSource {
    /// The path the user gave.
    pub path: PathBuf,
    /// e.g. `mantaflow .uni (MNT3)` or `NumPy .npy`.
    pub format: String,
    /// The folder the frames were read from (for sequences).
    pub folder: Option<PathBuf>,
    /// Frame number of the first frame (sequences), or its 0-based array index.
    pub first_frame: u32,
    /// Frame number of the last frame (sequences), or its 0-based array index.
    pub last_frame: u32,
    /// mantaflow gridType names of the first frame (sequences).
    pub grid_type: Vec<String>,
    /// Non-finite values replaced by `--sanitize`.
    pub sanitized: usize,
    /// Where an OpenVDB input sat in the world, so that OpenVDB output can sit there too.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vdb: Option<VdbSpace>,
}

/// The placement of an OpenVDB input: what its frames' transform and grid were.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct VdbSpace {
    /// The grid read (`phi`, `surface`, ...).
    pub grid: String,
    /// Blender/mantaflow's dense layout (values in cells).
    pub mantaflow: bool,
    /// Stored as half floats.
    pub half: bool,
    /// Edge of a voxel in world units.
    pub voxel_size: f64,
    /// World position of index (0, 0, 0).
    pub translation: [f64; 3],
    /// Index of the animation's cell (0, 0, 0) (a sparse sequence's frames are placed in
    /// the union of their boxes; this is its low corner).
    pub index_origin: [i32; 3],
    /// Width of the narrow band in cells.
    pub band: f32,
}

/// A loaded animation: the 4D level set and where it came from.
#[derive(Clone, Debug)]
pub struct Animation {
    /// The level set ψ in cells (negative inside the liquid), one frame per t.
    pub field: Field4,
    /// The file or folder it was read from and how.
    pub source: AnimSource,
}

/// Frame files `prefix_####.ext` in `dir`, sorted by number.
pub fn list_frames(dir: &Path, prefix: &str, ext: &str) -> Result<Vec<(u32, PathBuf)>> {
    list_frames_sep(dir, prefix, '_', ext)
}

/// Frame files `prefix{sep}####.ext` in `dir`, sorted by number.
fn list_frames_sep(dir: &Path, prefix: &str, sep: char, ext: &str) -> Result<Vec<(u32, PathBuf)>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut out = Vec::new();
    for entry in rd {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let Some(rest) = name.strip_prefix(prefix).and_then(|r| r.strip_prefix(sep)) else {
            continue;
        };
        let Some(num) = rest.strip_suffix(ext) else {
            continue;
        };
        if num.is_empty() || !num.bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        if let Ok(n) = num.parse::<u32>() {
            out.push((n, entry.path()));
        }
    }
    out.sort();
    Ok(out)
}

/// Frame files of a sequence, `(frame number, path)`, sorted by number.
type Frames = Vec<(u32, PathBuf)>;

/// How the frame files of a sequence are named: `{prefix}{sep}####{ext}`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FramePattern {
    /// The name before the separator, e.g. `phi` or `fluid_data`.
    pub prefix: String,
    /// The character between prefix and number: `_` or `.`.
    pub sep: char,
    /// The extension with its dot, e.g. `.uni` or `.vdb`.
    pub ext: String,
}

impl FramePattern {
    fn new(prefix: &str, sep: char, ext: &str) -> Self {
        FramePattern {
            prefix: prefix.into(),
            sep,
            ext: ext.into(),
        }
    }

    /// The file name of frame `n`.
    pub fn name(&self, n: u32) -> String {
        format!("{}{}{n:04}{}", self.prefix, self.sep, self.ext)
    }
}

/// The most common `stem{sep}####.vdb` pattern in `dir` (Houdini writes `name.0001.vdb`).
fn vdb_pattern(dir: &Path) -> Result<Option<FramePattern>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut counts: std::collections::HashMap<(String, char), usize> = Default::default();
    for entry in rd {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(stem) = name.strip_suffix(".vdb") else {
            continue;
        };
        let digits = stem
            .bytes()
            .rev()
            .take_while(|b| b.is_ascii_digit())
            .count();
        if digits == 0 || digits == stem.len() {
            continue;
        }
        let (head, _) = stem.split_at(stem.len() - digits);
        let Some(sep) = head.chars().last().filter(|c| *c == '_' || *c == '.') else {
            continue;
        };
        *counts
            .entry((head[..head.len() - 1].to_string(), sep))
            .or_default() += 1;
    }
    Ok(counts
        .into_iter()
        .max_by(|a, b| a.1.cmp(&b.1).then_with(|| b.0.cmp(&a.0)))
        .map(|((prefix, sep), _)| FramePattern::new(&prefix, sep, ".vdb")))
}

/// The frames of a folder: mantaflow `.uni` (`phi_####.uni`), or OpenVDB — `phi_####.vdb`,
/// Blender's `fluid_data_####.vdb`, or any `name_####.vdb` / `name.####.vdb`.
fn frames_in(dir: &Path) -> Result<Option<(FramePattern, Frames)>> {
    for pat in [
        FramePattern::new("phi", '_', ".uni"),
        FramePattern::new("phi", '_', ".vdb"),
        FramePattern::new("fluid_data", '_', ".vdb"),
    ] {
        let f = list_frames_sep(dir, &pat.prefix, pat.sep, &pat.ext)?;
        if !f.is_empty() {
            return Ok(Some((pat, f)));
        }
    }
    if let Some(pat) = vdb_pattern(dir)? {
        let f = list_frames_sep(dir, &pat.prefix, pat.sep, &pat.ext)?;
        return Ok(Some((pat, f)));
    }
    Ok(None)
}

/// The folder holding the frames: `path` itself, or `path/data` for a Blender cache folder.
fn frame_folder(path: &Path) -> Result<(PathBuf, FramePattern, Frames)> {
    if let Some((pat, f)) = frames_in(path)? {
        return Ok((path.to_path_buf(), pat, f));
    }
    let data = path.join("data");
    if data.is_dir() {
        if let Some((pat, f)) = frames_in(&data)? {
            return Ok((data, pat, f));
        }
    }
    Err(Error::file(
        path,
        "no phi_####.uni or .vdb frames here or in data/ (expected a Blender/mantaflow liquid \
         cache, or a folder of per-frame level sets)",
    ))
}

/// One frame of a sequence, whatever its format: x fastest, values in cells.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Cells along x, y, z.
    pub dims: [usize; 3],
    /// Index-space position of cell (0, 0, 0) (non-zero for sparse VDB level sets).
    pub origin: [i32; 3],
    /// The level-set values in cells, `dims[0]·dims[1]·dims[2]` of them, x fastest.
    pub data: Vec<f32>,
    /// e.g. `mantaflow .uni (MNT3)`, `OpenVDB (grid phi, half float)`.
    pub format: String,
    /// mantaflow gridType names (`.uni`), or `level set` for `.vdb`.
    pub grid_type: Vec<String>,
    /// A sparse level set whose box follows the liquid (frames are embedded in the union
    /// of their boxes, the outside filled with `+band`).
    pub sparse: bool,
    /// Width of the narrow band in cells (0 for `.uni`).
    pub band: f32,
    /// The frame's grid and transform (`.vdb`).
    pub vdb: Option<VdbSpace>,
}

/// Reads one frame file (`.uni` or `.vdb`).
pub fn read_frame(path: &Path) -> Result<Frame> {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("vdb"))
    {
        let v = super::vdb::read(path)?;
        return Ok(Frame {
            dims: v.dims,
            origin: v.origin,
            format: format!(
                "OpenVDB (grid {}, {}{})",
                v.grid,
                if v.half { "half float" } else { "float" },
                if v.mantaflow {
                    ", mantaflow"
                } else {
                    ", sparse, world units"
                }
            ),
            vdb: Some(VdbSpace {
                grid: v.grid.clone(),
                mantaflow: v.mantaflow,
                half: v.half,
                voxel_size: v.voxel_size,
                translation: v.translation,
                index_origin: v.origin,
                band: v.band,
            }),
            data: v.data,
            grid_type: vec!["level set".into()],
            sparse: !v.mantaflow,
            band: v.band,
        });
    }
    let g = uni::read(path)?;
    let h = &g.header;
    Ok(Frame {
        dims: [h.dim_x, h.dim_y, h.dim_z],
        origin: [0; 3],
        format: format!("mantaflow .uni ({})", h.magic),
        grid_type: h.grid_type_names().iter().map(|s| s.to_string()).collect(),
        data: g.data,
        sparse: false,
        band: 0.0,
        vdb: None,
    })
}

/// Frames of one grid: the same box for all, or — for sparse level sets — each embedded in
/// the union of their boxes. Other mismatches are an error naming the frame.
fn common_grid(frames: &[(u32, PathBuf)], read: Vec<Frame>) -> Result<(Dims, Vec<f32>, [i32; 3])> {
    let f0 = &read[0];
    let same = read
        .iter()
        .all(|f| f.dims == f0.dims && f.origin == f0.origin);
    if same {
        let dims = Dims::new(f0.dims[0], f0.dims[1], f0.dims[2], read.len());
        let mut data = Vec::with_capacity(dims.len());
        for f in &read {
            data.extend_from_slice(&f.data);
        }
        return Ok((dims, data, f0.origin));
    }
    if let Some(((_, p), f)) = frames
        .iter()
        .zip(&read)
        .find(|(_, f)| !(f.sparse && f0.sparse) && f.dims != f0.dims)
    {
        return Err(Error::file(
            p,
            format!(
                "frame is {}x{}x{} but the first frame ({}) is {}x{}x{}",
                f.dims[0],
                f.dims[1],
                f.dims[2],
                frames[0].1.display(),
                f0.dims[0],
                f0.dims[1],
                f0.dims[2]
            ),
        ));
    }
    let mut lo = [i32::MAX; 3];
    let mut hi = [i32::MIN; 3];
    for f in &read {
        for k in 0..3 {
            lo[k] = lo[k].min(f.origin[k]);
            hi[k] = hi[k].max(f.origin[k] + f.dims[k] as i32);
        }
    }
    let d3 = [0, 1, 2].map(|k| (hi[k] - lo[k]) as usize);
    let dims = Dims::new(d3[0], d3[1], d3[2], read.len());
    let band = read.iter().map(|f| f.band).fold(1.0f32, f32::max);
    let mut data = vec![band; dims.len()];
    for (t, f) in read.iter().enumerate() {
        let off = [0, 1, 2].map(|k| (f.origin[k] - lo[k]) as usize);
        for z in 0..f.dims[2] {
            for y in 0..f.dims[1] {
                let src = &f.data[(z * f.dims[1] + y) * f.dims[0]..][..f.dims[0]];
                let at = dims.idx(off[0], off[1] + y, off[2] + z, t);
                data[at..at + f.dims[0]].copy_from_slice(src);
            }
        }
    }
    Ok((dims, data, lo))
}

/// Loads an animation from a folder of frames or a `.npy`/`.npz` file.
///
/// ```
/// let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/droplets/A");
/// let anim = l0flow_core::io::load(path.as_ref(), Default::default())?;
/// // The bundled pair: 32³ cells × 32 frames.
/// assert_eq!(anim.field.dims(), l0flow_core::Dims::cube(32));
/// # Ok::<(), l0flow_core::Error>(())
/// ```
pub fn load(path: &Path, opts: LoadOptions) -> Result<Animation> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    let mut anim = if meta.is_dir() {
        load_sequence(path, opts.frames)?
    } else if npy::is_npy(path) || npy::is_npz(path) {
        load_array(path, opts.frames)?
    } else if path.extension().is_some_and(|e| e == "uni") {
        return Err(Error::file(
            path,
            "a single .uni frame is not an animation: pass the folder that holds phi_####.uni",
        ));
    } else {
        return Err(Error::file(
            path,
            "unknown animation format (expected a folder of phi_####.uni, a .npy or a .npz)",
        ));
    };
    let folder = anim
        .source
        .folder
        .clone()
        .unwrap_or_else(|| path.to_path_buf());
    anim.source.sanitized = check_finite(&mut anim.field, &folder, opts.sanitize)?;
    Ok(anim)
}

/// The folder and the numbered frame files of a sequence, restricted to `range`, checked
/// to be consecutive.
pub fn sequence_frames(
    path: &Path,
    range: Option<FrameRange>,
) -> Result<(PathBuf, Vec<(u32, PathBuf)>)> {
    let (folder, pat, mut frames) = frame_folder(path)?;
    if let Some(r) = range {
        frames.retain(|(n, _)| (r.first..=r.last).contains(n));
        if frames.is_empty() {
            return Err(Error::file(
                &folder,
                format!("no frames in {}..{}", r.first, r.last),
            ));
        }
        if frames[0].0 != r.first || frames.last().unwrap().0 != r.last {
            let missing = if frames[0].0 != r.first {
                r.first
            } else {
                r.last
            };
            return Err(Error::file(
                folder.join(pat.name(missing)),
                "frame requested by --frames is missing",
            ));
        }
    }
    for w in frames.windows(2) {
        if w[1].0 != w[0].0 + 1 {
            return Err(Error::file(
                folder.join(pat.name(w[0].0 + 1)),
                format!(
                    "missing frame: the sequence jumps from frame {} to {}",
                    w[0].0, w[1].0
                ),
            ));
        }
    }
    Ok((folder, frames))
}

fn load_sequence(path: &Path, range: Option<FrameRange>) -> Result<Animation> {
    let (folder, frames) = sequence_frames(path, range)?;
    let read: Vec<Frame> = frames
        .par_iter()
        .map(|(_, p)| read_frame(p))
        .collect::<Result<_>>()?;
    let (format, grid_type) = (read[0].format.clone(), read[0].grid_type.clone());
    let vdb = read[0].vdb.clone();
    let (dims, data, lo) = common_grid(&frames, read)?;
    let vdb = vdb.map(|v| VdbSpace {
        index_origin: lo,
        ..v
    });
    Ok(Animation {
        field: Field4::from_vec(dims, data)?,
        source: AnimSource {
            path: path.to_path_buf(),
            format,
            folder: Some(folder),
            first_frame: frames[0].0,
            last_frame: frames.last().unwrap().0,
            grid_type,
            sanitized: 0,
            vdb,
        },
    })
}

pub(crate) fn load_array(path: &Path, range: Option<FrameRange>) -> Result<Animation> {
    let mut field = npy::read_field(path)?;
    let nt = field.dims().nt as u32;
    let (first, last) = match range {
        Some(r) if r.last >= nt => {
            return Err(Error::file(
                path,
                format!(
                    "--frames {}..{} is outside the array's frames 0..{}",
                    r.first,
                    r.last,
                    nt - 1
                ),
            ))
        }
        Some(r) => (r.first, r.last),
        None => (0, nt - 1),
    };
    if (first, last) != (0, nt - 1) {
        let d = field.dims();
        let n = d.frame_len();
        let data = field.data()[first as usize * n..(last as usize + 1) * n].to_vec();
        field = Field4::from_vec(
            Dims {
                nt: (last - first + 1) as usize,
                ..d
            },
            data,
        )?;
    }
    Ok(Animation {
        field,
        source: AnimSource {
            path: path.to_path_buf(),
            format: if npy::is_npz(path) {
                "NumPy .npz".into()
            } else {
                "NumPy .npy".into()
            },
            folder: None,
            first_frame: first,
            last_frame: last,
            grid_type: vec![],
            sanitized: 0,
            vdb: None,
        },
    })
}

/// Fails on the first NaN/Inf (naming the cell), or replaces them all when `sanitize`.
pub(crate) fn check_finite(field: &mut Field4, path: &Path, sanitize: bool) -> Result<usize> {
    let Some((i, v)) = field.first_non_finite() else {
        return Ok(0);
    };
    if !sanitize {
        let [x, y, z, t] = field.dims().coords(i);
        return Err(Error::file(
            path,
            format!(
                "value {v} at cell (x={x}, y={y}, z={z}) of frame index {t}; \
                 pass --sanitize to replace non-finite values"
            ),
        ));
    }
    Ok(replace_non_finite(field.data_mut()))
}

/// Replaces every NaN/±Inf by the largest (NaN, +Inf) or smallest (−Inf) finite value of
/// `data` — NaN counts as air (outside), so it cannot create liquid out of nothing.
/// Returns how many were replaced.
pub(crate) fn replace_non_finite(data: &mut [f32]) -> usize {
    let (lo, hi) = data
        .iter()
        .filter(|v| v.is_finite())
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let (lo, hi) = if lo.is_finite() {
        (lo, hi)
    } else {
        (-1.0, 1.0)
    };
    let mut n = 0;
    for v in data.iter_mut().filter(|v| !v.is_finite()) {
        *v = if *v == f32::NEG_INFINITY { lo } else { hi };
        n += 1;
    }
    n
}

/// Writes an animation as `phi_####.uni` frames in `dir` (created), numbered from `first`.
pub fn write_uni_sequence(dir: &Path, field: &Field4, first: u32) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let d = field.dims();
    (0..d.nt)
        .into_par_iter()
        .map(|t| {
            let p = dir.join(format!("phi_{:04}.uni", first as usize + t));
            uni::write(&p, [d.nx, d.ny, d.nz], field.frame(t))?;
            Ok(p)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_range_parses() {
        assert_eq!(
            "3..9".parse::<FrameRange>().unwrap(),
            FrameRange { first: 3, last: 9 }
        );
        assert!("9..3".parse::<FrameRange>().is_err());
        assert!("x".parse::<FrameRange>().is_err());
    }
}
