//! OpenVDB input: Blender's caches read exactly as their `.uni` twins, half floats and zip
//! within half precision, sparse level sets (pyopenvdb/Houdini style) with the right sign
//! and scale, and bad files refused by name.

use std::path::{Path, PathBuf};

use l0flow_core::io::{self, vdb, LoadOptions};

fn here() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn fixtures() -> PathBuf {
    here().join("tests/data/vdb")
}

fn load(p: &Path) -> l0flow_core::Field4 {
    io::load(p, LoadOptions::default()).unwrap().field
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn blender_vdb_caches_equal_their_uni_twins() {
    let shared = here().join("../../../shared/data");
    if !shared.is_dir() {
        eprintln!("!!!!! ../shared/data is absent: skipping the shared VDB comparison !!!!!");
        return;
    }
    for v in ["A", "B"] {
        // phi-only VDBs (64 frames, float, blosc) against the UNI bake: bit-identical.
        let a = load(&shared.join(format!("mantaflow-vdb/droplets/{v}")));
        let b = load(&shared.join(format!("mantaflow/droplets/{v}")));
        assert_eq!(a.dims(), b.dims());
        assert_eq!(max_diff(a.data(), b.data()), 0.0, "droplets {v}");
        // Blender's untouched fluid_data file (every grid): its phi is frame 32.
        let orig = shared.join(format!("mantaflow-vdb/droplets/{v}/blender_original"));
        let o = io::load(&orig, LoadOptions::default()).unwrap();
        assert_eq!(o.source.first_frame, 32);
        assert_eq!(
            max_diff(o.field.data(), b.frame(31)),
            0.0,
            "droplets {v} frame 32"
        );
    }
}

#[test]
fn half_float_blosc_and_zip_caches_read_within_half_precision() {
    // Blender's default depth is 16 bits: |half − float| ≤ 0.00195 cells for phi in −7..5.
    let uni = load(&here().join("../../data/droplets/A"));
    for c in ["blender_half_blosc", "blender_half_zip"] {
        let a = io::load(&fixtures().join(c), LoadOptions::default()).unwrap();
        assert!(
            a.source.format.contains("half float"),
            "{}",
            a.source.format
        );
        assert_eq!(a.field.dims().nt, 1);
        let d = max_diff(a.field.data(), uni.frame(0));
        assert!(d <= 0.002, "{c}: {d}");
    }
}

#[test]
fn a_sparse_world_unit_level_set_reads_in_cells_with_its_inside_negative() {
    // pyopenvdb.createLevelSetSphere(radius 0.5, centre (0.1 f, 0, 0), voxel 0.05, half
    // width 3): a sphere of 10 cells moving 2 cells a frame, a band of ±3 voxels.
    let f = vdb::read(&fixtures().join("sparse_sphere/surface.0001.vdb")).unwrap();
    assert!(!f.mantaflow);
    assert!((f.band - 3.0).abs() < 0.1, "band {}", f.band);
    let at = |x: i32, y: i32, z: i32| {
        let (i, j, k) = (
            (x - f.origin[0]) as usize,
            (y - f.origin[1]) as usize,
            (z - f.origin[2]) as usize,
        );
        f.data[(k * f.dims[1] + j) * f.dims[0] + i]
    };
    // Centre (index 2, 0, 0): deep inside, filled with −band, not 0.
    assert!(at(2, 0, 0) < -2.9, "{}", at(2, 0, 0));
    // The surface crosses x = 2 + 10 between voxels 11 and 12 (values in cells).
    assert!((at(12, 0, 0) - 0.0).abs() < 0.6, "{}", at(12, 0, 0));
    assert!(at(10, 0, 0) < 0.0 && at(14, 0, 0) > 0.0);
    // As a sequence: three frames in the union of their boxes.
    let a = io::load(&fixtures().join("sparse_sphere"), LoadOptions::default()).unwrap();
    assert_eq!(a.field.dims().nt, 3);
    assert_eq!(a.source.first_frame, 1);
}

#[test]
fn bad_vdb_files_fail_cleanly() {
    let d = std::env::temp_dir().join(format!("l0flow-vdb-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let not = d.join("phi_0001.vdb");
    std::fs::write(&not, b"this is not a vdb file at all").unwrap();
    let e = vdb::read(&not).unwrap_err().to_string();
    assert!(e.contains("phi_0001.vdb") && e.contains("OpenVDB"), "{e}");
    let bytes =
        std::fs::read(fixtures().join("blender_half_zip/data/fluid_data_0001.vdb")).unwrap();
    let cut = d.join("phi_0002.vdb");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let e = vdb::read(&cut).unwrap_err().to_string();
    assert!(e.contains("phi_0002.vdb"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
}
