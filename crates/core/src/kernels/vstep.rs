//! The L0 v-step (docs/method.md §4.2): hard threshold of the 4×4 Jacobian, and its contribution
//! `β_A Dᵀv` to the u-step right-hand side. Twin of `shaders/vstep.wgsl`.
//!
//! `v` (16 numbers per cell) is never stored: it equals `D u` where the cell is kept and 0
//! elsewhere, so a one-byte mask holds it and `Dᵀv` recomputes `D u` on the fly.

use multiversion::multiversion;
use rayon::prelude::*;

use super::rows::par_rows;
use crate::field::VecField4;

/// `mask_p = 1` when `Σ_{a,c} (D_a u_c)_p² > threshold` (v_p = J_p), else 0 (v_p = 0);
/// `threshold = β_S / β_A`. Returns the number of kept cells.
pub fn vstep_mask(u: &VecField4, threshold: f32, mask: &mut [u8]) -> usize {
    let d = u.dims();
    assert_eq!(mask.len(), d.len());
    let (nx, n) = (d.nx, d.nx * d.ny);
    if n == 0 {
        return 0;
    }
    let s = d.strides();
    mask.par_chunks_mut(n)
        .enumerate()
        .map_init(
            || vec![0.0f32; 2 * nx],
            |e, (tz, m)| {
                let (t, z) = (tz / d.nz, tz % d.nz);
                let mut kept = 0;
                let comps = [u.comp(0), u.comp(1), u.comp(2), u.comp(3)];
                for (y, mrow) in m.chunks_exact_mut(nx).enumerate() {
                    let i0 = tz * n + y * nx;
                    let upper = [y + 1 < d.ny, z + 1 < d.nz, t + 1 < d.nt];
                    kept += mask_row(comps, i0, s, upper, threshold, e, mrow);
                }
                kept
            },
        )
        .sum()
}

/// One row of [`vstep_mask`]: the row of `mask` whose first cell is `i0`, `upper` saying
/// which of the y, z, t neighbour rows exist. Returns its kept cells. Compiled also for
/// the wider vector units (multiversion picks one at run time; the same operations, so
/// the same bits): measured at 64⁴ (`l0flow bench`), 50–57 ms a call in SSE lanes, 33–36
/// ms so.
#[multiversion(targets("x86_64+avx2+avx", "x86_64+sse4.1"))]
fn mask_row(
    comps: [&[f32]; 4],
    i0: usize,
    s: [usize; 4],
    upper: [bool; 3],
    threshold: f32,
    scratch: &mut [f32],
    mrow: &mut [u8],
) -> usize {
    let nx = mrow.len();
    // Axis by axis, each axis's |D_a u|² summed over the components first (the per-cell
    // formula's order: a dot product per axis, then the axes), so that cells at the
    // threshold decide as it does.
    let (e, ax) = scratch[..2 * nx].split_at_mut(nx);
    e.fill(0.0);
    let rows = comps.map(|uc| &uc[i0..i0 + nx]);
    // D_x: 0 in the last cell of the row.
    ax.fill(0.0);
    for row in rows {
        for j in 0..nx.saturating_sub(1) {
            let v = row[j + 1] - row[j];
            ax[j] += v * v;
        }
    }
    for (ej, aj) in e.iter_mut().zip(ax.iter()) {
        *ej += aj;
    }
    for a in 0..3 {
        if !upper[a] {
            continue;
        }
        ax.fill(0.0);
        for (uc, row) in comps.iter().zip(rows) {
            let up = &uc[i0 + s[a + 1]..i0 + s[a + 1] + nx];
            for j in 0..nx {
                let v = up[j] - row[j];
                ax[j] += v * v;
            }
        }
        for (ej, aj) in e.iter_mut().zip(ax.iter()) {
            *ej += aj;
        }
    }
    let mut kept = 0;
    for (mj, ej) in mrow.iter_mut().zip(e.iter()) {
        *mj = (*ej > threshold) as u8;
        kept += *mj as usize;
    }
    kept
}

