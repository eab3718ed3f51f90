//! The separate-pieces measure (docs/method.md §6): how much of a target's drops, spray and
//! detached jets a result also has as liquid.
//!
//! The error (docs/method.md §6) is a domain average: a whole drop is a tiny share of the 4D domain,
//! so a registration that loses it still scores well. This measure looks at the target's
//! **separate liquid pieces** — per frame, the 3D connected components of ψ < 0 (face
//! neighbours, as scipy.ndimage.label's default) other than the largest — and reports
//! the share of their cells the result has as liquid (volume-weighted recall) and the share
//! of pieces at least half covered, for pieces of at least 8, 32 and 256 cells
//! (spray that the other take never had cannot be covered; the larger classes are the
//! drops at 64³ and at 128³).
//!
//! Why hand-written: a 6-connected flood fill of one frame is twenty lines, and the Rust
//! image crates that label components (imageproc) are 2D.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::field::{Dims, Field4};

/// The size classes reported, in cells of the grid measured on: spray and up, drops
/// (32 cells ≈ a ball of radius 2), and at 128³ the same drops (256 cells: 32 at 64³).
pub const SIZE_CLASSES: [usize; 3] = [8, 32, 256];

/// One separate piece of a target frame: its size and how many of its cells the result
/// has as liquid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Piece {
    /// Cells of the piece.
    pub cells: u32,
    /// Cells of the piece where the result is liquid (ψ < 0).
    pub covered: u32,
}

/// The pieces of one target frame against the result's frame (both `nx·ny·nz` values,
/// x fastest): every connected component of `target < 0` but the largest, any size.
pub fn frame_pieces(target: &[f32], result: &[f32], d: Dims) -> Vec<Piece> {
    let n = d.nx * d.ny * d.nz;
    assert!(
        target.len() == n && result.len() == n,
        "frame_pieces: sizes"
    );
    const UNSEEN: u32 = u32::MAX;
    let mut label = vec![UNSEEN; n];
    let mut pieces: Vec<Piece> = Vec::new();
    let mut stack = Vec::new();
    let (sx, sy) = (1, d.nx);
    let sz = d.nx * d.ny;
    for start in 0..n {
        if label[start] != UNSEEN || !(target[start] < 0.0) {
            continue;
        }
        let id = pieces.len() as u32;
        let mut piece = Piece {
            cells: 0,
            covered: 0,
        };
        label[start] = id;
        stack.push(start);
        while let Some(i) = stack.pop() {
            piece.cells += 1;
            piece.covered += (result[i] < 0.0) as u32;
            let (x, y, z) = (i % d.nx, (i / d.nx) % d.ny, i / sz);
            let mut visit = |j: usize| {
                if label[j] == UNSEEN && target[j] < 0.0 {
                    label[j] = id;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - sx);
            }
            if x + 1 < d.nx {
                visit(i + sx);
            }
            if y > 0 {
                visit(i - sy);
            }
            if y + 1 < d.ny {
                visit(i + sy);
            }
            if z > 0 {
                visit(i - sz);
            }
            if z + 1 < d.nz {
                visit(i + sz);
            }
        }
        pieces.push(piece);
    }
    // The largest body (the pool, the main volume) is not a separate piece; of equal
    // largest ones the first found is.
    if let Some(big) = (0..pieces.len()).max_by_key(|&k| (pieces[k].cells, usize::MAX - k)) {
        pieces.remove(big);
    }
    pieces
}

/// One size class of [`PieceMeasure`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PieceClass {
    /// Smallest piece counted, in cells.
    pub min_cells: usize,
    /// Pieces of at least `min_cells`, over all frames.
    pub pieces: usize,
    /// Their cells.
    pub cells: u64,
    /// Their cells that the result has as liquid.
    pub covered_cells: u64,
    /// `covered_cells / cells` (volume-weighted recall); `None` without pieces.
    pub recall: Option<f64>,
    /// Share of the pieces at least half covered; `None` without pieces.
    pub half_covered: Option<f64>,
}

/// One frame of [`PieceMeasure`], pieces of at least the smallest size class.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FramePieces {
    /// 0-based frame.
    pub frame: usize,
    /// Pieces of at least [`SIZE_CLASSES`]`[0]` cells.
    pub pieces: usize,
    /// Their cells.
    pub cells: u64,
    /// Their cells the result has as liquid.
    pub covered_cells: u64,
}

/// The separate-pieces measure of a result against a target over an animation: one
/// [`PieceClass`] per entry of [`SIZE_CLASSES`] and the per-frame figures (a missing drop
/// shows as a dip).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PieceMeasure {
    /// Pieces of at least 8 cells, then of at least 32, then 256.
    pub classes: Vec<PieceClass>,
    /// Per frame, pieces of at least 8 cells.
    pub per_frame: Vec<FramePieces>,
}

impl PieceMeasure {
    /// Gathers per-frame piece lists (frame order) into the measure.
    pub fn from_frames(frames: &[Vec<Piece>]) -> Self {
        let classes = SIZE_CLASSES
            .iter()
            .map(|&min| {
                let big = frames.iter().flatten().filter(|p| p.cells as usize >= min);
                let (mut pieces, mut cells, mut covered, mut half) = (0, 0u64, 0u64, 0usize);
                for p in big {
                    pieces += 1;
                    cells += p.cells as u64;
                    covered += p.covered as u64;
                    half += (2 * p.covered >= p.cells) as usize;
                }
                PieceClass {
                    min_cells: min,
                    pieces,
                    cells,
                    covered_cells: covered,
                    recall: (cells > 0).then(|| covered as f64 / cells as f64),
                    half_covered: (pieces > 0).then(|| half as f64 / pieces as f64),
                }
            })
            .collect();
        let per_frame = frames
            .iter()
            .enumerate()
            .map(|(frame, ps)| {
                let big = ps.iter().filter(|p| p.cells as usize >= SIZE_CLASSES[0]);
                let (mut pieces, mut cells, mut covered) = (0, 0u64, 0u64);
                for p in big {
                    pieces += 1;
                    cells += p.cells as u64;
                    covered += p.covered as u64;
                }
                FramePieces {
                    frame,
                    pieces,
                    cells,
                    covered_cells: covered,
                }
            })
            .collect();
        PieceMeasure { classes, per_frame }
    }

