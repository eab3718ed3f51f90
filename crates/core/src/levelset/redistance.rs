//! Re-distancing (docs/method.md §1): a narrow-band level set rebuilt, frame by frame in 3D, into a
//! signed distance in cells that reaches across the whole grid.
//!
//! Blender/mantaflow store true distances only within a few cells of the surface and a
//! constant (−7 / +5) beyond. Each pyramid level halves those values, so at 64⁴ the
//! coarse levels see a band under one cell and a drop that moved further gives the data
//! term nothing to pull on. Re-distancing gives every level a band of its own `b` cells.
//!
//! The method: an exact Euclidean *feature* transform (Felzenszwalb & Huttenlocher,
//! "Distance Transforms of Sampled Functions", Theory of Computing 2012: the lower
//! envelope of parabolas, one separable pass per axis), run twice per frame — to the
//! nearest liquid cell for the air, to the nearest air cell for the liquid. That cell `q`
//! lies at the surface; every cell within 1.5 cells of the surface knows its closest
//! surface point from the stored band, `c − ψ(c)·∇ψ/|∇ψ|`, and the distance of `p` is the
//! nearest of those points among `q` and its 26 neighbours. That keeps the stored sub-cell
//! surface position (a transform of the binary mask alone moves the surface by up to half
//! a cell, and the nearest cell's own offset `|p − q| + ψ(q)` is up to a cell off where `q`
//! is not on p's normal; walking along the surface from `q` fixes both: the test measures under 0.1 cell on a sphere). Cells within
//! `keep` cells of the surface keep their stored values (true distances there); beyond,
//! the rebuilt distance, never below `keep`, so the field stays monotone across the seam.
//! Signs never change, so the error (docs/method.md §6) and the liquid pieces of a field are the same
//! before and after.
//!
//! Why hand-written: the Rust EDT crates (`distance-transform`, `dt`, `edt`) give squared
//! distances of a binary image only, without the nearest-cell index this needs, and are
//! 2D or unmaintained; the transform is sixty lines.
//!
//! Cost: linear in the cells (three 1D passes per transform, two transforms), frames in
//! parallel; a host pass before the upload, on either backend (under 1 % of a
//! registration, docs/defaults.md §4).

use rayon::prelude::*;

use crate::field::{Dims, Field4};

/// Cells whose stored |ψ| is below this keep their stored value by default: mantaflow's
/// band holds true distances to about 3 cells from the surface, and the probe that
/// measured re-distancing (docs/method.md §1) kept 2.5.
pub const DEFAULT_KEEP: f32 = 2.5;

/// "No seed on this line yet", for the squared distances.
const FAR: f32 = f32::INFINITY;
/// "No nearest cell" (a frame without liquid, or without air).
const NONE: u32 = u32::MAX;

/// Re-distances every frame of `psi` in place (see the module docs); values within
/// `keep` cells of the surface are kept as stored — within half the frame's band at most
/// (the smaller of its largest value and its deepest negative one), since a cache's last
/// cells before its clamp are no true distances. A frame with no liquid or no air is
/// left as it is (it has no surface).
///
/// ```
/// use l0flow_core::{levelset::redistance, Dims, Field4};
/// // A narrow-band plane at x = 3.3, clamped to ±3 as a cache stores it.
/// let d = Dims::new(32, 4, 4, 1);
/// let mut psi = Field4::from_fn(d, |[x, ..]| (x as f32 - 3.3).clamp(-3.0, 3.0));
/// redistance(&mut psi, 1.5);
/// assert!((psi.get(30, 1, 1, 0) - 26.7).abs() < 1e-4); // the true distance, far out
/// assert_eq!(psi.get(4, 1, 1, 0), 4.0 - 3.3); // kept near the surface
/// ```
pub fn redistance(psi: &mut Field4, keep: f32) {
    let d = psi.dims();
    let n = d.frame_len();
    if n == 0 {
        return;
    }
    psi.data_mut().par_chunks_mut(n).for_each_init(
        || Scratch::new(d),
        |s, frame| redistance_frame(frame, d, keep, s),
    );
}