/// `b += β_A Dᵀv` with `v_a(q) = mask_q · (D_a u)_q`:
/// `(Dᵀv)_p = Σ_a [p_a > 0]·v_a(p − e_a) − v_a(p)`. `u` must be finite (the L0 step
/// checks every `du` it makes).
///
/// Kept cells are few (at most a few percent on the finest level, none on most rows), so
/// a row whose mask and whose lower neighbour rows' masks are all 0 gets `b += 0` alone:
/// the value the full formula gives there (`β_A · 0`, added; an added `+0` also turns a
/// `−0` into `+0`, so those bits agree too). The other rows multiply by the mask instead of
/// branching on it: `1 · v = v`, and `0 · v` (`±0`) leaves every partial sum as it was,
/// since a sum that starts at `+0` never becomes `−0`. So the bits are those of the
/// per-cell formula summed in the same order.
pub fn add_dtv(u: &VecField4, mask: &[u8], beta_a: f32, b: &mut VecField4) {
    let d = u.dims();
    let nx = d.nx;
    let s = d.strides();
    par_rows(
        d,
        [b],
        || vec![0.0f32; 5 * nx],
        |r, [mut o], scratch| {
            let i0 = r.i0;
            let (c3, n3) = ([r.y, r.z, r.t], [d.ny, d.nz, d.nt]);
            let m = &mask[i0..i0 + nx];
            // The row's own mask, then each axis's lower neighbour row's (when it exists).
            let lower: [Option<&[u8]>; 3] = std::array::from_fn(|a| {
                (c3[a] > 0).then(|| &mask[i0 - s[a + 1]..i0 - s[a + 1] + nx])
            });
            let any = |m: &[u8]| m.iter().any(|&k| k != 0);
            if !any(m) && lower.iter().flatten().all(|ml| !any(ml)) {
                for oc in o.iter_mut() {
                    for oj in oc.iter_mut() {
                        *oj += beta_a * 0.0;
                    }
                }
                return [];
            }
            let (acc, mf) = scratch.split_at_mut(nx);
            let (mf, mlf) = mf.split_at_mut(nx);
            for (f, &k) in mf.iter_mut().zip(m) {
                *f = k as f32;
            }
            let mut lows: [&[f32]; 3] = [&[]; 3];
            let mut rest = mlf;
            for a in 0..3 {
                let (head, tail) = rest.split_at_mut(nx);
                if let Some(ml) = lower[a] {
                    for (f, &k) in head.iter_mut().zip(ml) {
                        *f = k as f32;
                    }
                }
                lows[a] = head;
                rest = tail;
            }
            for (c, oc) in o.iter_mut().enumerate() {
                let uc = u.comp(c);
                dtv_row(uc, i0, nx, s, c3, n3, mf, &lows, acc);
                for (oj, aj) in oc.iter_mut().zip(acc.iter()) {
                    *oj += beta_a * *aj;
                }
            }
            []
        },
    );
}

