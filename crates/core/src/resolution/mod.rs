//! Production resolution: solve on a coarse 4D grid, apply at full resolution, frame by
//! frame.
//!
//! A 256³ × 200-frame cache is 3.4 G cells — far more than a 4D solve can hold — so, as
//! the paper's reference implementation does, the deformation is computed on a
//! downsampled space-time grid ([`downsample`]) and applied, upsampled, to the
//! full-resolution inputs ([`interpolate_stream`], [`measure_stream`]), on any backend.
//!
//! **Grids and domains.** Every grid covers the same space-time box; cell centres map
//! between a grid of `n` cells and one of `m` cells on an axis as
//! `x_m = (x_n + 0.5)·m/n − 0.5` (the pyramid's convention, so that solving on a grid of
//! half the size is exactly the pyramid without its finest level). A displacement of `δ`
//! cells on the first is `δ·m/n` cells on the second. Level sets are in cells, so
//! downsampling divides them by the spatial ratio. Two animations are on the *same
//! domain* when their spatial sizes are proportional (a 96³ and a 128³ take of one
//! domain; frame counts may differ: both span the same time) — see [`check_same_domain`].
//!
//! **Streaming.** A block of output frames needs only the input frames its deformed
//! lookups reach: `max |u_t| + 1` of them on either side. [`FrameReader`](crate::io::FrameReader) reads them on
//! demand and [`FrameReader::keep`](crate::io::FrameReader::keep) drops the rest, so memory is a block and its reach,
//! whatever the length of the sequence ([`stream`]).
//!
//! Rooms: [`grid`] (grid specs, domains, the cell-centre map), [`resample`] (an
//! animation onto another grid), [`stream`] (applying a deformation block by block).

pub mod grid;
pub mod resample;
pub mod stream;