/// Work buffers of one frame's transforms, made once per rayon job.
struct Scratch {
    dist_in: Vec<f32>,
    near_in: Vec<u32>,
    dist_out: Vec<f32>,
    near_out: Vec<u32>,
    surface: Vec<[f32; 3]>,
    line: Line,
}

impl Scratch {
    fn new(d: Dims) -> Self {
        let n = d.frame_len();
        Scratch {
            dist_in: vec![0.0; n],
            near_in: vec![0; n],
            dist_out: vec![0.0; n],
            near_out: vec![0; n],
            surface: vec![[0.0; 3]; n],
            line: Line::new(d.nx.max(d.ny).max(d.nz)),
        }
    }
}

/// One frame (`nx·ny·nz` values, x fastest) re-distanced in place.
fn redistance_frame(phi: &mut [f32], d: Dims, keep: f32, s: &mut Scratch) {
    // A cache clamps beyond its band (mantaflow: −7 / +5), and the last cells before the
    // clamp are already bent towards it: trust at most half the band the frame has.
    let (lo, hi) = phi
        .iter()
        .fold((0.0f32, 0.0f32), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let keep = keep.min(0.5 * hi.min(-lo));
    let far_cells = phi.iter().any(|v| v.abs() >= keep);
    let (has_in, has_out) = (phi.iter().any(|&v| v < 0.0), phi.iter().any(|&v| v >= 0.0));
    if !far_cells || !has_in || !has_out {
        return;
    }
    feature_transform(
        phi,
        d,
        |v| v < 0.0,
        &mut s.dist_in,
        &mut s.near_in,
        &mut s.line,
    );
    feature_transform(
        phi,
        d,
        |v| v >= 0.0,
        &mut s.dist_out,
        &mut s.near_out,
        &mut s.line,
    );
    surface_points(phi, d, &mut s.surface);
    let (nx, ny) = (d.nx, d.ny);
    let coords = |i: usize| [i % nx, (i / nx) % ny, i / (nx * ny)];
    for i in 0..phi.len() {
        let v = phi[i];
        if v.abs() < keep {
            continue;
        }
        let (q, d2) = if v >= 0.0 {
            (s.near_in[i] as usize, s.dist_in[i])
        } else {
            (s.near_out[i] as usize, s.dist_out[i])
        };
        // The nearest opposite cell lies at the surface; its own and its neighbours'
        // closest surface points bound the distance from above, and the nearest of them is
        // within a small fraction of a cell of the true one (the nearest *cell* alone is up
        // to a cell off: it need not lie on p's normal).
        let p = coords(i).map(|c| c as f32);
        let nearest_point = |centre: [usize; 3]| {
            let mut best = (f32::INFINITY, [0.0f32; 3]);
            for dz in -1i64..=1 {
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let c = [
                            centre[0] as i64 + dx,
                            centre[1] as i64 + dy,
                            centre[2] as i64 + dz,
                        ];
                        if c.iter()
                            .zip([d.nx, d.ny, d.nz])
                            .any(|(&c, n)| c < 0 || c >= n as i64)
                        {
                            continue;
                        }
                        let j = (c[2] as usize * ny + c[1] as usize) * nx + c[0] as usize;
                        let sp = s.surface[j];
                        if sp[0].is_nan() {
                            continue;
                        }
                        let e = (0..3).map(|k| (p[k] - sp[k]).powi(2)).sum::<f32>();
                        if e < best.0 {
                            best = (e, sp);
                        }
                    }
                }
            }
            best
        };
        // Walk along the surface: the neighbourhood of the best point so far, until it
        // stops improving (two more rounds reach the foot of p's normal on a sphere).
        let (mut best, mut foot) = nearest_point(coords(q));
        for _ in 0..3 {
            if !best.is_finite() {
                break;
            }
            let c = [0, 1, 2]
                .map(|k| (foot[k].round().max(0.0) as usize).min([d.nx, d.ny, d.nz][k] - 1));
            let (e, f) = nearest_point(c);
            if e >= best {
                break;
            }
            (best, foot) = (e, f);
        }
        let rebuilt = if best.is_finite() {
            best.sqrt()
        } else {
            // No usable surface point (a degenerate band): the nearest cell's distance.
            d2.sqrt()
        };
        // The sign as the rest of the module reads it (−0.0 is air, like +0.0).
        let r = rebuilt.max(keep);
        phi[i] = if v < 0.0 { -r } else { r };
    }
}

