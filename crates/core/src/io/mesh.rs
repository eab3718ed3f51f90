//! Surface meshes of a frame's zero level set, for Blender and Houdini: naive surface nets
//! (the `fast-surface-nets` crate) on the frame padded with one cell of air, so the mesh is
//! closed even where the liquid touches the domain's walls; written as OBJ or binary PLY.
//!
//! Coordinates: cell (i, j, k) has its centre at `origin + (i + ½, j + ½, k + ½)·cell`, in
//! the axes of the grid — x, y, z with z up, which are Blender's (mantaflow's cache axes).
//! Blender's default liquid domain is the 2 m cube centred at the origin: `cell = 2 / n`
//! and `origin = (−1, −1, −1)` put the mesh where the simulation was.

use std::io::Write;
use std::path::Path;

use fast_surface_nets::ndshape::{RuntimeShape, Shape};
use fast_surface_nets::{surface_nets, SurfaceNetsBuffer};

use crate::error::{Error, Result};

/// A triangle mesh.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    /// Vertex positions in scene units (see [`Placement`]), x, y, z with z up.
    pub positions: Vec<[f32; 3]>,
    /// Vertex indices into `positions`, three per triangle.
    pub triangles: Vec<[u32; 3]>,
}

/// Where the grid sits in the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// The corner of the domain (the low corner of cell 0).
    pub origin: [f32; 3],
    /// The edge of one cell.
    pub cell: f32,
}

impl Placement {
    /// Blender's default domain: the 2 m cube centred at the origin, `n` cells along its
    /// longest axis.
    pub fn blender_default(dims: [usize; 3]) -> Self {
        let n = *dims.iter().max().unwrap_or(&1) as f32;
        let cell = 2.0 / n;
        Placement {
            origin: [0, 1, 2].map(|k| -0.5 * dims[k] as f32 * cell),
            cell,
        }
    }
}

/// The zero level set of one frame (`dims` cells, x fastest, negative inside).
///
/// ```
/// use l0flow_core::io::mesh::{surface_mesh, Placement};
/// let n = 16;
/// let ball: Vec<f32> = (0..n * n * n)
///     .map(|i| {
///         let (x, y, z) = (i % n, (i / n) % n, i / (n * n));
///         let d = |c: usize| c as f32 - 7.5;
///         (d(x).powi(2) + d(y).powi(2) + d(z).powi(2)).sqrt() - 5.0
///     })
///     .collect();
/// let m = surface_mesh(&ball, [n, n, n], Placement { origin: [0.0; 3], cell: 1.0 });
/// assert!(!m.triangles.is_empty());
/// ```
pub fn surface_mesh(frame: &[f32], dims: [usize; 3], at: Placement) -> Mesh {
    let [nx, ny, nz] = dims;
    assert_eq!(frame.len(), nx * ny * nz, "surface_mesh: frame size");
    // Two cells of air around the frame close the surface at the walls (surface nets makes
    // no faces on an array's last layer, hence two). Each padding cell mirrors the magnitude
    // of the nearest cell inside, so liquid touching a wall is cut exactly at the wall: the
    // crossing falls half-way, on the domain's face.
    const PAD: usize = 2;
    let p = [nx + 2 * PAD, ny + 2 * PAD, nz + 2 * PAD];
    let mut padded = vec![0.0f32; p[0] * p[1] * p[2]];
    for (q, v) in padded.iter_mut().enumerate() {
        let c = [q % p[0], (q / p[0]) % p[1], q / (p[0] * p[1])];
        let inside = (0..3).all(|k| c[k] >= PAD && c[k] < dims[k] + PAD);
        let [x, y, z] = [0, 1, 2].map(|k| c[k].clamp(PAD, dims[k] + PAD - 1) - PAD);
        let f = frame[(z * ny + y) * nx + x];
        *v = if inside { f } else { f.abs().max(1e-3) };
    }
    let shape = RuntimeShape::<u32, 3>::new([p[0] as u32, p[1] as u32, p[2] as u32]);
    debug_assert_eq!(shape.size() as usize, padded.len());
    let mut buf = SurfaceNetsBuffer::default();
    surface_nets(
        &padded,
        &shape,
        [0; 3],
        [p[0] as u32 - 1, p[1] as u32 - 1, p[2] as u32 - 1],
        &mut buf,
    );
    // Padded index q is cell q − PAD, whose centre is at (q − PAD + ½)·cell.
    let shift = PAD as f32 - 0.5;
    let positions = buf
        .positions
        .iter()
        .map(|v| [0, 1, 2].map(|k| at.origin[k] + (v[k] - shift) * at.cell))
        .collect();
    let triangles = buf
        .indices
        .chunks_exact(3)
        .map(|t| [t[0], t[1], t[2]])
        .collect();
    Mesh {
        positions,
        triangles,
    }
}

