//! Semi-Lagrangian warp `W(ψ, u, α)(p) = ψ(p − α·u(p))`, quadrilinear, coordinates
//! clamped to the grid (docs/method.md §2). Twin of `shaders/warp.wgsl`.

use multiversion::multiversion;

use rayon::prelude::*;

use super::gather::{Gather, RowTaps};
use super::{par_planes_init, Stencil};
use crate::field::{Field4, Frames, VecField4};

/// `out(p) = ψ(p − α·u(p))`.
pub fn warp(psi: &Field4, u: &VecField4, alpha: f32, out: &mut Field4) {
    let d = psi.dims();
    assert_eq!(u.dims(), d, "warp: u dims");
    assert_eq!(out.dims(), d, "warp: output dims");
    let src = psi.data();
    let gather = Gather::new(d);
    par_planes_init(
        d,
        out.data_mut(),
        || RowTaps::new(d.nx),
        |t, z, plane, taps| {
            for y in 0..d.ny {
                let row = d.idx(0, y, z, t)..d.idx(0, y, z, t) + d.nx;
                let disp = std::array::from_fn(|c| &u.comp(c)[row.clone()]);
                let out = &mut plane[y * d.nx..(y + 1) * d.nx];
                warp_row(&gather, [y, z, t], alpha, disp, taps, src, out);
            }
        },
    );
}

/// [`warp`] between blocks of one animation (see [`Frames`]): `psi` holds frames
/// `f.src..` and `u` and `out` frames `f.out..`, of `f.nt` in all. Output frame `k` is
/// animation frame `f.out + k`, sampled at `p − α·u(p)` in the animation's time. With
/// [`Frames::whole`] and blocks of one size it is [`warp`], bit for bit.
pub fn warp_frames(psi: &Field4, u: &VecField4, alpha: f32, f: Frames, out: &mut Field4) {
    check_frames("warp_frames", psi, u, f, out);
    if f == Frames::whole(u.dims().nt) && psi.dims() == u.dims() {
        return warp(psi, u, alpha, out);
    }
    warp_cells(psi, u, alpha, f, out, |_| false);
}

/// [`warp_frames`] again where the flow moved: at the cells where any component of
/// `moved(p)` is non-zero, `out(p) = ψ(p − α·u(p))`; elsewhere `out(p)` keeps what it holds.
///
/// With `out` holding `warp_frames(ψ, u₀, α, f)` and `u = u₀` wherever `moved` is zero, the
/// result is `warp_frames(ψ, u, α, f)` bit for bit (the per-cell formula is the same), for
/// the lookups of the moved cells only. Why: the per-frame refinement
/// ([`crate::resolution::Refine`]) corrects only cells near the surface, a few percent of a
/// frame, and re-warping the whole frame after each of its passes was 30 % of a 128³
/// in-between.
pub fn rewarp_frames(
    psi: &Field4,
    u: &VecField4,
    moved: &VecField4,
    alpha: f32,
    f: Frames,
    out: &mut Field4,
) {
    check_frames("rewarp_frames", psi, u, f, out);
    assert_eq!(moved.dims(), u.dims(), "rewarp_frames: moved dims");
    let m = moved.comps();
    warp_cells(psi, u, alpha, f, out, |i| m.iter().all(|m| m[i] == 0.0));
}

/// The blocks of a warp between frames agree: `out` is `u`'s size, `psi` has its frames.
fn check_frames(name: &str, psi: &Field4, u: &VecField4, f: Frames, out: &Field4) {
    let (ds, d) = (psi.dims(), u.dims());
    assert_eq!(out.dims(), d, "{name}: output dims");
    assert!(
        (ds.nx, ds.ny, ds.nz) == (d.nx, d.ny, d.nz) && f.fits(ds.nt, d.nt),
        "{name}: blocks {ds} from frame {} and {d} from frame {} of {}",
        f.src,
        f.out,
        f.nt
    );
}

/// The per-cell warp between frames, cell by cell, leaving the cells `still(i)` as they
/// are (a row of them costs only the test).
fn warp_cells(
    psi: &Field4,
    u: &VecField4,
    alpha: f32,
    f: Frames,
    out: &mut Field4,
    still: impl Fn(usize) -> bool + Sync,
) {
    let (ds, d) = (psi.dims(), u.dims());
    let src = psi.data();
    let c = u.comps();
    out.data_mut()
        .par_chunks_mut(d.nx)
        .enumerate()
        .for_each(|(r, row)| {
            let base = r * d.nx;
            if (base..base + d.nx).all(&still) {
                return;
            }
            let (y, r2) = (r % d.ny, r / d.ny);
            let (z, t) = (r2 % d.nz, r2 / d.nz);
            let tt = (f.out + t) as f32;
            for (x, o) in row.iter_mut().enumerate() {
                let i = base + x;
                if still(i) {
                    continue;
                }
                let pos = [
                    x as f32 - alpha * c[0][i],
                    y as f32 - alpha * c[1][i],
                    z as f32 - alpha * c[2][i],
                    tt - alpha * c[3][i],
                ];
                *o = Stencil::in_frames(ds, pos, f.src, f.nt).apply(src);
            }
        });
}