pub use grid::{
    check_same_domain, grid_for_max_cells, map_axis, parse_grid, sdf_scale, MAX_GRID_AXIS,
    MAX_GRID_CELLS,
};
pub use resample::{downsample, frame_on, resample_frames};
pub use stream::{
    error_stream, interpolate_stream, interpolate_stream_frames,
    interpolate_stream_frames_with_flow, measure_stream, measure_warped, Apply, Blocks, Measures,
    Refine,
};

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::resample::axis_weights;
    use super::*;
    use crate::field::{Dims, Field4, VecField4};
    use crate::io::FrameReader;

    #[test]
    fn refinement_scales_the_projection_passes_with_the_resolution_ratio() {
        let p = crate::Params::default();
        let (full, half) = (Dims::cube(64), Dims::cube(32));
        assert_eq!(Refine::for_registration(&p, full, full), None);
        let r = Refine::for_registration(&p, full, half).unwrap();
        assert_eq!(
            (r.passes, r.max_step),
            (2 * p.project_iters, p.project_max_step)
        );
        // Capped at 16 passes however coarse the solve grid.
        let r = Refine::for_registration(&p, Dims::cube(512), Dims::cube(8)).unwrap();
        assert_eq!(r.passes, 16);
        let off = crate::Params {
            project: false,
            ..p
        };
        assert_eq!(Refine::for_registration(&off, full, half), None);
    }
    use crate::kernels::{metric, resample, warp};
    use glam::Vec4;

    fn blob(d: Dims, c: [f32; 4], r: f32) -> Field4 {
        Field4::from_fn(d, |[x, y, z, t]| {
            let p = [x as f32, y as f32, z as f32, t as f32];
            let q: f32 = (0..4).map(|k| (p[k] - c[k]).powi(2)).sum();
            q.sqrt() - r
        })
    }

    #[test]
    fn grids_parse_and_fit() {
        assert_eq!(parse_grid("64x32x16x8").unwrap(), Dims::new(64, 32, 16, 8));
        assert_eq!(parse_grid("8×8×8×8").unwrap(), Dims::cube(8));
        assert!(parse_grid("64x64x64").is_err());
        assert!(parse_grid("64x0x64x64").is_err());
        assert!(parse_grid("100000x1x1x1").unwrap_err().contains("axis"));
        assert!(parse_grid("8192x8192x8192x8192")
            .unwrap_err()
            .contains("cells"));
        let g = grid_for_max_cells(Dims::new(128, 128, 64, 100), 1 << 20);
        assert!(g.len() <= 1 << 20 && g.len() > (1 << 20) * 6 / 10, "{g}");
        assert_eq!(grid_for_max_cells(Dims::cube(16), 1 << 20), Dims::cube(16));
    }

    #[test]
    fn domains_must_be_proportional() {
        let (p, q) = (Path::new("a"), Path::new("b"));
        assert!(
            check_same_domain(Dims::new(128, 128, 64, 10), p, Dims::new(96, 96, 48, 7), q).is_ok()
        );
        assert!(
            check_same_domain(Dims::new(128, 128, 64, 10), p, Dims::new(97, 96, 48, 7), q).is_ok()
        );
        let e = check_same_domain(Dims::new(128, 128, 64, 10), p, Dims::new(96, 96, 96, 7), q);
        assert!(e.unwrap_err().to_string().contains("proportions"));
    }

    #[test]
    fn box_weights_sum_to_one_and_halving_is_the_pyramid_restriction() {
        for (f, c) in [(8, 4), (7, 3), (64, 32), (5, 5), (3, 7), (100, 33)] {
            for ws in axis_weights(f, c) {
                let s: f32 = ws.iter().map(|w| w.1).sum();
                assert!((s - 1.0).abs() < 1e-6, "{f}->{c}: {ws:?}");
            }
        }
        let d = Dims::new(8, 6, 4, 6);
        let a = blob(d, [3.0, 2.5, 1.5, 2.0], 2.0);
        let mut want = Field4::zeros(d.halved());
        resample::restrict(&a, 0.5, &mut want);
        let got = downsample(&mut FrameReader::from_field(&a, "a"), d.halved()).unwrap();
        for (x, y) in got.data().iter().zip(want.data()) {
            assert!((x - y).abs() < 1e-5, "{x} vs {y}");
        }
    }

    /// `interpolate_stream` on the CPU, collected into one field.
    fn stream(
        a: &Field4,
        b: &Field4,
        ab: Apply<'_>,
        ba: Option<Apply<'_>>,
        alpha: f32,
        scheme: crate::interpolate::Scheme,
        out: Dims,
        blocks: Blocks,
    ) -> (Field4, usize) {
        let (mut ra, mut rb) = (
            FrameReader::from_field(a, "a"),
            FrameReader::from_field(b, "b"),
        );
        let mut got = Field4::zeros(out);
        let n = out.frame_len();
        let mut next = 0;
        interpolate_stream(
            &crate::cpu::CpuBackend,
            &mut ra,
            &mut rb,
            ab,
            ba,
            alpha,
            scheme,
            out,
            blocks,
            |t, f| {
                assert_eq!((t, f.len()), (next, n), "frames in order, whole");
                next += 1;
                got.data_mut()[t * n..(t + 1) * n].copy_from_slice(&f);
                Ok(())
            },
        )
        .unwrap();
        assert_eq!(next, out.nt);
        (got, ra.peak_held().max(rb.peak_held()))
    }

    use crate::interpolate::Scheme;

    #[test]
    fn a_streamed_warp_at_the_same_resolution_is_the_warp_bit_for_bit() {
        let d = Dims::new(9, 7, 6, 8);
        let a = blob(d, [4.0, 3.0, 2.5, 3.0], 2.5);
        let u = VecField4::from_fn(d, |[x, y, _, t]| {
            Vec4::new(
                0.7 + 0.05 * y as f32,
                -0.4,
                0.3 * (x % 2) as f32,
                1.3 - 0.1 * t as f32,
            )
        });
        let mut want = Field4::zeros(d);
        warp::warp(&a, &u, 0.8, &mut want);
        for blocks in [Blocks::Frames(1), Blocks::Frames(3), Blocks::default()] {
            // One-way scaled: W(A, u, α).
            let (got, _) = stream(
                &a,
                &a,
                Apply::plain(&u),
                None,
                0.8,
                Scheme::Scaled,
                d,
                blocks,
            );
            for (i, (x, y)) in got.data().iter().zip(want.data()).enumerate() {
                assert_eq!(x.to_bits(), y.to_bits(), "{blocks:?}, cell {i}: {x} vs {y}");
            }
        }
    }

    #[test]
    fn a_coarse_flow_applied_at_full_resolution_is_its_prolongation() {
        let fine = Dims::new(10, 8, 6, 8);
        let coarse = fine.halved();
        let a = blob(fine, [4.0, 3.0, 2.5, 3.0], 2.5);
        let u = VecField4::from_fn(coarse, |[x, y, z, t]| {
            Vec4::new(
                0.3 * x as f32 - 0.5,
                0.2 * y as f32,
                -0.1 * z as f32,
                0.25 * t as f32 - 0.3,
            )
        });
        let mut up = VecField4::zeros(fine);
        resample::prolong(&u, &mut up);
        let mut want = Field4::zeros(fine);
        warp::warp(&a, &up, 1.0, &mut want);
        let (got, _) = stream(
            &a,
            &a,
            Apply::plain(&u),
            None,
            1.0,
            Scheme::Scaled,
            fine,
            Blocks::Frames(2),
        );
        for (x, y) in got.data().iter().zip(want.data()) {
            assert!((x - y).abs() < 1e-4, "{x} vs {y}");
        }
        // And the streamed error equals the in-memory one.
        let b = blob(fine, [5.0, 3.5, 2.0, 3.5], 2.5);
        let e_mem = metric::error(&want, &b);
        let e_stream = error_stream(
            &crate::cpu::CpuBackend,
            &mut FrameReader::from_field(&a, "a"),
            &mut FrameReader::from_field(&b, "b"),
            Apply::plain(&u),
        )
        .unwrap();
        assert!(
            (e_mem - e_stream).abs() <= 1e-4 * e_mem.max(1e-3),
            "{e_mem} vs {e_stream}"
        );
    }

    #[test]
    fn streaming_holds_a_bounded_number_of_frames_whatever_the_length() {
        // |u_t| ≤ 1.5 frames: at α = 0.5 a block of one output frame reaches
        // ceil(0.75) + 1 = 2 frames on either side — 5 input frames, for 12 frames as for 48.
        for scheme in [Scheme::Scaled, Scheme::Material] {
            let mut peaks = Vec::new();
            for nt in [12, 48] {
                let d = Dims::new(6, 5, 4, nt);
                let a = blob(d, [2.5, 2.0, 1.5, nt as f32 / 2.0], 2.0);
                let b = blob(d, [3.0, 2.0, 1.5, nt as f32 / 2.0 + 1.0], 2.0);
                let cd = Dims::new(3, 3, 2, nt / 2);
                let u = VecField4::from_fn(cd, |[x, ..]| {
                    Vec4::new(0.2, 0.0, 0.0, if x % 2 == 0 { 0.75 } else { -0.75 })
                });
                let ap = Apply::plain(&u);
                let (_, held) = stream(&a, &b, ap, Some(ap), 0.5, scheme, d, Blocks::Frames(1));
                peaks.push(held);
            }
            assert_eq!(
                peaks[0], peaks[1],
                "{scheme}: peak frames held depends on the length"
            );
            assert!(peaks[1] <= 5, "{scheme}: {peaks:?}");
        }
    }

    #[test]
    fn a_budget_gives_blocks_that_fit_it() {
        let d = Dims::new(64, 64, 64, 64);
        let per_frame = 64 * 64 * 64 * 160;
        assert_eq!(Blocks::Budget(10 * per_frame).frames(d), 10);
        assert_eq!(Blocks::Budget(1).frames(d), 1);
        assert_eq!(Blocks::Budget(u64::MAX).frames(d), 64);
        assert_eq!(Blocks::Frames(0).frames(d), 1);
        assert_eq!(Blocks::Frames(100).frames(d), 64);
    }

    #[test]
    fn different_resolutions_of_one_domain_interpolate_onto_the_first() {
        // B is A at 3/4 of the resolution (same domain): at α = 1 with u = 0 the
        // in-between is B resampled onto A's grid, so its surface is A's.
        let da = Dims::new(16, 12, 8, 8);
        let db = Dims::new(12, 9, 6, 6);
        let a = blob(da, [7.5, 5.5, 3.5, 3.5], 3.0);
        let s = 0.75f32;
        let b = Field4::from_fn(db, |[x, y, z, t]| {
            let p = [
                (x as f32 + 0.5) / s - 0.5,
                (y as f32 + 0.5) / s - 0.5,
                (z as f32 + 0.5) / s - 0.5,
                (t as f32 + 0.5) / s - 0.5,
            ];
            let c = [7.5f32, 5.5, 3.5, 3.5];
            s * ((0..4).map(|k| (p[k] - c[k]).powi(2)).sum::<f32>().sqrt() - 3.0)
        });
        let u = VecField4::zeros(Dims::new(8, 6, 4, 4));
        for scheme in [Scheme::Scaled, Scheme::Material] {
            let ap = Apply::plain(&u);
            let (out, _) = stream(&a, &b, ap, Some(ap), 1.0, scheme, da, Blocks::Frames(3));
            // B's values, rescaled to A's cells, and A's surface agree.
            let e = metric::error(&out, &a);
            assert!(e < 0.5, "{scheme}: {e}");
        }
    }

    #[test]
    fn refinement_at_full_resolution_recovers_what_the_solve_grid_missed() {
        // B is A moved by 0.6 cells in x at full resolution; the coarse flow says 0.25
        // coarse cells (0.5 full cells). The per-frame projection closes most of the gap.
        let fine = Dims::new(16, 12, 10, 6);
        let a = blob(fine, [7.0, 5.5, 4.5, 2.5], 3.0);
        let b = blob(fine, [7.6, 5.5, 4.5, 2.5], 3.0);
        let u = VecField4::from_fn(fine.halved(), |_| Vec4::new(0.25, 0.0, 0.0, 0.0));
        let err = |refine, blocks| {
            let (mut ra, mut rb) = (
                FrameReader::from_field(&a, "a"),
                FrameReader::from_field(&b, "b"),
            );
            let ap = Apply { u: &u, refine };
            measure_stream(&crate::cpu::CpuBackend, &mut ra, &mut rb, ap, blocks)
                .unwrap()
                .error
        };
        let plain = err(None, Blocks::default());
        let r = Some(Refine {
            passes: 3,
            max_step: 0.5,
        });
        let refined = err(r, Blocks::default());
        assert!(refined < 0.5 * plain, "plain {plain}, refined {refined}");
        // Per frame: the same whatever the blocks.
        assert_eq!(refined, err(r, Blocks::Frames(1)));
    }

    #[test]
    fn streamed_in_betweens_are_the_whole_animation_bit_for_bit() {
        let d = Dims::new(20, 12, 10, 9);
        let a = blob(d, [6.0, 6.0, 5.0, 4.0], 3.5);
        let b = blob(d, [13.0, 5.5, 5.0, 5.0], 3.5);
        // Piecewise flows with a t component (the window must reach other frames).
        let flow = |psi: &Field4, v: Vec4| {
            VecField4::from_fn(d, |[x, y, z, t]| {
                if psi.get(x, y, z, t) < 1.0 {
                    v
                } else {
                    Vec4::ZERO
                }
            })
        };
        let (u12, u21) = (
            flow(&b, Vec4::new(7.0, -0.5, 0.0, 1.0)),
            flow(&a, Vec4::new(-7.0, 0.5, 0.0, -1.0)),
        );
        for scheme in [Scheme::Material, Scheme::Scaled] {
            for (alpha, two_way) in [(0.5, true), (0.3, false), (0.8, true)] {
                let blocks = [Blocks::Frames(1), Blocks::Frames(4), Blocks::default()];
                let u21 = two_way.then_some(&u21);
                assert_streams_as_whole(&a, &b, &u12, u21, alpha, scheme, &blocks);
            }
        }
    }

    /// The streamed in-between of `a` and `b` at `alpha` (two-way with `u21`) equals the
    /// whole animation's, bit for bit, with every one of `blocks`.
    fn assert_streams_as_whole(
        a: &Field4,
        b: &Field4,
        u12: &VecField4,
        u21: Option<&VecField4>,
        alpha: f32,
        scheme: Scheme,
        blocks: &[Blocks],
    ) {
        let be = crate::cpu::CpuBackend;
        let whole =
            crate::interpolate::interpolate_with(&be, a, b, u12, u21, alpha, scheme).unwrap();
        assert!(whole.data().iter().any(|&v| v < 0.0));
        for &bl in blocks {
            let ba = u21.map(Apply::plain);
            let (got, _) = stream(a, b, Apply::plain(u12), ba, alpha, scheme, a.dims(), bl);
            let differ = whole
                .data()
                .iter()
                .zip(got.data())
                .filter(|(x, y)| x.to_bits() != y.to_bits())
                .count();
            let two_way = u21.is_some();
            assert_eq!(
                differ, 0,
                "{scheme}, α = {alpha}, two-way {two_way}, {bl:?}: cells differ"
            );
        }
    }

    /// Sources that move far in time (here up to 11 frames, beyond the dense window of
    /// `stream::DENSE_REACH` frames) reach a block as lists: the streamed in-between is
    /// still the whole animation's, bit for bit, for blocks of every length.
    #[test]
    fn far_moving_sources_land_as_in_the_whole_animation() {
        let d = Dims::new(12, 8, 6, 26);
        let a = blob(d, [4.0, 4.0, 3.0, 7.0], 2.5);
        let b = blob(d, [7.0, 4.0, 3.0, 16.0], 2.5);
        // The liquid moves 9 frames in time, a slab of air 11 frames the other way, and
        // the rest a little.
        let flow = |psi: &Field4, sign: f32| {
            VecField4::from_fn(d, |[x, y, z, t]| {
                let v = if psi.get(x, y, z, t) < 1.0 {
                    Vec4::new(3.0, 0.0, 0.0, 9.0)
                } else if y < 2 {
                    Vec4::new(0.5, 0.0, 0.0, -11.0)
                } else {
                    Vec4::new(0.0, 0.0, 0.2 * x as f32, 0.3)
                };
                sign * v
            })
        };
        let (u12, u21) = (flow(&b, 1.0), flow(&a, -1.0));
        for (alpha, two_way) in [(0.5, true), (0.3, false), (0.75, true)] {
            let blocks = [Blocks::Frames(1), Blocks::Frames(3), Blocks::Frames(8)];
            let u21 = two_way.then_some(&u21);
            assert_streams_as_whole(&a, &b, &u12, u21, alpha, Scheme::Material, &blocks);
        }
    }

    #[test]
    fn a_run_of_output_frames_is_those_frames_of_the_whole() {
        let d = Dims::new(12, 8, 6, 10);
        let a = blob(d, [4.0, 4.0, 3.0, 4.0], 2.5);
        let b = blob(d, [7.0, 4.0, 3.0, 5.0], 2.5);
        let u = VecField4::from_fn(d.halved(), |[x, ..]| {
            Vec4::new(1.5, 0.0, 0.1 * x as f32, 0.5)
        });
        let ap = Apply {
            u: &u,
            refine: Some(Refine {
                passes: 2,
                max_step: 0.5,
            }),
        };
        for scheme in [Scheme::Material, Scheme::Scaled] {
            let (whole, _) = stream(&a, &b, ap, Some(ap), 0.4, scheme, d, Blocks::default());
            let n = d.frame_len();
            let mut got = Vec::new();
            interpolate_stream_frames(
                &crate::cpu::CpuBackend,
                &mut FrameReader::from_field(&a, "a"),
                &mut FrameReader::from_field(&b, "b"),
                ap,
                Some(ap),
                0.4,
                scheme,
                d,
                Blocks::Frames(2),
                3..8,
                |t, f| {
                    got.push(t);
                    assert_eq!(
                        f[..],
                        whole.data()[t * n..(t + 1) * n],
                        "{scheme}: frame {t}"
                    );
                    Ok(())
                },
            )
            .unwrap();
            assert_eq!(got, (3..8).collect::<Vec<_>>());
            let bad = interpolate_stream_frames(
                &crate::cpu::CpuBackend,
                &mut FrameReader::from_field(&a, "a"),
                &mut FrameReader::from_field(&b, "b"),
                ap,
                None,
                0.4,
                scheme,
                d,
                Blocks::default(),
                8..11,
                |_, _| Ok(()),
            );
            assert!(bad.unwrap_err().to_string().contains("not within"));
        }
    }
}