/// Cells this close to the surface give a surface point (their gradient is reliable: the
/// stored band holds true distances a few cells deep).
const SURFACE_CELLS: f32 = 1.5;

/// For every cell within [`SURFACE_CELLS`] of the surface, the closest surface point
/// `q − ψ(q)·∇ψ/|∇ψ|` (central differences, one-sided at the borders); NaN elsewhere.
fn surface_points(phi: &[f32], d: Dims, out: &mut [[f32; 3]]) {
    let (nx, ny, nz) = (d.nx, d.ny, d.nz);
    let at = |x: usize, y: usize, z: usize| phi[(z * ny + y) * nx + x];
    let diff = |c: usize, n: usize, f: &dyn Fn(usize) -> f32| -> f32 {
        if n == 1 {
            0.0
        } else if c == 0 {
            f(1) - f(0)
        } else if c + 1 == n {
            f(c) - f(c - 1)
        } else {
            0.5 * (f(c + 1) - f(c - 1))
        }
    };
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let i = (z * ny + y) * nx + x;
                let v = phi[i];
                out[i] = [f32::NAN; 3];
                if v.abs() >= SURFACE_CELLS {
                    continue;
                }
                let g = [
                    diff(x, nx, &|k| at(k, y, z)),
                    diff(y, ny, &|k| at(x, k, z)),
                    diff(z, nz, &|k| at(x, y, k)),
                ];
                let len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
                if !(len > 0.25) {
                    continue;
                }
                let c = [x as f32, y as f32, z as f32];
                out[i] = [0, 1, 2].map(|k| c[k] - v * g[k] / len);
            }
        }
    }
}

/// Squared Euclidean distance from every cell of a frame to the nearest cell where
/// `seed(ψ)` holds, and that cell's index (the feature transform), by three separable
/// lower-envelope passes (x, then y, then z). Every frame handed here has a seed.
fn feature_transform(
    phi: &[f32],
    d: Dims,
    seed: impl Fn(f32) -> bool,
    dist: &mut [f32],
    near: &mut [u32],
    line: &mut Line,
) {
    for (i, &v) in phi.iter().enumerate() {
        let s = seed(v);
        dist[i] = if s { 0.0 } else { FAR };
        near[i] = if s { i as u32 } else { NONE };
    }
    let (nx, ny, nz) = (d.nx, d.ny, d.nz);
    // (line length, stride, the first cell of every line)
    let passes: [(usize, usize, Vec<usize>); 3] = [
        (nx, 1, (0..ny * nz).map(|r| r * nx).collect()),
        (
            ny,
            nx,
            (0..nz)
                .flat_map(|z| (0..nx).map(move |x| z * nx * ny + x))
                .collect(),
        ),
        (nz, nx * ny, (0..nx * ny).collect()),
    ];
    for (len, stride, starts) in passes {
        if len == 1 {
            continue;
        }
        for start in starts {
            line.load(dist, near, start, stride, len);
            line.envelope(len);
            line.store(dist, near, start, stride, len);
        }
    }
}

/// One line's lower envelope of parabolas, with its scratch.
struct Line {
    f: Vec<f32>,
    feat: Vec<u32>,
    out_d: Vec<f32>,
    out_f: Vec<u32>,
    /// Vertices of the envelope's parabolas and the boundaries between them.
    v: Vec<usize>,
    z: Vec<f64>,
}