    /// The class of pieces of at least `min_cells` (one of [`SIZE_CLASSES`]).
    pub fn class(&self, min_cells: usize) -> Option<&PieceClass> {
        self.classes.iter().find(|c| c.min_cells == min_cells)
    }

    /// One line for tables: recall and half-covered share per class.
    pub fn summary(&self) -> String {
        let pct = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{:.1} %", 100.0 * v));
        self.classes
            .iter()
            .map(|c| {
                format!(
                    "≥{} cells: {} covered, {} of {} pieces half covered",
                    c.min_cells,
                    pct(c.recall),
                    pct(c.half_covered),
                    c.pieces
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
    }
}

/// [`PieceMeasure`] of `result` against `target` (same grid), frames in parallel.
pub fn pieces(result: &Field4, target: &Field4) -> PieceMeasure {
    let d = target.dims();
    assert_eq!(result.dims(), d, "pieces: dims");
    let frames: Vec<Vec<Piece>> = (0..d.nt)
        .into_par_iter()
        .map(|t| frame_pieces(target.frame(t), result.frame(t), d))
        .collect();
    PieceMeasure::from_frames(&frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(d: Dims, liquid: &[[usize; 3]]) -> Vec<f32> {
        let mut f = vec![1.0; d.nx * d.ny * d.nz];
        for &[x, y, z] in liquid {
            f[(z * d.ny + y) * d.nx + x] = -1.0;
        }
        f
    }

    #[test]
    fn hand_made_pieces() {
        let d = Dims::new(10, 4, 4, 1);
        // A pool (the largest body: 10×4 cells in z = 0), a 2×2×2 drop, a single cell
        // touching the drop only diagonally (a piece of its own under 6-connectivity).
        let mut liquid: Vec<[usize; 3]> = (0..10)
            .flat_map(|x| (0..4).map(move |y| [x, y, 0]))
            .collect();
        for x in 4..6 {
            for y in 1..3 {
                for z in 2..4 {
                    liquid.push([x, y, z]);
                }
            }
        }
        liquid.push([6, 3, 2]);
        let tgt = frame(d, &liquid);
        // The result has the pool, half the drop (the x = 4 column) and not the speck.
        let mut res_liquid: Vec<[usize; 3]> = (0..10)
            .flat_map(|x| (0..4).map(move |y| [x, y, 0]))
            .collect();
        for y in 1..3 {
            for z in 2..4 {
                res_liquid.push([4, y, z]);
            }
        }
        let res = frame(d, &res_liquid);
        let mut ps = frame_pieces(&tgt, &res, d);
        ps.sort_by_key(|p| p.cells);
        assert_eq!(
            ps,
            vec![
                Piece {
                    cells: 1,
                    covered: 0
                },
                Piece {
                    cells: 8,
                    covered: 4
                }
            ]
        );
        let m = PieceMeasure::from_frames(&[ps.clone(), vec![]]);
        let c8 = m.class(8).unwrap();
        assert_eq!((c8.pieces, c8.cells, c8.covered_cells), (1, 8, 4));
        assert_eq!(c8.recall, Some(0.5));
        assert_eq!(c8.half_covered, Some(1.0));
        let c32 = m.class(32).unwrap();
        assert_eq!((c32.pieces, c32.recall, c32.half_covered), (0, None, None));
        assert_eq!(m.per_frame.len(), 2);
        assert_eq!(m.per_frame[0].covered_cells, 4);
        assert_eq!(m.per_frame[1].pieces, 0);
        // Covered by itself: everything.
        let own = frame_pieces(&tgt, &tgt, d);
        assert!(own.iter().all(|p| p.covered == p.cells));
        // One body only: no separate pieces.
        assert!(frame_pieces(&frame(d, &[[0, 0, 0], [1, 0, 0]]), &res, d).is_empty());
    }

    #[test]
    fn measure_over_an_animation() {
        let d = Dims::new(12, 12, 12, 3);
        // A slab and a 4×4×4 drop moving one cell a frame along x.
        let tgt = Field4::from_fn(d, |[x, y, z, t]| {
            let drop = (2 + t..6 + t).contains(&x) && (4..8).contains(&y) && (6..10).contains(&z);
            if z < 2 || drop {
                -1.0
            } else {
                1.0
            }
        });
        // A result with the slab only: the drop is lost in every frame.
        let slab = Field4::from_fn(d, |[.., z, _]| if z < 2 { -1.0 } else { 1.0 });
        let lost = pieces(&slab, &tgt);
        assert_eq!(lost.class(32).unwrap().pieces, 3);
        assert_eq!(lost.class(32).unwrap().recall, Some(0.0));
        assert_eq!(lost.class(8).unwrap().half_covered, Some(0.0));
        let kept = pieces(&tgt, &tgt);
        assert_eq!(kept.class(32).unwrap().recall, Some(1.0));
        assert!(kept.summary().contains("100.0 %"));
    }
}
