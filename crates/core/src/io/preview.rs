//! PNG previews: a contact sheet of animations (rows) over frames (columns).
//!
//! Each tile is a side view of one frame — the x–z plane, z up — either the minimum of ψ
//! along y (a silhouette of all liquid, the default) or the mid-y slice. Liquid (ψ < 0) is
//! blue, darker with depth; air is light grey; the surface band |ψ| < 0.5 is dark.

use std::path::Path;

use crate::error::{Error, Result};
use crate::field::Field4;

/// What a tile shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    /// Minimum of ψ along y: every drop is visible.
    Silhouette,
    /// The slice at y = ny / 2.
    MidSlice,
}

/// Layout of a contact sheet.
#[derive(Clone, Debug)]
pub struct SheetOptions {
    /// Frames shown per row (evenly spaced, first and last included).
    pub columns: usize,
    /// Pixels per cell.
    pub scale: usize,
    /// What each tile shows.
    pub view: View,
}

impl Default for SheetOptions {
    fn default() -> Self {
        SheetOptions {
            columns: 6,
            scale: 4,
            view: View::Silhouette,
        }
    }
}

fn colour(v: f32) -> [u8; 3] {
    if v.abs() < 0.5 {
        [20, 30, 60]
    } else if v < 0.0 {
        let k = (-v / 6.0).clamp(0.0, 1.0);
        [
            (60.0 - 40.0 * k) as u8,
            (140.0 - 80.0 * k) as u8,
            (230.0 - 80.0 * k) as u8,
        ]
    } else {
        [235, 235, 235]
    }
}

/// The value shown at (x, z) of frame t.
fn tile_value(f: &Field4, view: View, x: usize, z: usize, t: usize) -> f32 {
    let d = f.dims();
    match view {
        View::MidSlice => f.get(x, d.ny / 2, z, t),
        View::Silhouette => (0..d.ny)
            .map(|y| f.get(x, y, z, t))
            .fold(f32::INFINITY, f32::min),
    }
}

/// The frames a sheet of `columns` columns shows: evenly spaced, first and last included.
pub fn sheet_frames(nt: usize, columns: usize) -> Vec<usize> {
    let cols = columns.clamp(1, nt.max(1));
    (0..cols)
        .map(|c| {
            if cols == 1 {
                0
            } else {
                c * (nt - 1) / (cols - 1)
            }
        })
        .collect()
}

/// Renders rows of animations (all of the same size) into an RGB image.
pub fn render_sheet(
    rows: &[(&str, &Field4)],
    opt: &SheetOptions,
) -> Result<(usize, usize, Vec<u8>)> {
    let Some((_, first)) = rows.first() else {
        return Err(Error::invalid("contact sheet needs at least one animation"));
    };
    let d = first.dims();
    if let Some((name, _)) = rows.iter().find(|(_, f)| f.dims() != d) {
        return Err(Error::invalid(format!(
            "contact sheet: {name} differs in size from the first row"
        )));
    }
    let frames = sheet_frames(d.nt, opt.columns);
    let cols = frames.len();
    let (s, gap) = (opt.scale.max(1), 2);
    let (tw, th) = (d.nx * s, d.nz * s);
    let (w, h) = (cols * (tw + gap) + gap, rows.len() * (th + gap) + gap);
    let mut img = vec![255u8; w * h * 3];
    for (r, (_, f)) in rows.iter().enumerate() {
        for (c, &t) in frames.iter().enumerate() {
            let (ox, oy) = (gap + c * (tw + gap), gap + r * (th + gap));
            for z in 0..d.nz {
                for x in 0..d.nx {
                    let rgb = colour(tile_value(f, opt.view, x, z, t));
                    for py in 0..s {
                        // z is up: row 0 of the tile is the top cell.
                        let yy = oy + (d.nz - 1 - z) * s + py;
                        for px in 0..s {
                            let o = 3 * (yy * w + ox + x * s + px);
                            img[o..o + 3].copy_from_slice(&rgb);
                        }
                    }
                }
            }
        }
    }
    Ok((w, h, img))
}

/// Writes an RGB image as PNG, atomically.
pub fn write_png(path: &Path, w: usize, h: usize, rgb: &[u8]) -> Result<()> {
    super::atomic::write_with(path, |file| {
        let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc
            .write_header()
            .map_err(|e| Error::file(path, format!("cannot write PNG: {e}")))?;
        wr.write_image_data(rgb)
            .map_err(|e| Error::file(path, format!("cannot write PNG: {e}")))?;
        wr.finish()
            .map_err(|e| Error::file(path, format!("cannot write PNG: {e}")))?;
        Ok(())
    })
}

/// Renders and writes a contact sheet: one row per animation, `opt.columns` frames.
pub fn contact_sheet(path: &Path, rows: &[(&str, &Field4)], opt: &SheetOptions) -> Result<()> {
    let (w, h, img) = render_sheet(rows, opt)?;
    write_png(path, w, h, &img)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Dims;

    #[test]
    fn sheet_size_and_colours() {
        let d = Dims::new(8, 4, 6, 5);
        let f = Field4::from_fn(d, |[_, _, z, _]| z as f32 - 2.0);
        let (w, h, img) = render_sheet(
            &[("a", &f), ("b", &f)],
            &SheetOptions {
                columns: 3,
                scale: 2,
                view: View::MidSlice,
            },
        )
        .unwrap();
        assert_eq!((w, h), (3 * 18 + 2, 2 * 14 + 2));
        // Bottom row of the first tile is liquid (z = 0, ψ = −2): blue dominates.
        let o = 3 * ((2 + 11) * w + 3);
        assert!(img[o + 2] > img[o]);
    }
}