impl Line {
    fn new(n: usize) -> Self {
        Line {
            f: vec![0.0; n],
            feat: vec![0; n],
            out_d: vec![0.0; n],
            out_f: vec![0; n],
            v: vec![0; n],
            z: vec![0.0; n + 1],
        }
    }

    fn load(&mut self, dist: &[f32], near: &[u32], start: usize, stride: usize, len: usize) {
        for k in 0..len {
            self.f[k] = dist[start + k * stride];
            self.feat[k] = near[start + k * stride];
        }
    }

    fn store(&self, dist: &mut [f32], near: &mut [u32], start: usize, stride: usize, len: usize) {
        for k in 0..len {
            dist[start + k * stride] = self.out_d[k];
            near[start + k * stride] = self.out_f[k];
        }
    }

    /// `out_d[p] = min_q (p − q)² + f[q]` over the cells with a finite `f`, and `out_f[p]`
    /// the feature of the minimising `q` (Felzenszwalb & Huttenlocher's algorithm 1). A
    /// line without a finite value stays at `FAR` / `NONE`.
    fn envelope(&mut self, len: usize) {
        let mut k = 0usize;
        let mut any = false;
        for q in 0..len {
            let fq = self.f[q];
            if fq == FAR {
                continue;
            }
            if !any {
                any = true;
                self.v[0] = q;
                self.z[0] = f64::NEG_INFINITY;
                self.z[1] = f64::INFINITY;
                continue;
            }
            let h = |p: usize| self.f[p] as f64 + (p * p) as f64;
            loop {
                let vk = self.v[k];
                let s = (h(q) - h(vk)) / (2.0 * (q as f64 - vk as f64));
                if s <= self.z[k] {
                    // The new parabola hides the last one entirely (k = 0 never: z[0] = −∞).
                    k -= 1;
                } else {
                    k += 1;
                    self.v[k] = q;
                    self.z[k] = s;
                    self.z[k + 1] = f64::INFINITY;
                    break;
                }
            }
        }
        if !any {
            self.out_d[..len].fill(FAR);
            self.out_f[..len].fill(NONE);
            return;
        }
        let mut k = 0usize;
        for p in 0..len {
            while self.z[k + 1] < p as f64 {
                k += 1;
            }
            let q = self.v[k];
            let dq = p.abs_diff(q) as f32;
            self.out_d[p] = dq * dq + self.f[q];
            self.out_f[p] = self.feat[q];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force: the squared distance to the nearest seed, over all cells.
    fn brute(phi: &[f32], d: Dims, seed: impl Fn(f32) -> bool) -> Vec<f32> {
        let c = |i: usize| [i % d.nx, (i / d.nx) % d.ny, i / (d.nx * d.ny)];
        (0..phi.len())
            .map(|i| {
                let p = c(i);
                (0..phi.len())
                    .filter(|&j| seed(phi[j]))
                    .map(|j| {
                        let q = c(j);
                        (0..3)
                            .map(|a| (p[a] as f32 - q[a] as f32).powi(2))
                            .sum::<f32>()
                    })
                    .fold(FAR, f32::min)
            })
            .collect()
    }

    /// A pseudo-random sign pattern (a small LCG: no dependency for a test's noise).
    fn noise(n: usize, seed: u64, p_in: f64) -> Vec<f32> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                if ((s >> 33) as f64 / (1u64 << 31) as f64) < p_in {
                    -1.0
                } else {
                    1.0
                }
            })
            .collect()
    }

    #[test]
    fn feature_transform_matches_brute_force() {
        for (k, (d, p_in)) in [
            (Dims::new(7, 5, 6, 1), 0.05),
            (Dims::new(9, 1, 8, 1), 0.2),
            (Dims::new(1, 1, 11, 1), 0.1),
            (Dims::new(6, 6, 6, 1), 0.01),
            (Dims::new(8, 7, 3, 1), 0.5),
        ]
        .into_iter()
        .enumerate()
        {
            let phi = noise(d.frame_len(), 17 + k as u64, p_in);
            if !phi.iter().any(|&v| v < 0.0) {
                continue;
            }
            let n = d.frame_len();
            let (mut dist, mut near) = (vec![0.0; n], vec![0; n]);
            let mut line = Line::new(d.nx.max(d.ny).max(d.nz));
            feature_transform(&phi, d, |v| v < 0.0, &mut dist, &mut near, &mut line);
            let want = brute(&phi, d, |v| v < 0.0);
            assert_eq!(dist, want, "{d}");
            // The index is a nearest seed: a seed, at the reported distance.
            for i in 0..n {
                let q = near[i] as usize;
                assert!(phi[q] < 0.0);
                let c = |i: usize| [i % d.nx, (i / d.nx) % d.ny, i / (d.nx * d.ny)];
                let (a, b) = (c(i), c(q));
                let d2: usize = (0..3).map(|k| a[k].abs_diff(b[k]).pow(2)).sum();
                assert_eq!(d2 as f32, dist[i]);
            }
        }
    }

    #[test]
    fn a_clamped_sphere_gets_its_true_distance_back() {
        let d = Dims::new(40, 40, 40, 2);
        let r = 6.3;
        let c = [19.2, 20.7, 18.4];
        let exact = |x: usize, y: usize, z: usize| {
            ((x as f32 - c[0]).powi(2) + (y as f32 - c[1]).powi(2) + (z as f32 - c[2]).powi(2))
                .sqrt()
                - r
        };
        // Clamped at ±6 like a cache: the cells within 2.5 (under half of 6) stay as stored.
        let mut psi = Field4::from_fn(d, |[x, y, z, _]| exact(x, y, z).clamp(-6.0, 6.0));
        let signs: Vec<bool> = psi.data().iter().map(|&v| v < 0.0).collect();
        redistance(&mut psi, 2.5);
        let mut worst: f32 = 0.0;
        for t in 0..2 {
            for z in 0..40 {
                for y in 0..40 {
                    for x in 0..40 {
                        let e = exact(x, y, z);
                        let got = psi.get(x, y, z, t);
                        if e.abs() < 2.5 {
                            assert_eq!(got, e);
                        }
                        worst = worst.max((got - e).abs());
                    }
                }
            }
        }
        // Sub-cell accurate far from the surface (a cell's worth would be a failure).
        assert!(worst < 0.1, "worst deviation {worst}");
        assert_eq!(
            signs,
            psi.data().iter().map(|&v| v < 0.0).collect::<Vec<_>>(),
            "signs change"
        );
        // Far away the field is the distance, not the clamp.
        assert!((psi.get(0, 0, 0, 0) - exact(0, 0, 0)).abs() < 0.1);
    }

    #[test]
    fn a_narrow_band_keeps_only_half_of_it() {
        // Clamped at ±1.5: only |ψ| < 0.75 is trusted, the plateau is rebuilt.
        let d = Dims::new(24, 3, 3, 1);
        let mut psi = Field4::from_fn(d, |[x, ..]| (x as f32 - 10.4).clamp(-1.5, 1.5));
        redistance(&mut psi, 2.5);
        for x in 0..24 {
            let e = x as f32 - 10.4;
            let got = psi.get(x, 1, 1, 0);
            if e.abs() < 0.75 {
                assert_eq!(got, e);
            } else {
                assert!((got - e).abs() < 1e-4, "x = {x}: {got} against {e}");
            }
        }
    }

    #[test]
    fn frames_without_a_surface_stay_as_they_are() {
        let d = Dims::new(8, 8, 8, 2);
        let mut psi = Field4::from_fn(d, |[.., t]| if t == 0 { 5.0 } else { -7.0 });
        let before = psi.clone();
        redistance(&mut psi, 2.5);
        assert_eq!(psi, before);
    }
}
