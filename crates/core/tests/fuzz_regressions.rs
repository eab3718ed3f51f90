//! Replays every fuzz seed and every saved crash input (`fuzz/seeds/<target>/`,
//! `fuzz/regressions/<target>/`) through the decoder that target fuzzes: each must give a
//! value or an error, never a panic or an abort. Runs on stable, in CI; the fuzzing
//! itself (`fuzz/run.sh`, nightly) is in docs/fuzzing.md.

use std::path::{Path, PathBuf};

use l0flow_core::io::{npy, uni, vdb};

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz")
}

fn inputs(target: &str) -> Vec<PathBuf> {
    let mut files = Vec::new();
    for kind in ["seeds", "regressions"] {
        let Ok(dir) = std::fs::read_dir(fuzz_dir().join(kind).join(target)) else {
            continue;
        };
        files.extend(dir.map(|e| e.unwrap().path()));
    }
    files.sort();
    assert!(!files.is_empty(), "no fuzz inputs for {target}");
    files
}

/// Decodes every input of `target`; returns how many were accepted.
fn replay<T, E: std::fmt::Display>(
    target: &str,
    decode: impl Fn(&Path, &[u8]) -> Result<T, E>,
) -> usize {
    let mut ok = 0;
    for f in inputs(target) {
        let bytes = std::fs::read(&f).unwrap();
        match decode(&f, &bytes) {
            Ok(_) => ok += 1,
            // Errors say what is wrong in one line.
            Err(e) => {
                let msg = e.to_string();
                assert!(
                    !msg.is_empty() && !msg.contains('\n'),
                    "{}: {msg:?}",
                    f.display()
                );
            }
        }
    }
    ok
}

#[test]
fn uni_inputs_decode_or_fail_cleanly() {
    assert!(
        replay("uni", uni::decode) >= 3,
        "the real and hand-made seeds decode"
    );
}

#[test]
fn npy_field_inputs_decode_or_fail_cleanly() {
    assert!(replay("npy_field", npy::decode_field) >= 4);
}

#[test]
fn flow_inputs_decode_or_fail_cleanly() {
    assert!(replay("flow", npy::decode_flow) >= 3);
}

#[test]
fn vdb_inputs_decode_or_fail_cleanly() {
    // The seeds are cut Blender caches and a sparse sphere: errors, or a frame.
    replay("vdb", vdb::decode_bytes);
}

#[test]
fn a_header_that_claims_more_data_than_the_file_holds_is_refused() {
    let f = fuzz_dir().join("regressions/npy_field/huge_shape.npy");
    let e = npy::decode_field(&f, &std::fs::read(&f).unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("huge_shape.npy") && e.contains("declares"),
        "{e}"
    );
    let f = fuzz_dir().join("regressions/uni/huge_dims.uni");
    let e = uni::decode(&f, &std::fs::read(&f).unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("huge_dims.uni") && e.contains("truncated"),
        "{e}"
    );
}

#[test]
fn a_deeply_nested_header_is_refused_before_parsing() {
    let f = fuzz_dir().join("regressions/npy_field/slow_nested_header.npy");
    let e = npy::decode_field(&f, &std::fs::read(&f).unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("nested"), "{e}");
}
