//! Resampling an animation onto another grid of its domain, frame by frame.

use std::sync::Arc;

use rayon::prelude::*;

use super::grid::{map_axis, sdf_scale};
use crate::error::{Error, Result};
use crate::field::{Dims, Field4};
use crate::io::FrameReader;
use crate::kernels::{taps, Stencil};

/// Per coarse cell, the fine cells it averages and their weights (summing to 1): the
/// overlap of the cells' intervals where the axis shrinks (a box filter), linear
/// interpolation where it grows.
pub(crate) fn axis_weights(fine: usize, coarse: usize) -> Vec<Vec<(usize, f32)>> {
    (0..coarse)
        .map(|c| {
            if coarse >= fine {
                let (i0, i1, f) = taps(map_axis(c, coarse, fine), fine);
                let mut w = vec![(i0, 1.0 - f)];
                if f > 0.0 && i1 != i0 {
                    w.push((i1, f));
                }
                return w;
            }
            let r = fine as f64 / coarse as f64;
            let (a, b) = (c as f64 * r, (c + 1) as f64 * r);
            let mut w = Vec::new();
            for i in a.floor() as usize..(b.ceil() as usize).min(fine) {
                let overlap = (b.min(i as f64 + 1.0) - a.max(i as f64)).max(0.0);
                if overlap > 0.0 {
                    w.push((i, (overlap / r) as f32));
                }
            }
            w
        })
        .collect()
}

/// One 3D frame filtered from `from` to `to` (spatial axes only), separably.
fn filter_frame(src: &[f32], from: Dims, to: Dims, w: &[Vec<Vec<(usize, f32)>>; 3]) -> Vec<f32> {
    // x: (from.nx → to.nx) on every (y, z) row.
    let mut a = vec![0.0f32; to.nx * from.ny * from.nz];
    a.par_chunks_mut(to.nx).enumerate().for_each(|(row, out)| {
        let s = &src[row * from.nx..(row + 1) * from.nx];
        for (o, ws) in out.iter_mut().zip(&w[0]) {
            *o = ws.iter().map(|&(i, wi)| wi * s[i]).sum();
        }
    });
    // y: on every z plane.
    let mut b = vec![0.0f32; to.nx * to.ny * from.nz];
    b.par_chunks_mut(to.nx * to.ny)
        .enumerate()
        .for_each(|(z, out)| {
            let plane = &a[z * to.nx * from.ny..(z + 1) * to.nx * from.ny];
            for (y, ws) in w[1].iter().enumerate() {
                let o = &mut out[y * to.nx..(y + 1) * to.nx];
                for &(i, wi) in ws {
                    for (ov, &v) in o.iter_mut().zip(&plane[i * to.nx..(i + 1) * to.nx]) {
                        *ov += wi * v;
                    }
                }
            }
        });
    // z.
    let plane = to.nx * to.ny;
    let mut c = vec![0.0f32; plane * to.nz];
    c.par_chunks_mut(plane).enumerate().for_each(|(z, out)| {
        for &(i, wi) in &w[2][z] {
            for (ov, &v) in out.iter_mut().zip(&b[i * plane..(i + 1) * plane]) {
                *ov += wi * v;
            }
        }
    });
    c
}

/// Resamples an animation onto grid `to`, one output frame at a time: a box filter in
/// space and time where an axis shrinks (linear where it grows), level-set values
/// rescaled to the new cells ([`sdf_scale`]). Memory: the input frames one output frame
/// needs (two when halving the frame rate). `emit` receives each frame `(t, values)`.
pub fn resample_frames(
    src: &mut FrameReader,
    to: Dims,
    mut emit: impl FnMut(usize, Vec<f32>) -> Result<()>,
) -> Result<()> {
    let from = src.dims();
    let w = [
        axis_weights(from.nx, to.nx),
        axis_weights(from.ny, to.ny),
        axis_weights(from.nz, to.nz),
    ];
    let scale = sdf_scale(from, to);
    for (tc, ws) in axis_weights(from.nt, to.nt).iter().enumerate() {
        if crate::cancel::requested() {
            return Err(Error::Interrupted);
        }
        src.keep(ws[0].0, ws[ws.len() - 1].0);
        let mut acc = vec![0.0f32; to.frame_len()];
        for &(tf, wi) in ws {
            let small = filter_frame(&src.frame(tf)?, from, to, &w);
            for (a, &v) in acc.iter_mut().zip(&small) {
                *a += wi * scale * v;
            }
        }
        emit(tc, acc)?;
    }
    Ok(())
}

/// [`resample_frames`] into one field: how `register --grid` makes its solve grid.
///
/// ```
/// use l0flow_core::{io::FrameReader, resolution::downsample, Dims, Field4};
/// // A plane x = 4.5 in cells of an 8-cell axis is x = 2 in cells of a 4-cell axis.
/// let fine = Field4::from_fn(Dims::new(8, 2, 2, 4), |[x, ..]| x as f32 - 4.5);
/// let coarse = downsample(&mut FrameReader::from_field(&fine, "fine"), Dims::new(4, 1, 1, 2)).unwrap();
/// assert_eq!(coarse.dims(), Dims::new(4, 1, 1, 2));
/// assert!((coarse.get(2, 0, 0, 0) - 0.0).abs() < 1e-6); // centre of coarse cell 2 is the surface
/// ```
pub fn downsample(src: &mut FrameReader, to: Dims) -> Result<Field4> {
    let mut out = Field4::zeros(to);
    let n = to.frame_len();
    resample_frames(src, to, |t, f| {
        out.data_mut()[t * n..(t + 1) * n].copy_from_slice(&f);
        Ok(())
    })?;
    Ok(out)
}

/// Frame `t` of an animation of this domain on grid `out`: sampled quadrilinearly at the
/// output's cell centres, in space and time, its level set rescaled to the output's cells
/// ([`sdf_scale`]); the animation's own frame when the grids agree. Reads the one or two
/// frames it needs (the caller drops them with [`FrameReader::keep`]).
pub fn frame_on(src: &mut FrameReader, out: Dims, t: usize) -> Result<Arc<Vec<f32>>> {
    let s = src.dims();
    if s == out {
        return src.frame(t);
    }
    let (t0, t1, f) = taps(map_axis(t, out.nt, s.nt), s.nt);
    let f0 = src.frame(t0)?;
    let f1 = if f > 0.0 { Some(src.frame(t1)?) } else { None };
    let mx: Vec<f32> = (0..out.nx).map(|x| map_axis(x, out.nx, s.nx)).collect();
    let my: Vec<f32> = (0..out.ny).map(|y| map_axis(y, out.ny, s.ny)).collect();
    let mz: Vec<f32> = (0..out.nz).map(|z| map_axis(z, out.nz, s.nz)).collect();
    let d3 = Dims::new(s.nx, s.ny, s.nz, 1);
    let k = sdf_scale(s, out);
    Ok(Arc::new(
        (0..out.frame_len())
            .into_par_iter()
            .map(|i| {
                let (x, r) = (i % out.nx, i / out.nx);
                let (y, z) = (r % out.ny, r / out.ny);
                let st = Stencil::new(d3, [mx[x], my[y], mz[z], 0.0]);
                let v0 = st.apply(&f0);
                k * match &f1 {
                    Some(f1) => (1.0 - f) * v0 + f * st.apply(f1),
                    None => v0,
                }
            })
            .collect(),
    ))
}