/// One row of [`warp`]. Compiled also for the wider vector units (multiversion picks one
/// at run time); the operations are the same, so every version gives the same bits.
#[multiversion(targets("x86_64+avx2+avx", "x86_64+sse4.1"))]
fn warp_row(
    gather: &Gather,
    row: [usize; 3],
    alpha: f32,
    disp: [&[f32]; 4],
    taps: &mut RowTaps,
    src: &[f32],
    out: &mut [f32],
) {
    gather.taps(row, alpha, disp, taps);
    gather.sample(taps, src, out);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Dims;
    use glam::Vec4;

    #[test]
    fn warp_of_linear_field_is_exact_inside() {
        let d = Dims::new(8, 7, 6, 5);
        let lin = |x: f32, y: f32, z: f32, t: f32| 1.0 + 0.5 * x - 0.25 * y + 2.0 * z + 0.75 * t;
        let f = Field4::from_fn(d, |[x, y, z, t]| {
            lin(x as f32, y as f32, z as f32, t as f32)
        });
        let u = VecField4::from_fn(d, |_| Vec4::new(0.3, -0.6, 0.2, 0.45));
        let mut o = Field4::zeros(d);
        warp(&f, &u, 1.0, &mut o);
        for x in 1..7 {
            for y in 0..6 {
                for z in 1..5 {
                    for t in 1..4 {
                        let want = lin(
                            x as f32 - 0.3,
                            y as f32 + 0.6,
                            z as f32 - 0.2,
                            t as f32 - 0.45,
                        );
                        assert!((o.get(x, y, z, t) - want).abs() < 1e-4);
                    }
                }
            }
        }
    }

    /// The row traversal gives, bit for bit, the per-cell formula `ψ(p − α·u(p))` with the
    /// one-cell stencil, also where the positions leave the grid (clamped) and on a grid
    /// with a one-cell axis.
    #[test]
    fn warp_is_the_per_cell_sample_bit_for_bit() {
        for d in [Dims::new(9, 4, 3, 5), Dims::new(6, 5, 1, 3)] {
            let psi = Field4::from_fn(d, |[x, y, z, t]| {
                (x as f32 * 0.9).sin() * 2.0 + (y * y) as f32 * 0.3 - z as f32 + 0.5 * t as f32
            });
            let u = VecField4::from_fn(d, |[x, y, z, t]| {
                Vec4::new(
                    (y as f32 * 1.3 + t as f32).sin() * 4.0,
                    (x as f32 * 0.7).cos() * 2.5,
                    0.6 * z as f32 - 0.4 * t as f32,
                    (x as f32 + y as f32 * 0.5).sin() * 3.0,
                )
            });
            let mut got = Field4::zeros(d);
            warp(&psi, &u, 0.8, &mut got);
            for i in 0..d.len() {
                let [x, y, z, t] = d.coords(i);
                let v = u.at(i);
                let pos = [
                    x as f32 - 0.8 * v.x,
                    y as f32 - 0.8 * v.y,
                    z as f32 - 0.8 * v.z,
                    t as f32 - 0.8 * v.w,
                ];
                let want = crate::kernels::sample(psi.data(), d, pos);
                assert_eq!(got.data()[i].to_bits(), want.to_bits(), "cell {i}");
            }
        }
    }

    #[test]
    #[should_panic(expected = "stencil")]
    fn a_stencil_on_an_empty_grid_refuses_to_read() {
        // Dims with an empty axis: every tap is index 0, which an empty field lacks.
        crate::kernels::sample(&[], Dims::new(0, 1, 1, 1), [0.0; 4]);
    }

    #[test]
    #[should_panic(expected = "stencil")]
    fn a_stencil_refuses_a_field_smaller_than_its_grid() {
        crate::kernels::sample(&[1.0; 7], Dims::new(2, 2, 2, 1), [0.6, 0.6, 0.6, 0.0]);
    }

    #[test]
    fn integer_shift_and_alpha_zero() {
        let d = Dims::new(6, 2, 2, 2);
        let f = Field4::from_fn(d, |[x, y, z, t]| (x * x + y + z + t) as f32);
        let u = VecField4::from_fn(d, |_| Vec4::new(2.0, 0.0, 0.0, 0.0));
        let mut o = Field4::zeros(d);
        warp(&f, &u, 1.0, &mut o);
        assert_eq!(o.get(4, 1, 1, 1), f.get(2, 1, 1, 1));
        assert_eq!(o.get(0, 1, 1, 1), f.get(0, 1, 1, 1)); // clamped at the border
        warp(&f, &u, 0.0, &mut o);
        assert_eq!(o, f);
    }

    /// Re-warping where the flow moved gives the warp of the moved flow, bit for bit,
    /// and leaves the other cells as they were.
    #[test]
    fn rewarp_where_moved_is_the_warp_of_the_moved_flow() {
        let d = Dims::new(9, 5, 4, 6);
        let psi = Field4::from_fn(d, |[x, y, z, t]| {
            (x as f32 * 0.9).sin() * 2.0 + (y * y) as f32 * 0.3 - z as f32 + 0.5 * t as f32
        });
        let bo = Dims { nt: 1, ..d };
        let f = Frames {
            src: 0,
            out: 3,
            nt: d.nt,
        };
        let u0 = VecField4::from_fn(bo, |[x, y, z, _]| {
            Vec4::new(
                (y as f32 * 1.3).sin() * 2.0,
                (x as f32 * 0.7).cos(),
                0.3 * z as f32,
                (x as f32 + y as f32).sin() * 1.5,
            )
        });
        // Moved on a few cells only, and on whole rows of none.
        let moved = VecField4::from_fn(bo, |[x, y, z, _]| {
            if (x + 2 * y + z) % 7 == 0 && y != 2 {
                Vec4::new(0.4, -0.3, 0.0, 0.25)
            } else {
                Vec4::ZERO
            }
        });
        let u = VecField4::from_fn(bo, |[x, y, z, t]| {
            let i = bo.idx(x, y, z, t);
            u0.at(i) + moved.at(i)
        });
        let mut got = Field4::zeros(bo);
        warp_frames(&psi, &u0, 0.8, f, &mut got);
        let before = got.clone();
        rewarp_frames(&psi, &u, &moved, 0.8, f, &mut got);
        let mut want = Field4::zeros(bo);
        warp_frames(&psi, &u, 0.8, f, &mut want);
        for i in 0..bo.len() {
            assert_eq!(
                got.data()[i].to_bits(),
                want.data()[i].to_bits(),
                "cell {i}"
            );
        }
        assert_ne!(got, before, "nothing moved");
    }

    /// A block of output frames warped from a block of source frames that holds every
    /// frame its lookups reach is that block of the whole warp, bit for bit.
    #[test]
    fn a_block_of_frames_is_the_whole_warp_there() {
        let d = Dims::new(7, 4, 3, 10);
        let psi = Field4::from_fn(d, |[x, y, z, t]| {
            (x as f32 * 0.9).sin() * 2.0 + (y * y) as f32 * 0.3 - z as f32 + 0.5 * t as f32
        });
        let u = VecField4::from_fn(d, |[x, y, _, t]| {
            Vec4::new(
                (y as f32 + t as f32).sin() * 3.0,
                0.5,
                -0.7,
                (x as f32).cos() * 1.9,
            )
        });
        let mut want = Field4::zeros(d);
        warp(&psi, &u, 0.8, &mut want);
        let n3 = d.frame_len();
        // Output frames 4..7 reach at most 0.8·1.9 + 1 < 3 frames: sources 1..10.
        for (out, src) in [(4..7, 1..10), (0..2, 0..5), (8..10, 5..10)] {
            let bo = Dims { nt: out.len(), ..d };
            let bs = Dims { nt: src.len(), ..d };
            let psi_b =
                Field4::from_vec(bs, psi.data()[src.start * n3..src.end * n3].to_vec()).unwrap();
            let u_b = VecField4::from_components(
                bo,
                [0, 1, 2, 3].map(|a| u.comp(a)[out.start * n3..out.end * n3].to_vec()),
            )
            .unwrap();
            let mut got = Field4::zeros(bo);
            let f = Frames {
                src: src.start,
                out: out.start,
                nt: d.nt,
            };
            warp_frames(&psi_b, &u_b, 0.8, f, &mut got);
            let w = &want.data()[out.start * n3..out.end * n3];
            for (i, (g, w)) in got.data().iter().zip(w).enumerate() {
                assert_eq!(g.to_bits(), w.to_bits(), "frames {out:?}, cell {i}");
            }
        }
    }
}
