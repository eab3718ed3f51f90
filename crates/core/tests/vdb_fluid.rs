//! Blender's OpenVDB cache frames (`fluid_data_####.vdb`): read as Blender wrote them, the
//! point grid written as OpenVDB writes it, and written frames read back.

use std::path::{Path, PathBuf};

use l0flow_core::io::mantaflow::GridValues;
use l0flow_core::io::vdb_fluid::{self, FluidFrame, PointSet};

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

fn json(rel: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(data(rel)).unwrap()).unwrap()
}

fn f64s(v: &serde_json::Value) -> Vec<f64> {
    match v {
        serde_json::Value::Array(a) => a.iter().map(|x| x.as_f64().unwrap()).collect(),
        x => vec![x.as_f64().unwrap()],
    }
}

/// Every grid and the particles of a Blender-written frame, against what OpenVDB's own
/// library reads from the same file (the fixture's JSON).
fn check_blender_fixture(name: &str, tol_pos: f64) {
    let f = vdb_fluid::read(&data(&format!("blender_vdb/{name}.vdb"))).unwrap();
    let want = json(&format!("blender_vdb/{name}.json"));
    assert_eq!(f.dims, [16, 16, 16]);
    assert_eq!(f.voxel_size, 0.125);
    assert_eq!(f.file_voxel_size, 0.125);
    for g in want["grids"].as_array().unwrap() {
        let gname = g["name"].as_str().unwrap();
        if gname == "particles" {
            let p = f.particles.as_ref().unwrap();
            assert_eq!(p.pos.len() as u64, g["point_count"].as_u64().unwrap());
            for (i, fp) in g["first_points"].as_array().unwrap().iter().enumerate() {
                let pos = f64s(&fp["pos"]);
                for k in 0..3 {
                    assert!(
                        (p.pos[i][k] as f64 - pos[k]).abs() < 1e-5,
                        "{name} point {i}"
                    );
                }
                assert_eq!(p.flag[i] as i64, fp["U"].as_i64().unwrap());
                let v = f64s(&fp["particles_velocity"]);
                let pv = &p
                    .vectors
                    .iter()
                    .find(|(n, _)| n == "particles_velocity")
                    .unwrap()
                    .1;
                for k in 0..3 {
                    assert!((pv[i][k] as f64 - v[k]).abs() < 1e-6 + 1e-3 * v[k].abs());
                }
            }
            let sums = &want["grids"]
                .as_array()
                .unwrap()
                .iter()
                .find(|g| g["name"] == "particles")
                .unwrap();
            if let Some(s) = sums.get("sum_pos") {
                let s = f64s(s);
                for k in 0..3 {
                    let got: f64 = p.pos.iter().map(|q| q[k] as f64).sum();
                    assert!(
                        (got - s[k]).abs() < tol_pos * p.pos.len() as f64,
                        "{name} sum {k}: {got} vs {}",
                        s[k]
                    );
                }
            }
            continue;
        }
        let Some(grid) = f.grid(gname) else {
            panic!("{name}: grid {gname} not read");
        };
        assert_eq!(grid.class, g["class"].as_str().unwrap());
        let at = f64s(&g["value_at"]["ijk"]);
        let i = (at[2] as usize * 16 + at[1] as usize) * 16 + at[0] as usize;
        let want_at = f64s(&g["value_at"]["value"]);
        let want_sum = f64s(&g["sum"]);
        let (got_at, got_sum): (Vec<f64>, Vec<f64>) = match &grid.values {
            GridValues::Float(v) => (vec![v[i] as f64], vec![v.iter().map(|&x| x as f64).sum()]),
            GridValues::Int(v) => (vec![v[i] as f64], vec![v.iter().map(|&x| x as f64).sum()]),
            GridValues::Vec3(v) => (
                v[i].iter().map(|&x| x as f64).collect(),
                (0..3)
                    .map(|k| v.iter().map(|x| x[k] as f64).sum())
                    .collect(),
            ),
        };
        for k in 0..got_at.len() {
            assert!(
                (got_at[k] - want_at[k]).abs() <= 1e-6 * want_at[k].abs().max(1.0),
                "{name} {gname} at: {got_at:?} vs {want_at:?}"
            );
            assert!(
                (got_sum[k] - want_sum[k]).abs() <= 1e-4 * want_sum[k].abs().max(1.0),
                "{name} {gname} sum {k}: {} vs {}",
                got_sum[k],
                want_sum[k]
            );
        }
    }
}

#[test]
fn reads_blenders_full_precision_zip_frame() {
    check_blender_fixture("full_zip", 1e-6);
}

#[test]
fn reads_blenders_default_half_blosc_frame() {
    // Blender's default: half floats, blosc, the point attributes paged and truncated.
    check_blender_fixture("half_blosc", 1e-3);
}

fn golden_points() -> PointSet {
    let text = std::fs::read_to_string(data("openvdb_points/points.txt")).unwrap();
    let mut lines = text.lines();
    let n: usize = lines.next().unwrap().trim().parse().unwrap();
    let mut p = PointSet {
        vectors: vec![("particles_velocity".into(), Vec::new())],
        ..Default::default()
    };
    for l in lines.take(n) {
        let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
        p.pos.push([v[0] as f32, v[1] as f32, v[2] as f32]);
        p.flag.push(v[3] as i32);
        p.vectors[0].1.push([v[4] as f32, v[5] as f32, v[6] as f32]);
    }
    p
}