impl Mesh {
    /// Total area.
    pub fn area(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize].map(f64::from));
                let (u, v) = (
                    [0, 1, 2].map(|k| b[k] - a[k]),
                    [0, 1, 2].map(|k| c[k] - a[k]),
                );
                let n = [
                    u[1] * v[2] - u[2] * v[1],
                    u[2] * v[0] - u[0] * v[2],
                    u[0] * v[1] - u[1] * v[0],
                ];
                0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
            })
            .sum()
    }

    /// Signed enclosed volume (positive when the triangles face outwards).
    pub fn volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize].map(f64::from));
                (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                    + a[2] * (b[0] * c[1] - b[1] * c[0]))
                    / 6.0
            })
            .sum()
    }

    /// Edges used by other than exactly two triangles (0 for a closed surface).
    pub fn open_edges(&self) -> usize {
        let mut count: std::collections::HashMap<(u32, u32), u32> = Default::default();
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *count.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        count.values().filter(|&&c| c != 2).count()
    }

    /// Writes a Wavefront OBJ, atomically.
    pub fn write_obj(&self, path: &Path) -> Result<()> {
        super::atomic::write_with(path, |f| {
            let mut w = std::io::BufWriter::new(f);
            let io = |e| Error::io(path, e);
            writeln!(
                w,
                "# l0flow surface: {} vertices, {} triangles",
                self.positions.len(),
                self.triangles.len()
            )
            .map_err(io)?;
            for p in &self.positions {
                writeln!(w, "v {} {} {}", p[0], p[1], p[2]).map_err(io)?;
            }
            for t in &self.triangles {
                writeln!(w, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1).map_err(io)?;
            }
            w.flush().map_err(io)
        })
    }

    /// Writes a binary little-endian PLY, atomically.
    pub fn write_ply(&self, path: &Path) -> Result<()> {
        super::atomic::write_with(path, |f| {
            let mut w = std::io::BufWriter::new(f);
            let io = |e| Error::io(path, e);
            write!(
                w,
                "ply\nformat binary_little_endian 1.0\ncomment l0flow surface\nelement vertex {}\n\
                 property float x\nproperty float y\nproperty float z\nelement face {}\n\
                 property list uchar uint vertex_indices\nend_header\n",
                self.positions.len(),
                self.triangles.len()
            )
            .map_err(io)?;
            for p in &self.positions {
                for v in p {
                    w.write_all(&v.to_le_bytes()).map_err(io)?;
                }
            }
            for t in &self.triangles {
                w.write_all(&[3u8]).map_err(io)?;
                for i in t {
                    w.write_all(&i.to_le_bytes()).map_err(io)?;
                }
            }
            w.flush().map_err(io)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sphere_mesh_has_the_sphere_area_and_volume_and_is_closed() {
        let n = 40;
        let r = 12.0f64;
        let ball: Vec<f32> = (0..n * n * n)
            .map(|i| {
                let (x, y, z) = (i % n, (i / n) % n, i / (n * n));
                let d = |c: usize| c as f64 - 19.3;
                ((d(x).powi(2) + d(y).powi(2) + d(z).powi(2)).sqrt() - r) as f32
            })
            .collect();
        let m = surface_mesh(
            &ball,
            [n, n, n],
            Placement {
                origin: [0.0; 3],
                cell: 1.0,
            },
        );
        let (area, vol) = (m.area(), m.volume());
        let (a0, v0) = (
            4.0 * std::f64::consts::PI * r * r,
            4.0 / 3.0 * std::f64::consts::PI * r.powi(3),
        );
        assert!((area / a0 - 1.0).abs() < 0.05, "area {area} vs {a0}");
        assert!((vol / v0 - 1.0).abs() < 0.03, "volume {vol} vs {v0}");
        assert_eq!(m.open_edges(), 0, "the surface is closed");
        // The centre of the ball is at 19.3 + ½ (cell centres at i + ½).
        let cx = m.positions.iter().map(|p| p[0] as f64).sum::<f64>() / m.positions.len() as f64;
        assert!((cx - 19.8).abs() < 0.1, "{cx}");
    }

    #[test]
    fn liquid_touching_the_walls_is_closed_by_the_padding() {
        // A pool filling the lower third of the box, touching five walls.
        let (nx, ny, nz) = (10, 8, 9);
        let pool: Vec<f32> = (0..nx * ny * nz)
            .map(|i| (i / (nx * ny)) as f32 - 2.5)
            .collect();
        let m = surface_mesh(
            &pool,
            [nx, ny, nz],
            Placement {
                origin: [0.0; 3],
                cell: 0.5,
            },
        );
        assert_eq!(m.open_edges(), 0);
        assert!(m.volume() > 0.0);
        // The surface is at cell index 2.5, i.e. 3 cells (1.5 m here) above the floor, and
        // the walls cut the pool at the domain's faces (z = 0). Surface nets rounds the
        // box's edges, so the volume is a little under nx·ny·3 cells.
        let z: Vec<f32> = m.positions.iter().map(|p| p[2]).collect();
        let (lo, hi) = z
            .iter()
            .fold((f32::MAX, f32::MIN), |a, &v| (a.0.min(v), a.1.max(v)));
        assert!(
            lo.abs() < 0.03 && (hi - 1.5).abs() < 0.03,
            "z from {lo} to {hi}"
        );
        let v_cells = m.volume() / 0.125;
        assert!(
            (v_cells / (3 * nx * ny) as f64 - 1.0).abs() < 0.1,
            "{v_cells}"
        );
    }

    #[test]
    fn obj_and_ply_are_written() {
        let d = std::env::temp_dir().join(format!("l0flow-mesh-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let m = Mesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            triangles: vec![[0, 1, 2]],
        };
        m.write_obj(&d.join("t.obj")).unwrap();
        let obj = std::fs::read_to_string(d.join("t.obj")).unwrap();
        assert!(obj.contains("v 1 0 0") && obj.contains("f 1 2 3"));
        m.write_ply(&d.join("t.ply")).unwrap();
        let ply = std::fs::read(d.join("t.ply")).unwrap();
        let header_end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        assert_eq!(ply.len() - header_end, 3 * 12 + 1 + 12);
        let _ = std::fs::remove_dir_all(&d);
    }
}