/// `acc = (Dᵀv)` of component data `uc` on the row starting at `i0`, the masks as 0/1
/// floats: the row's own `m`, and each axis's lower neighbour row's in `lows` (used only
/// where that row exists).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn dtv_row(
    uc: &[f32],
    i0: usize,
    nx: usize,
    s: [usize; 4],
    c3: [usize; 3],
    n3: [usize; 3],
    m: &[f32],
    lows: &[&[f32]; 3],
    acc: &mut [f32],
) {
    let row = &uc[i0..i0 + nx];
    acc.fill(0.0);
    for j in 1..nx {
        acc[j] += m[j - 1] * (row[j] - row[j - 1]);
    }
    for j in 0..nx.saturating_sub(1) {
        acc[j] -= m[j] * (row[j + 1] - row[j]);
    }
    for a in 0..3 {
        let st = s[a + 1];
        if c3[a] > 0 {
            let (lo, ml) = (&uc[i0 - st..i0 - st + nx], &lows[a][..nx]);
            for j in 0..nx {
                acc[j] += ml[j] * (row[j] - lo[j]);
            }
        }
        if c3[a] + 1 < n3[a] {
            let up = &uc[i0 + st..i0 + st + nx];
            for j in 0..nx {
                acc[j] -= m[j] * (up[j] - row[j]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{Dims, Field4};
    use crate::kernels::diff::{forward_diff, forward_diff_adjoint, laplacian};
    use glam::Vec4;

    #[test]
    fn all_kept_dtv_is_laplacian() {
        // With every cell kept, v = Du and Dᵀv = L u.
        let d = Dims::new(4, 3, 3, 3);
        let u = VecField4::from_fn(d, |[x, y, z, t]| {
            Vec4::new(
                (x * y) as f32,
                (z + t * t) as f32,
                (x * t) as f32 * 0.5,
                y as f32,
            )
        });
        let mask = vec![1u8; d.len()];
        let mut b = VecField4::zeros(d);
        add_dtv(&u, &mask, 2.0, &mut b);
        let mut lu = VecField4::zeros(d);
        laplacian(&u, &mut lu);
        for i in 0..d.len() {
            assert!((b.at(i) - 2.0 * lu.at(i)).abs().max_element() < 1e-4);
        }
    }

    #[test]
    fn mask_matches_the_per_cell_jacobian() {
        use crate::kernels::diff::jacobian;
        for d in [
            Dims::new(5, 4, 3, 2),
            Dims::new(1, 3, 2, 4),
            Dims::new(6, 1, 1, 2),
        ] {
            let u = VecField4::from_fn(d, |[x, y, z, t]| {
                Vec4::new(
                    ((x * 7 + y * 3) % 5) as f32 * 0.3,
                    (z + t) as f32 * 0.2,
                    (x ^ t) as f32 * 0.1,
                    (y * y) as f32 * 0.05,
                )
            });
            let mut mask = vec![0u8; d.len()];
            let kept = vstep_mask(&u, 0.3, &mut mask);
            let mut want_kept = 0;
            let mut at_threshold = 0;
            for (i, m) in mask.iter().enumerate() {
                let e: f32 = jacobian(&u, d, i, d.coords(i))
                    .iter()
                    .map(|v| v.dot(*v))
                    .sum();
                // A cell within rounding of the threshold may decide either way (the
                // order of the 16 squares within an axis is the backend's).
                if (e - 0.3).abs() <= 1e-5 {
                    at_threshold += 1;
                    want_kept += *m as usize;
                    continue;
                }
                assert_eq!(*m, (e > 0.3) as u8, "cell {i} (e = {e})");
                want_kept += (e > 0.3) as usize;
            }
            assert_eq!(kept, want_kept);
            assert!(
                at_threshold < d.len() / 4,
                "the test data must decide most cells away from the threshold"
            );
        }
    }

    #[test]
    fn masked_dtv_matches_explicit_adjoint() {
        let d = Dims::new(5, 4, 2, 3);
        let u = VecField4::from_fn(d, |[x, y, z, t]| {
            Vec4::new(
                ((x * 7 + y * 3) % 5) as f32,
                (z + t) as f32,
                (x ^ t) as f32,
                (y * y) as f32,
            )
        });
        let mut mask = vec![0u8; d.len()];
        let kept = vstep_mask(&u, 3.0, &mut mask);
        assert!(kept > 0 && kept < d.len());
        let mut b = VecField4::zeros(d);
        add_dtv(&u, &mask, 1.0, &mut b);
        // Explicit: v_a = mask ⊙ D_a u_c, then Σ_a D_aᵀ v_a.
        for c in 0..4 {
            let uc = Field4::from_vec(d, u.comp(c).to_vec()).unwrap();
            let mut want = vec![0.0f32; d.len()];
            let (mut da, mut dt) = (Field4::zeros(d), Field4::zeros(d));
            for a in 0..4 {
                forward_diff(&uc, a, &mut da);
                for (v, m) in da.data_mut().iter_mut().zip(&mask) {
                    *v *= *m as f32;
                }
                forward_diff_adjoint(&da, a, &mut dt);
                for (w, v) in want.iter_mut().zip(dt.data()) {
                    *w += v;
                }
            }
            for (w, g) in want.iter().zip(b.comp(c)) {
                assert!((w - g).abs() < 1e-4);
            }
        }
    }

    /// The branching form `add_dtv` replaced: each kept cell's differences added where
    /// its mask is set, every row computed.
    fn add_dtv_branching(u: &VecField4, mask: &[u8], beta_a: f32, b: &mut VecField4) {
        let d = u.dims();
        let s = d.strides();
        for i in 0..d.len() {
            let [x, y, z, t] = d.coords(i);
            let c3 = [x, y, z, t];
            let n4 = [d.nx, d.ny, d.nz, d.nt];
            for c in 0..4 {
                let uc = u.comp(c);
                let mut acc = 0.0f32;
                // x first, lower then upper, then y, z, t: the row kernel's order.
                for a in 0..4 {
                    if a == 0 {
                        if x > 0 && mask[i - 1] != 0 {
                            acc += uc[i] - uc[i - 1];
                        }
                        if x + 1 < d.nx && mask[i] != 0 {
                            acc -= uc[i + 1] - uc[i];
                        }
                        continue;
                    }
                    if c3[a] > 0 && mask[i - s[a]] != 0 {
                        acc += uc[i] - uc[i - s[a]];
                    }
                    if c3[a] + 1 < n4[a] && mask[i] != 0 {
                        acc -= uc[i + s[a]] - uc[i];
                    }
                }
                b.comp_mut(c)[i] += beta_a * acc;
            }
        }
    }

    #[test]
    fn dtv_rows_are_the_branching_form_bit_for_bit() {
        // Few kept cells in clusters (most rows none), values of both signs, and −0 in b
        // where the rows without kept cells must still turn it into +0.
        for d in [
            Dims::new(7, 5, 4, 3),
            Dims::new(1, 4, 3, 5),
            Dims::new(9, 1, 2, 2),
        ] {
            let u = VecField4::from_fn(d, |[x, y, z, t]| {
                let h = |k: usize| ((x * 31 + y * 17 + z * 7 + t * 3 + k * 11) % 13) as f32;
                Vec4::new(
                    h(0) * 0.37 - 2.0,
                    h(1) * -0.11,
                    h(2) * 0.013 - 0.07,
                    h(3) * 1.7,
                )
            });
            let mask: Vec<u8> = (0..d.len())
                .map(|i| {
                    let [x, y, z, t] = d.coords(i);
                    (x <= 2 && (x + 2 * y + 3 * z + 5 * t) % 11 == 0) as u8
                })
                .collect();
            assert!(mask.iter().any(|&m| m != 0));
            let b0 = VecField4::from_fn(d, |[x, y, _, t]| match (x + y + t) % 3 {
                0 => Vec4::splat(-0.0),
                1 => Vec4::new(0.5, -0.25, 3.0, -0.0),
                _ => Vec4::ZERO,
            });
            for beta in [0.5f32, 1.3] {
                let (mut got, mut want) = (b0.clone(), b0.clone());
                add_dtv(&u, &mask, beta, &mut got);
                add_dtv_branching(&u, &mask, beta, &mut want);
                for c in 0..4 {
                    for (i, (g, w)) in got.comp(c).iter().zip(want.comp(c)).enumerate() {
                        assert_eq!(
                            g.to_bits(),
                            w.to_bits(),
                            "{d:?} comp {c} cell {i}: {g} vs {w}"
                        );
                    }
                }
            }
        }
    }
}