#[test]
fn point_grid_is_laid_out_as_openvdb_lays_it_out() {
    let points = golden_points();
    let frame = FluidFrame {
        dims: [16, 16, 16],
        voxel_size: 0.125,
        file_voxel_size: 0.125,
        grids: vec![],
        particles: Some(points.clone()),
    };
    let ours = vdb_fluid::encode(&frame).unwrap();
    let golden = std::fs::read(data("openvdb_points/golden_zip.vdb")).unwrap();
    // OpenVDB's file (voxel offsets blosc-compressed, uniform arrays where a leaf's flags
    // agree) reads back as the points ...
    let theirs = vdb_fluid::decode(Path::new("golden_zip.vdb"), &golden)
        .unwrap()
        .particles
        .unwrap();
    // ... and ours (everything plain) as the same points in the same order: the same
    // leaves, voxels and order within a voxel as OpenVDB's point partitioner.
    let mine = vdb_fluid::decode(Path::new("ours.vdb"), &ours)
        .unwrap()
        .particles
        .unwrap();
    assert_eq!(mine.pos.len(), points.pos.len());
    assert_eq!(mine, theirs);
    // Every input point is there.
    let key = |q: &[f32; 3]| q.map(|c| (c * 1e4).round() as i64);
    let mut a: Vec<_> = points.pos.iter().map(key).collect();
    let mut b: Vec<_> = mine.pos.iter().map(key).collect();
    a.sort();
    b.sort();
    assert_eq!(a, b);
}

#[test]
fn a_written_frame_reads_back() {
    let f = vdb_fluid::read(&data("blender_vdb/full_zip.vdb")).unwrap();
    let keep = [
        "phi",
        "flags",
        "velocity",
        "phi_obstacle",
        "phi_inflow",
        "phi_out",
    ];
    let frame = FluidFrame {
        grids: f
            .grids
            .iter()
            .filter(|g| keep.contains(&g.name.as_str()))
            .cloned()
            .collect(),
        ..f.clone()
    };
    let bytes = vdb_fluid::encode(&frame).unwrap();
    let back = vdb_fluid::decode(Path::new("frame.vdb"), &bytes).unwrap();
    assert_eq!(back.dims, frame.dims);
    assert_eq!(back.voxel_size, frame.voxel_size);
    assert_eq!(back.file_voxel_size, frame.file_voxel_size);
    for g in &frame.grids {
        assert_eq!(back.grid(&g.name), Some(g), "grid {}", g.name);
    }
    // Blender's particles are in voxel order already: the same sequence comes back.
    let (p, q) = (frame.particles.unwrap(), back.particles.unwrap());
    assert_eq!(p.flag, q.flag);
    assert_eq!(p.vectors, q.vectors);
    for (a, b) in p.pos.iter().zip(&q.pos) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() <= 2e-6 * a[k].abs().max(1.0));
        }
    }
}

#[test]
fn bad_files_are_errors_naming_the_file() {
    let bytes = std::fs::read(data("blender_vdb/half_blosc.vdb")).unwrap();
    for cut in [10, 200, bytes.len() / 2, bytes.len() - 7] {
        let e = vdb_fluid::decode(Path::new("cut.vdb"), &bytes[..cut]).unwrap_err();
        assert!(e.to_string().contains("cut.vdb"), "{e}");
    }
    let mut flipped = bytes.clone();
    let at = flipped.len() - 3000;
    for b in &mut flipped[at..at + 64] {
        *b ^= 0x5a;
    }
    // Corrupt values may still decode; the reader must not panic or overrun.
    let _ = vdb_fluid::decode(Path::new("flipped.vdb"), &flipped);
    let bad = FluidFrame {
        dims: [4, 4, 4],
        voxel_size: 0.5,
        file_voxel_size: 0.5,
        grids: vec![],
        particles: Some(PointSet {
            pos: vec![[f32::NAN, 0.0, 0.0]],
            flag: vec![0],
            vectors: vec![],
        }),
    };
    assert!(vdb_fluid::encode(&bad)
        .unwrap_err()
        .to_string()
        .contains("finite"));
}

#[test]
fn corrupt_bytes_anywhere_give_an_error_or_a_frame_never_a_crash() {
    for name in ["half_blosc", "full_zip"] {
        let bytes = std::fs::read(data(&format!("blender_vdb/{name}.vdb"))).unwrap();
        let path = Path::new("corrupt.vdb");
        // 160 positions spread over the file, each byte set to three patterns.
        for k in 0..160 {
            let at = 60 + (bytes.len() - 61) * k / 160;
            for v in [0x00u8, 0xff, 0x7f] {
                let mut b = bytes.clone();
                b[at] = v;
                if let Err(e) = vdb_fluid::decode(path, &b) {
                    assert!(e.to_string().contains("corrupt.vdb"), "{e}");
                }
            }
        }
    }
}
