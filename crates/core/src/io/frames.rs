//! Animations read one frame at a time, for work at production resolution
//! ([`crate::resolution`]): a folder of `.uni` frames is read on demand and only the frames
//! in use stay in memory; an array file (`.npy`/`.npz`) is loaded whole, since NumPy files
//! are not streamed here.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::field::Dims;

use super::anim::{self, AnimSource, LoadOptions};

enum Frames {
    /// The frame files, in order.
    Files(Vec<PathBuf>),
    /// A whole animation already in memory, one `Arc` per frame.
    Memory(Vec<Arc<Vec<f32>>>),
}

/// One animation, frame by frame. Frames asked for are cached until [`keep`](Self::keep)
/// drops them; [`peak_held`](Self::peak_held) reports the most frames ever cached at once.
pub struct FrameReader {
    dims: Dims,
    frames: Frames,
    cache: BTreeMap<usize, Arc<Vec<f32>>>,
    peak: usize,
    sanitize: bool,
    /// Where the animation came from.
    pub source: AnimSource,
}

impl FrameReader {
    /// Opens an animation argument (see [`anim::load`]); a `.uni` sequence reads only its
    /// first frame now.
    pub fn open(path: &Path, opts: LoadOptions) -> Result<Self> {
        let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
        if !meta.is_dir() {
            return Ok(Self::in_memory(anim::load(path, opts)?));
        }
        let (folder, frames) = anim::sequence_frames(path, opts.frames)?;
        let first = anim::read_frame(&frames[0].1)?;
        if first.sparse {
            // A sparse level set's box follows the liquid: the sequence's grid is the union
            // of every frame's box, known only once all are read.
            return Ok(Self::in_memory(anim::load(path, opts)?));
        }
        let dims = Dims::new(first.dims[0], first.dims[1], first.dims[2], frames.len());
        let source = AnimSource {
            path: path.to_path_buf(),
            format: first.format.clone(),
            folder: Some(folder),
            first_frame: frames[0].0,
            last_frame: frames.last().unwrap().0,
            grid_type: first.grid_type.clone(),
            sanitized: 0,
            vdb: first.vdb.clone(),
        };
        Ok(FrameReader {
            dims,
            frames: Frames::Files(frames.into_iter().map(|(_, p)| p).collect()),
            cache: BTreeMap::new(),
            peak: 0,
            sanitize: opts.sanitize,
            source,
        })
    }

    /// A reader over an animation already loaded whole.
    fn in_memory(a: anim::Animation) -> Self {
        let d = a.field.dims();
        let data = a.field.into_vec();
        let frames = data
            .chunks_exact(d.frame_len().max(1))
            .map(|f| Arc::new(f.to_vec()))
            .collect();
        FrameReader {
            dims: d,
            frames: Frames::Memory(frames),
            cache: BTreeMap::new(),
            peak: 0,
            sanitize: false,
            source: a.source,
        }
    }

    /// A reader over an animation in memory (frames `(T, Z, Y, X)`).
    pub fn from_field(field: &crate::field::Field4, name: &str) -> Self {
        let d = field.dims();
        FrameReader {
            dims: d,
            frames: Frames::Memory(
                (0..d.nt)
                    .map(|t| Arc::new(field.frame(t).to_vec()))
                    .collect(),
            ),
            cache: BTreeMap::new(),
            peak: 0,
            sanitize: false,
            source: AnimSource {
                path: PathBuf::from(name),
                format: "in memory".into(),
                folder: None,
                first_frame: 0,
                last_frame: d.nt.saturating_sub(1) as u32,
                grid_type: vec![],
                sanitized: 0,
                vdb: None,
            },
        }
    }

    /// The animation's grid (all frames).
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// Frame `t` (0-based), read and checked on first use, then cached.
    pub fn frame(&mut self, t: usize) -> Result<Arc<Vec<f32>>> {
        if let Some(f) = self.cache.get(&t) {
            return Ok(f.clone());
        }
        let f = match &self.frames {
            Frames::Memory(v) => v[t].clone(),
            Frames::Files(paths) => Arc::new(self.read_file(&paths[t])?),
        };
        self.cache.insert(t, f.clone());
        self.peak = self.peak.max(self.cache.len());
        Ok(f)
    }

    fn read_file(&self, path: &Path) -> Result<Vec<f32>> {
        let f = anim::read_frame(path)?;
        let d = self.dims;
        if f.dims != [d.nx, d.ny, d.nz] {
            return Err(Error::file(
                path,
                format!(
                    "frame is {}x{}x{} but the first frame is {}x{}x{}",
                    f.dims[0], f.dims[1], f.dims[2], d.nx, d.ny, d.nz
                ),
            ));
        }
        let mut data = f.data;
        sanitize_frame(&mut data, d, path, self.sanitize)?;
        Ok(data)
    }

    /// Drops every cached frame outside `first..=last`.
    pub fn keep(&mut self, first: usize, last: usize) {
        self.cache.retain(|&t, _| (first..=last).contains(&t));
    }

    /// Drops frame `t` from the cache, for a consumer that keeps it itself.
    pub fn forget(&mut self, t: usize) {
        self.cache.remove(&t);
    }

    /// Records that a consumer holds `frames` of this animation's frames itself (the
    /// frame-by-frame apply keeps them as one field, reading each through here once), so
    /// that [`peak_held`](Self::peak_held) counts them.
    pub fn note_held(&mut self, frames: usize) {
        self.peak = self.peak.max(frames + self.cache.len());
    }

    /// The most frames this reader has held at once, or a consumer for it
    /// ([`note_held`](Self::note_held)).
    pub fn peak_held(&self) -> usize {
        self.peak
    }
}

/// Fails on the first NaN/Inf of a frame (naming the cell), or replaces them when asked:
/// the frame's own extremes, NaN as air, as [`anim::load`] does for whole animations.
fn sanitize_frame(data: &mut [f32], d: Dims, path: &Path, sanitize: bool) -> Result<()> {
    let Some(i) = data.iter().position(|v| !v.is_finite()) else {
        return Ok(());
    };
    if !sanitize {
        let [x, y, z, _] = d.coords(i);
        return Err(Error::file(
            path,
            format!(
                "value {} at cell (x={x}, y={y}, z={z}); pass --sanitize to replace non-finite values",
                data[i]
            ),
        ));
    }
    anim::replace_non_finite(data);
    Ok(())
}
