//! Grids: solve grids given on the command line, domains, and the cell-centre map between
//! grids of one domain.

use std::path::Path;

use crate::error::{Error, Result};
use crate::field::Dims;

/// The longest axis a grid given on the command line may have.
pub const MAX_GRID_AXIS: usize = 8192;
/// The most cells a grid may have: the GPU kernels index cells with u32.
pub const MAX_GRID_CELLS: u64 = 1 << 32;

/// Parses a solve grid `XxYxZxT` (e.g. `64x64x64x64`; `×` also accepted).
pub fn parse_grid(s: &str) -> std::result::Result<Dims, String> {
    let parts: Vec<&str> = s.split(['x', 'X', '×']).map(str::trim).collect();
    let bad = || format!("grid {s:?} is not XxYxZxT (four cell counts, e.g. 64x64x64x64)");
    if parts.len() != 4 {
        return Err(bad());
    }
    let mut n = [0usize; 4];
    for (k, p) in parts.iter().enumerate() {
        n[k] = p.parse().map_err(|_| bad())?;
        if n[k] == 0 {
            return Err(format!("grid {s:?} has an empty axis"));
        }
        if n[k] > MAX_GRID_AXIS {
            return Err(format!(
                "grid {s:?}: an axis of {} cells is past the {MAX_GRID_AXIS} l0flow accepts",
                n[k]
            ));
        }
    }
    let cells = n.iter().try_fold(1u64, |a, &v| a.checked_mul(v as u64));
    if !matches!(cells, Some(c) if c <= MAX_GRID_CELLS) {
        return Err(format!(
            "grid {s:?} has more than {MAX_GRID_CELLS} cells (2³²: the indexing limit of the kernels)"
        ));
    }
    Ok(Dims::from_array(n))
}

/// The largest grid of at most `max_cells` cells with the proportions of `full` (every
/// axis scaled by one factor, never above its full size, at least 1).
pub fn grid_for_max_cells(full: Dims, max_cells: usize) -> Dims {
    if full.len() <= max_cells {
        return full;
    }
    let fit = |s: f64| {
        Dims::from_array(
            full.as_array()
                .map(|n| ((n as f64 * s).floor() as usize).clamp(1, n)),
        )
    };
    // The largest factor whose grid fits, by bisection (the rounding makes it stepwise).
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if fit(mid).len() <= max_cells {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    fit(lo)
}

/// Refuses two animations whose spatial sizes are not proportional (to one cell of
/// rounding): they cannot cover the same domain. Frame counts may differ.
pub fn check_same_domain(a: Dims, path_a: &Path, b: Dims, path_b: &Path) -> Result<()> {
    let (fa, fb) = ([a.nx, a.ny, a.nz], [b.nx, b.ny, b.nz]);
    // The ratio of the longest axis (an axis of one cell says nothing).
    let r = (0..3).max_by_key(|&k| fa[k]).unwrap();
    let ratio = fb[r] as f64 / fa[r] as f64;
    for k in 0..3 {
        // b_k predicted from a_k by that ratio, within a cell of rounding on either side.
        let want = fa[k] as f64 * ratio;
        let slack = 1.0 + ratio;
        if (fb[k] as f64 - want).abs() > slack {
            return Err(Error::file(
                path_b,
                format!(
                    "is {}x{}x{} cells but {} is {}x{}x{}: the proportions differ, so they \
                     cannot be the same domain (resample one, or crop both to a common box)",
                    b.nx,
                    b.ny,
                    b.nz,
                    path_a.display(),
                    a.nx,
                    a.ny,
                    a.nz
                ),
            ));
        }
    }
    Ok(())
}

/// The cell-centre map from index `i` on an axis of `from` cells to a coordinate on an
/// axis of `to` cells.
#[inline(always)]
pub fn map_axis(i: usize, from: usize, to: usize) -> f32 {
    ((i as f64 + 0.5) * to as f64 / from as f64 - 0.5) as f32
}

/// The factor that turns a level set in cells of `fine` into one in cells of `coarse`:
/// the inverse of the mean spatial ratio (geometric mean over the axes of more than one
/// cell).
pub fn sdf_scale(fine: Dims, coarse: Dims) -> f32 {
    let mut log = 0.0f64;
    let mut k = 0;
    for (f, c) in [
        (fine.nx, coarse.nx),
        (fine.ny, coarse.ny),
        (fine.nz, coarse.nz),
    ] {
        if f > 1 {
            log += (c as f64 / f as f64).ln();
            k += 1;
        }
    }
    if k == 0 {
        1.0
    } else {
        (log / k as f64).exp() as f32
    }
}
