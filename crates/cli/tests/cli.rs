//! The `l0flow` binary as a user drives it: real data, and the bad-input suite (every bad
//! input gives exit code ≠ 0, a one-line message naming the file and the problem, and no
//! panic).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_l0flow"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn shared() -> Option<PathBuf> {
    let p = repo().join("../shared/data/mantaflow");
    if p.is_dir() {
        Some(p)
    } else {
        eprintln!(
            "!!!!! ../shared/data is absent: skipping the tests on the full shared data !!!!!"
        );
        None
    }
}

fn run(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    let mut c = bin();
    for a in args {
        c.arg(a);
    }
    c.output().expect("run l0flow")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A failure a user can act on: exit 1, one `l0flow: error:` line naming `what`, no panic.
fn assert_clean_failure(o: &Output, what: &str) {
    let e = stderr(o);
    assert!(
        !o.status.success(),
        "expected failure, got success; stderr: {e}"
    );
    assert!(!e.contains("panicked"), "panic: {e}");
    let line = e
        .lines()
        .find(|l| l.starts_with("l0flow: error:"))
        .unwrap_or_else(|| panic!("no error line in {e:?}"));
    assert!(
        line.contains(what),
        "error line {line:?} should mention {what:?}"
    );
}

/// A fresh folder for one test, removed when the test passes and kept when it fails, to
/// be looked at (every run used to leave its folders behind).
struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for Scratch {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

fn tmpdir(name: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("l0flow-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

/// Copies the bundled droplets A frames `first..=last` into a fresh folder.
fn copy_frames(dst: &Path, first: u32, last: u32) {
    std::fs::create_dir_all(dst).unwrap();
    for f in first..=last {
        let n = format!("phi_{f:04}.uni");
        std::fs::copy(repo().join("data/droplets/A").join(&n), dst.join(&n)).unwrap();
    }
}

#[test]
fn info_on_bundled_data() {
    let o = run(&[&"info", &repo().join("data/droplets/A")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("32 x 32 x 32 cells"), "{s}");
    assert!(s.contains("frames     32 (1 .. 32)"), "{s}");
    assert!(s.contains("-7 .. 5"), "{s}");
    assert!(s.contains("Real | Levelset"), "{s}");
    let o = run(&[
        &"info",
        &repo().join("data/droplets/A"),
        &"--json",
        &"--frames",
        &"3..10",
    ]);
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["frames"]["count"], 8);
    assert_eq!(j["frames"]["first"], 3);
}

#[test]
fn error_matches_numpy_on_real_pairs() {
    // Reference values from scripts/metric_check.py (numpy and an independent .uni reader).
    let mut cases = vec![
        (repo().join("data/droplets"), 1.685180),
        (repo().join("data/dambreak"), 7.301521),
    ];
    if let Some(s) = shared() {
        cases.push((s.join("droplets"), 2.173238));
        cases.push((s.join("dambreak"), 7.220192));
    }
    for (dir, want) in cases {
        let o = run(&[&"error", &dir.join("A"), &dir.join("B"), &"--json"]);
        assert!(o.status.success(), "{}", stderr(&o));
        let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let got = j["error"].as_f64().unwrap();
        assert!(
            (got - want).abs() / want < 1e-4 * 0.5 + 1e-6,
            "{}: {got} vs numpy {want}",
            dir.display()
        );
    }
}

#[test]
fn blender_cache_folder_with_data_subfolder_loads() {
    let d = tmpdir("cache");
    copy_frames(&d.join("data"), 1, 4);
    let o = run(&[&"info", &d, &"--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["dims"]["t"], 4);
}

#[test]
fn bad_inputs_fail_cleanly() {
    let d = tmpdir("bad");
    // Missing path.
    assert_clean_failure(&run(&[&"info", &d.join("nope")]), "no such file");
    // Truncated gzip.
    let trunc = d.join("trunc");
    copy_frames(&trunc, 1, 2);
    let p = trunc.join("phi_0002.uni");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    assert_clean_failure(&run(&[&"info", &trunc]), "phi_0002.uni");
    assert_clean_failure(&run(&[&"info", &trunc]), "gzip");
    // Bad magic (uncompressed file with another magic).
    let magic = d.join("magic");
    std::fs::create_dir_all(&magic).unwrap();
    std::fs::write(magic.join("phi_0001.uni"), b"XYZW and some more bytes").unwrap();
    assert_clean_failure(&run(&[&"info", &magic]), "magic");
    // Header dims that disagree with the payload.
    let hdr = d.join("hdr");
    std::fs::create_dir_all(&hdr).unwrap();
    let mut raw = vec![0u8; 292 + 4 * 8];
    raw[..4].copy_from_slice(b"MNT3");
    for (k, v) in [2i32, 2, 3, 17, 1, 4].iter().enumerate() {
        raw[4 + 4 * k..8 + 4 * k].copy_from_slice(&v.to_le_bytes());
    }
    std::fs::write(hdr.join("phi_0001.uni"), &raw).unwrap();
    assert_clean_failure(&run(&[&"info", &hdr]), "payload");
    // A missing frame in the middle.
    let gap = d.join("gap");
    copy_frames(&gap, 1, 5);
    std::fs::remove_file(gap.join("phi_0003.uni")).unwrap();
    assert_clean_failure(&run(&[&"info", &gap]), "phi_0003.uni");
    // A and B of different sizes.
    let (a4, a6) = (d.join("a4"), d.join("a6"));
    copy_frames(&a4, 1, 4);
    copy_frames(&a6, 1, 6);
    assert_clean_failure(&run(&[&"error", &a4, &a6]), "same size");
    // Empty folder, unknown file type, single .uni frame.
    let empty = d.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert_clean_failure(&run(&[&"info", &empty]), "no phi_####.uni");
    let txt = d.join("x.txt");
    std::fs::write(&txt, "hi").unwrap();
    assert_clean_failure(&run(&[&"info", &txt]), "unknown animation format");
    assert_clean_failure(
        &run(&[&"info", &a4.join("phi_0001.uni")]),
        "single .uni frame",
    );
}

fn write_npy_f32(path: &Path, shape: &[usize], data: &[f32]) {
    let shape_s = shape.iter().map(|s| format!("{s}, ")).collect::<String>();
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({shape_s}), }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut f = std::fs::File::create(path).unwrap();
    f.write_all(b"\x93NUMPY\x01\x00").unwrap();
    f.write_all(&(header.len() as u16).to_le_bytes()).unwrap();
    f.write_all(header.as_bytes()).unwrap();
    for v in data {
        f.write_all(&v.to_le_bytes()).unwrap();
    }
}

#[test]
fn nan_values_are_refused_unless_sanitized() {
    let d = tmpdir("nan");
    let mut data: Vec<f32> = (0..4 * 4 * 4 * 2).map(|i| (i % 7) as f32 - 3.0).collect();
    data[37] = f32::NAN;
    let p = d.join("nan.npy");
    write_npy_f32(&p, &[2, 4, 4, 4], &data);
    let o = run(&[&"info", &p]);
    assert_clean_failure(&o, "nan.npy");
    assert!(stderr(&o).contains("NaN"), "{}", stderr(&o));
    let o = run(&[&"info", &p, &"--sanitize"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("replaced 1 non-finite"));
    // Wrong dimensionality.
    let p3 = d.join("three.npy");
    write_npy_f32(&p3, &[4, 4, 4], &data[..64]);
    assert_clean_failure(&run(&[&"info", &p3]), "dimensions");
}

#[test]
fn register_interpolate_roundtrip_small_synthetic() {
    // Two balls in a 16⁴ box: B is A moved by +2 cells in x.
    let d = tmpdir("reg");
    let n = 16usize;
    let ball = |cx: f32| -> Vec<f32> {
        let mut v = Vec::with_capacity(n.pow(4));
        for _t in 0..n {
            for z in 0..n {
                for y in 0..n {
                    for x in 0..n {
                        let r = ((x as f32 - cx).powi(2)
                            + (y as f32 - 8.0).powi(2)
                            + (z as f32 - 8.0).powi(2))
                        .sqrt();
                        v.push((r - 4.5).clamp(-7.0, 5.0));
                    }
                }
            }
        }
        v
    };
    let (a, b) = (d.join("a.npy"), d.join("b.npy"));
    write_npy_f32(&a, &[n, n, n, n], &ball(6.0));
    write_npy_f32(&b, &[n, n, n, n], &ball(8.0));
    let flow = d.join("a2b.npz");
    let o = run(&[&"register", &a, &b, &"-o", &flow, &"--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value =
        serde_json::from_slice(&o.stdout).expect("stdout is the JSON report");
    assert!(
        report["final_error"].as_f64().unwrap() < 0.25 * report["initial_error"].as_f64().unwrap()
    );
    assert!(d.join("a2b.json").is_file());
    // error --flow reproduces the report's final error.
    let o = run(&[&"error", &a, &b, &"--flow", &flow, &"--json"]);
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!((j["error"].as_f64().unwrap() - report["final_error"].as_f64().unwrap()).abs() < 1e-9);
    // ... and the same separate-pieces measure as the report (one ball: no separate piece).
    assert_eq!(j["pieces"], report["pieces"]);
    assert_eq!(j["pieces"]["classes"][0]["pieces"], 0);
    assert_eq!(report["params"]["redistance"], true);
    let o = run(&[&"error", &a, &b, &"--flow", &flow, &"--per-frame"]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("B's separate pieces in W(A, u)"), "{text}");
    assert!(
        text.lines()
            .filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_digit()))
            .count()
            >= n,
        "{text}"
    );
    // interpolate writes a Blender-style .uni sequence that loads back.
    let out = d.join("out");
    let o = run(&[
        &"interpolate",
        &a,
        &b,
        &"--flow-ab",
        &flow,
        &"--alpha",
        &"0,0.5",
        &"-o",
        &out,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&[&"info", &out.join("alpha_0.50"), &"--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // α = 0 reproduces A exactly.
    let o = run(&[&"error", &out.join("alpha_0.00"), &a, &"--json"]);
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["error"].as_f64().unwrap(), 0.0);
    // The report says which scheme ran, with the per-frame volumes against their target.
    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("interpolate.json")).unwrap()).unwrap();
    assert_eq!(rep["scheme"], "material");
    assert_eq!(
        rep["alphas"][1]["volume_cells"].as_array().unwrap().len(),
        n
    );
    // By default each frame's liquid volume is held to (1 − α)·V_A + α·V_B.
    assert_eq!(rep["keep_volume"], true);
    let al = &rep["alphas"][1];
    let got = al["volume_cells"].as_array().unwrap();
    let want = al["volume_target"].as_array().unwrap();
    for (g, w) in got.iter().zip(want) {
        let (g, w) = (g.as_f64().unwrap(), w.as_f64().unwrap());
        assert!((g - w).abs() <= 0.01 * w + 1.0, "volume {g} against {w}");
    }
    // --no-keep-volume leaves it as made; --scheme scaled is recorded; the frame-by-frame
    // path gives the same frames.
    for (dir, extra) in [
        ("free", &["--no-keep-volume"][..]),
        ("scaled", &["--scheme", "scaled"][..]),
        ("stream", &["--stream"][..]),
    ] {
        let o_dir = d.join(dir);
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![
            &"interpolate",
            &a,
            &b,
            &"--flow-ab",
            &flow,
            &"--alpha",
            &"0.5",
            &"-o",
            &o_dir,
        ];
        for e in extra {
            args.push(e);
        }
        let o = run(&args);
        assert!(o.status.success(), "{dir}: {}", stderr(&o));
        if dir == "stream" {
            let o = run(&[
                &"error",
                &o_dir.join("alpha_0.50"),
                &out.join("alpha_0.50"),
                &"--json",
            ]);
            let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            assert!(j["error"].as_f64().unwrap() < 1e-3, "--stream differs");
            continue;
        }
        let rep: serde_json::Value =
            serde_json::from_slice(&std::fs::read(o_dir.join("interpolate.json")).unwrap())
                .unwrap();
        let al = &rep["alphas"][0];
        if dir == "free" {
            assert_eq!(rep["keep_volume"], false);
            assert_eq!(al["volume_cells"], al["volume_before_keep"]);
            assert!(al["level_set_offsets"].is_null());
        } else {
            assert_eq!(rep["scheme"], "scaled");
        }
    }
    // Previews: the register sheet, and float EXR slices with the deformation's channels.
    let sheet = d.join("reg.png");
    let o = run(&[
        &"register",
        &a,
        &b,
        &"-o",
        &d.join("again.npz"),
        &"--preview",
        &sheet,
        &"-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read(&sheet).unwrap().starts_with(b"\x89PNG"));
    let exr = d.join("exr");
    let o = run(&[
        &"preview",
        &a,
        &b,
        &"-o",
        &d.join("pv.png"),
        &"--columns",
        &"2",
        &"--exr",
        &exr,
        &"--flow",
        &flow,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let slices: Vec<_> = std::fs::read_dir(&exr)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(slices.len(), 4, "2 animations x 2 frames: {slices:?}");
    assert!(slices.iter().all(|p| std::fs::read(p)
        .unwrap()
        .starts_with(&[0x76, 0x2f, 0x31, 0x01])));
    // A flow of the wrong size is refused.
    let small = d.join("s.npy");
    write_npy_f32(&small, &[2, 2, 2, 2], &[1.0; 16]);
    assert_clean_failure(
        &run(&[&"error", &small, &small, &"--flow", &flow]),
        "flow is",
    );
    // A flow that is not a flow.
    assert_clean_failure(&run(&[&"error", &a, &b, &"--flow", &a]), "a.npy");
    // Unwritable / missing output folder.
    assert_clean_failure(
        &run(&[&"register", &a, &b, &"-o", &d.join("no/such/dir/f.npz")]),
        "does not exist",
    );
    // Bad parameters.
    let cfg = d.join("p.toml");
    std::fs::write(&cfg, "kapa = 2\n").unwrap();
    assert_clean_failure(
        &run(&[&"register", &a, &b, &"-o", &flow, &"--config", &cfg]),
        "p.toml",
    );
}

#[test]
fn ctrl_c_stops_cleanly_and_leaves_no_output() {
    let d = tmpdir("sigint");
    let flow = d.join("a2b.npz");
    let (a, b) = (
        repo().join("data/droplets/A"),
        repo().join("data/droplets/B"),
    );
    // Solves to 10⁻⁷ (each at its iteration cap) keep the run going well past the signal:
    // at the default tolerance it can end before it (1.2 s here).
    let child = bin()
        .args(["-q", "register"])
        .arg(&a)
        .arg(&b)
        .arg("-o")
        .arg(&flow)
        .args(["--tol", "1e-7"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(2500));
    let t0 = std::time::Instant::now();
    let killed = Command::new("kill")
        .arg("-INT")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(killed.success());
    let out = child.wait_with_output().unwrap();
    let waited = t0.elapsed().as_secs_f64();
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "stderr: {e}");
    assert!(e.contains("interrupted"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    assert!(waited < 5.0, "took {waited} s to stop");
    let left: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert!(left.is_empty(), "files left behind: {left:?}");
}

#[test]
fn a_field_without_a_surface_gets_a_warning() {
    let d = tmpdir("nosurface");
    let p = d.join("air.npy");
    write_npy_f32(&p, &[2, 4, 4, 4], &[5.0; 128]);
    let o = run(&[&"info", &p]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("warning") && e.contains("never change sign") && e.contains("air.npy"),
        "{e}"
    );
}

#[test]
fn production_resolution_solves_on_a_coarse_grid_and_applies_at_full_resolution() {
    let d = tmpdir("grid");
    let (a, b) = (
        repo().join("data/droplets/A"),
        repo().join("data/droplets/B"),
    );
    // Solve on 16⁴ for the 32⁴ pair.
    let flow = d.join("a2b.npz");
    let o = run(&[
        &"register",
        &a,
        &b,
        &"--grid",
        &"16x16x16x16",
        &"-o",
        &flow,
        &"--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rep: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rep["dims"]["nx"], 16);
    assert_eq!(rep["full_dims"]["nx"], 32);
    assert_eq!(rep["full_dims"]["nt"], 32);
    // The error at full resolution, streamed, with the full-resolution projection.
    let o = run(&[&"error", &a, &b, &"--flow", &flow, &"--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (e, e0) = (
        j["error"].as_f64().unwrap(),
        j["initial_error"].as_f64().unwrap(),
    );
    assert_eq!(j["dims"]["x"], 32);
    assert!((e0 - 1.685180).abs() < 1e-5, "initial error at 32⁴: {e0}");
    assert!(e < 0.2 * e0, "{e} vs initial {e0}");
    // interpolate writes full-resolution frames.
    let out = d.join("out");
    let o = run(&[
        &"interpolate",
        &a,
        &b,
        &"--flow-ab",
        &flow,
        &"--alpha",
        &"0.5",
        &"-o",
        &out,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&[&"info", &out.join("alpha_0.50"), &"--json"]);
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(info["dims"]["x"], 32, "{info}");
    assert_eq!(info["dims"]["t"], 32, "{info}");
    // Another resolution of B's domain: resample, then use it as B.
    let b24 = d.join("b24");
    let o = run(&[&"resample", &b, &"--grid", &"24x24x24x24", &"-o", &b24]);
    assert!(o.status.success(), "{}", stderr(&o));
    let flow24 = d.join("a2b24.npz");
    let o = run(&[
        &"register",
        &a,
        &b24,
        &"--grid",
        &"16x16x16x16",
        &"-o",
        &flow24,
        &"-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&[&"error", &a, &b24, &"--flow", &flow24, &"--json"]);
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["dims"]["x"], 24, "measured at B resolution");
    assert!(
        j["error"].as_f64().unwrap() < 0.3 * j["initial_error"].as_f64().unwrap(),
        "{j}"
    );
    let out24 = d.join("out24");
    let o = run(&[
        &"interpolate",
        &a,
        &b24,
        &"--flow-ab",
        &flow24,
        &"--alpha",
        &"0.5",
        &"-o",
        &out24,
        &"--format",
        &"npy",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out24.join("alpha_0.50.npy").is_file());
    // A flow applied to an animation of another size than its source is refused.
    assert_clean_failure(
        &run(&[
            &"interpolate",
            &b24,
            &b,
            &"--flow-ab",
            &flow,
            &"--alpha",
            &"0.5",
            &"-o",
            &out,
        ]),
        "flow maps a source of 32x32x32",
    );
    // Grids that cannot be one domain are refused, naming the file.
    let flat = d.join("flat");
    let o = run(&[&"resample", &b, &"--grid", &"32x16x32x32", &"-o", &flat]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean_failure(
        &run(&[
            &"register",
            &a,
            &flat,
            &"--grid",
            &"16x16x16x16",
            &"-o",
            &flow,
        ]),
        "proportions",
    );
    // Many projection passes with --grid (the full-resolution passes are capped at 16).
    let cfg = d.join("p.toml");
    std::fs::write(&cfg, "project_iters = 20\nmax_residual_iters = 1\n").unwrap();
    let o = run(&[
        &"register",
        &a,
        &b,
        &"--grid",
        &"8x8x8x8",
        &"--config",
        &cfg,
        &"-o",
        &flow,
        &"-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // A grid too large to hold is refused before anything is allocated.
    let o = run(&[
        &"register",
        &a,
        &b,
        &"--grid",
        &"1024x1024x1024x2",
        &"-o",
        &flow,
    ]);
    assert_clean_failure(&o, "GiB");
    // A malformed grid is a usage error (clap's exit code 2) that says the form.
    let o = run(&[&"register", &a, &b, &"--grid", &"16x16x16", &"-o", &flow]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("XxYxZxT") && !stderr(&o).contains("panicked"));
}

#[test]
fn a_coarse_grid_solve_runs_on_the_gpu_too() {
    // The solve of `register --grid` is the ordinary pipeline on the resampled grid, and
    // the full-resolution apply (error, interpolate) runs block by block on the backend:
    // both run on either backend and agree.
    let d = tmpdir("grid-gpu");
    let (a, b) = (
        repo().join("data/droplets/A"),
        repo().join("data/droplets/B"),
    );
    let reg = |backend: &str| {
        let f = d.join(format!("{backend}.npz"));
        let o = run(&[
            &"register",
            &a,
            &b,
            &"--grid",
            &"16x16x16x16",
            &"--method",
            &"l2",
            &"--backend",
            &backend,
            &"-o",
            &f,
            &"--json",
        ]);
        (o, f)
    };
    let (o, _) = reg("gpu");
    if !o.status.success() {
        let required = std::env::var("L0FLOW_REQUIRE_GPU").is_ok_and(|v| v == "1");
        assert!(!required, "L0FLOW_REQUIRE_GPU=1 but: {}", stderr(&o));
        eprintln!("!!!!! no GPU adapter: skipping ({})", stderr(&o).trim());
        return;
    }
    let g: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (o, f) = reg("cpu");
    assert!(o.status.success(), "{}", stderr(&o));
    let c: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (eg, ec) = (
        g["final_error"].as_f64().unwrap(),
        c["final_error"].as_f64().unwrap(),
    );
    assert!((eg - ec).abs() <= 1e-3 * ec, "GPU {eg} vs CPU {ec}");
    assert_eq!(g["full_dims"], c["full_dims"]);
    let err = |backend: &str| {
        let o = run(&[
            &"error",
            &a,
            &b,
            &"--flow",
            &f,
            &"--backend",
            &backend,
            &"--json",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        j["error"].as_f64().unwrap()
    };
    let (eg, ec) = (err("gpu"), err("cpu"));
    assert!(
        (eg - ec).abs() <= 1e-3 * ec.max(1e-3),
        "W(A, u) at 32⁴: GPU {eg} vs CPU {ec}"
    );
    // The full-resolution in-between, on each backend, as .npy to compare.
    let between = |backend: &str| {
        let out = d.join(format!("between-{backend}"));
        let o = run(&[
            &"interpolate",
            &a,
            &b,
            &"--flow-ab",
            &f,
            &"--alpha",
            &"0.5",
            &"--format",
            &"npy",
            &"--backend",
            &backend,
            &"-o",
            &out,
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        out.join("alpha_0.50.npy")
    };
    let (pg, pc) = (between("gpu"), between("cpu"));
    let o = run(&[&"error", &pg, &pc, &"--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let e = j["error"].as_f64().unwrap();
    assert!(
        e < 1e-3,
        "the GPU and CPU in-betweens differ on {e} % of the domain"
    );
}

#[test]
fn the_experiment_harness_runs_at_16() {
    // issue 8's harness at 16⁴ (the bundled droplets pair resampled), so it does not rot.
    let d = tmpdir("experiment");
    let o = run(&[
        &"experiment",
        &repo().join("data/droplets"),
        &"--grid",
        &"16x16x16x16",
        &"--kappas",
        &"1.5,2",
        &"-o",
        &d,
        &"-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(d.join("results.md")).unwrap();
    for section in [
        "Table 1",
        "Table 2",
        "Figure 3",
        "simulated in-between",
        "paper's Table 1",
    ] {
        assert!(md.contains(section), "results.md lacks {section}");
    }
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("results.json")).unwrap()).unwrap();
    let rows = j["table1"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "both directions");
    for r in rows {
        let f = |k: &str| r[k].as_f64().unwrap();
        assert!(f("l2") < f("initial") && f("l0") < f("initial"), "{r}");
        // The projection keeps only passes that lower the error.
        assert!(f("l0_projected") <= f("l0"), "{r}");
    }
    assert_eq!(j["kappa_curves"].as_array().unwrap().len(), 2);
    let mid = &j["alpha05_vs_simulated"][0];
    assert!(
        mid["two_way"].as_f64().unwrap() < mid["a"].as_f64().unwrap(),
        "{mid}"
    );
    for png in [
        "kappa_convergence.png",
        "droplets_l2_vs_l0.png",
        "droplets_alpha_sweep.png",
        "droplets_alpha05_vs_simulated.png",
    ] {
        let bytes = std::fs::read(d.join(png)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{png}");
    }
}

#[test]
fn meshes_are_written_per_frame_for_blender() {
    let d = tmpdir("mesh");
    let a = repo().join("data/droplets/A");
    let o = run(&[&"mesh", &a, &"--frames", &"3..5", &"-o", &d]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in 3..=5 {
        let obj = std::fs::read_to_string(d.join(format!("mesh_{f:04}.obj"))).unwrap();
        assert!(obj.lines().filter(|l| l.starts_with("v ")).count() > 100);
        assert!(obj.lines().any(|l| l.starts_with("f ")));
        // Blender's default domain: every vertex within the 2 m cube at the origin.
        for l in obj.lines().filter(|l| l.starts_with("v ")) {
            for c in l[2..].split(' ') {
                let v: f32 = c.parse().unwrap();
                assert!(v.abs() <= 1.0, "{l}");
            }
        }
    }
    let o = run(&[&"mesh", &a, &"--format", &"ply", &"-o", &d.join("ply")]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read(d.join("ply/mesh_0001.ply"))
        .unwrap()
        .starts_with(b"ply\n"));
    assert_clean_failure(
        &run(&[&"mesh", &a, &"--format", &"npy", &"-o", &d]),
        "obj or ply",
    );
}

#[test]
fn interpolate_writes_openvdb_for_blender_and_houdini() {
    // Two balls in a 16⁴ box, B moved by +2 cells in x, and the flow between them.
    let d = tmpdir("vdb");
    let n = 16usize;
    let ball = |cx: f32| -> Vec<f32> {
        let mut v = Vec::with_capacity(n.pow(4));
        for _t in 0..n {
            for z in 0..n {
                for y in 0..n {
                    for x in 0..n {
                        let r = ((x as f32 - cx).powi(2)
                            + (y as f32 - 8.0).powi(2)
                            + (z as f32 - 8.0).powi(2))
                        .sqrt();
                        v.push((r - 4.5).clamp(-7.0, 5.0));
                    }
                }
            }
        }
        v
    };
    let (a, b) = (d.join("a.npy"), d.join("b.npy"));
    write_npy_f32(&a, &[n, n, n, n], &ball(6.0));
    write_npy_f32(&b, &[n, n, n, n], &ball(8.0));
    let flow = d.join("a2b.npz");
    let o = run(&[&"register", &a, &b, &"-o", &flow, &"--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let interp = |out: &Path, extra: &[&str]| {
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![
            &"interpolate",
            &a,
            &b,
            &"--flow-ab",
            &flow,
            &"--alpha",
            &"0.5",
            &"-o",
        ];
        args.push(&out);
        for e in extra {
            args.push(e);
        }
        run(&args)
    };
    let info = |p: &Path| {
        let o = run(&[&"info", &p]);
        assert!(o.status.success(), "{}", stderr(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };

    // Blender's layout: alpha_0.50/data/fluid_data_####.vdb, the same values as the .uni.
    let (uni, vdb) = (d.join("uni"), d.join("vdb"));
    assert!(interp(&uni, &[]).status.success());
    let o = interp(&vdb, &["--format", "vdb"]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in 1..=n {
        assert!(vdb
            .join(format!("alpha_0.50/data/fluid_data_{f:04}.vdb"))
            .is_file());
    }
    let text = info(&vdb.join("alpha_0.50"));
    assert!(
        text.contains("OpenVDB (grid phi, float, mantaflow)"),
        "{text}"
    );
    assert!(text.contains("16 x 16 x 16"), "{text}");
    let o = run(&[
        &"error",
        &uni.join("alpha_0.50"),
        &vdb.join("alpha_0.50"),
        &"--json",
    ]);
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["error"].as_f64(), Some(0.0), "{j}");

    // Houdini's: surface.####.vdb, half floats, zip, frame by frame.
    let sparse = d.join("sparse");
    let o = interp(
        &sparse,
        &[
            "--format",
            "vdb",
            "--vdb-layout",
            "sparse",
            "--vdb-half",
            "--vdb-compression",
            "zip",
            "--stream",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(sparse.join("alpha_0.50/surface.0001.vdb").is_file());
    let text = info(&sparse.join("alpha_0.50"));
    assert!(text.contains("half float, sparse"), "{text}");

    // An OpenVDB input's grid goes on to the output: resample the Blender layout.
    let small = d.join("small");
    let o = run(&[
        &"resample",
        &vdb.join("alpha_0.50"),
        &"--grid",
        &"8x8x8x16",
        &"--format",
        &"vdb",
        &"-o",
        &small,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = info(&small);
    assert!(text.contains("8 x 8 x 8"), "{text}");

    // Bad options and an output that cannot be written fail cleanly.
    assert_clean_failure(
        &interp(&d.join("x"), &["--format", "vdb", "--cell-size", "0"]),
        "--cell-size",
    );
    assert_clean_failure(
        &run(&[
            &"resample",
            &vdb.join("alpha_0.50"),
            &"--grid",
            &"8x16x16x16",
            &"--format",
            &"vdb",
            &"-o",
            &d.join("y"),
        ]),
        "cubic",
    );
    // A folder where frame 3 should go: that frame cannot be renamed into place.
    let blocked = d.join("blocked");
    let data = blocked.join("alpha_0.50/data");
    std::fs::create_dir_all(data.join("fluid_data_0003.vdb/x")).unwrap();
    assert_clean_failure(
        &interp(&blocked, &["--format", "vdb"]),
        "fluid_data_0003.vdb",
    );
    let partial: Vec<_> = std::fs::read_dir(&data)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".partial"))
        .collect();
    assert!(partial.is_empty(), "half-written files left: {partial:?}");
}

#[test]
fn output_frames_are_the_bytes_of_a_whole_run() {
    // `interpolate --output-frames` (a render farm's job) writes those frames of the whole
    // in-between byte for byte: OpenVDB (its UUID is a hash of the contents) and .uni with
    // SOURCE_DATE_EPOCH fixing the header's write time.
    let d = tmpdir("output-frames");
    let (a, b) = (
        repo().join("data/droplets/A"),
        repo().join("data/droplets/B"),
    );
    let (fab, fba) = (d.join("a2b.npz"), d.join("b2a.npz"));
    for (src, dst, f) in [(&a, &b, &fab), (&b, &a, &fba)] {
        let o = run(&[&"register", src, dst, &"--grid", &"16x16x16x16", &"-o", f]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let make = |format: &str, out: &Path, frames: Option<&str>| {
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![
            &"interpolate",
            &a,
            &b,
            &"--flow-ab",
            &fab,
            &"--flow-ba",
            &fba,
            &"--alpha",
            &"0.5",
            &"--format",
        ];
        args.push(&format);
        args.extend([&"-o" as &dyn AsRef<std::ffi::OsStr>, &out]);
        let fr;
        if let Some(r) = frames {
            fr = r.to_string();
            args.push(&"--output-frames");
            args.push(&fr);
        }
        let o = bin()
            .args(args.iter().map(|a| a.as_ref()))
            .env("SOURCE_DATE_EPOCH", "1700000000")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
    };
    for (format, name) in [("vdb", "fluid_data"), ("uni", "phi")] {
        let (whole, part) = (
            d.join(format!("whole-{format}")),
            d.join(format!("part-{format}")),
        );
        make(format, &whole, None);
        make(format, &part, Some("7..13"));
        let ext = if format == "vdb" { "vdb" } else { "uni" };
        let dir = |o: &Path| o.join("alpha_0.50/data");
        let written: Vec<_> = std::fs::read_dir(dir(&part))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(written.len(), 7, "{format}: {written:?}");
        for n in 7..=13 {
            let f = format!("{name}_{n:04}.{ext}");
            let (x, y) = (
                std::fs::read(dir(&part).join(&f)).unwrap(),
                std::fs::read(dir(&whole).join(&f)).unwrap(),
            );
            assert!(x == y, "{format}: {f} differs from the whole run's");
        }
        // Each run reports the volumes of the frames it made, under its own name.
        let report = |p: PathBuf| -> serde_json::Value {
            serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap()
        };
        let (rw, rp) = (
            report(whole.join("interpolate.json")),
            report(part.join("interpolate_0007-0013.json")),
        );
        let (aw, ap) = (&rw["alphas"][0], &rp["alphas"][0]);
        assert_eq!(aw["frames"].as_array().unwrap().len(), 32);
        assert_eq!(ap["frames"], serde_json::json!([7, 8, 9, 10, 11, 12, 13]));
        for key in ["volume_cells", "volume_before_keep", "volume_target"] {
            assert_eq!(
                ap[key].as_array().unwrap()[..],
                aw[key].as_array().unwrap()[6..13],
                "{format}: {key}"
            );
        }
    }
    // Frames outside the in-between, and npy, are refused.
    let o = run(&[
        &"interpolate",
        &a,
        &b,
        &"--flow-ab",
        &fab,
        &"--alpha",
        &"0.5",
        &"--output-frames",
        &"30..40",
        &"-o",
        &d.join("bad"),
    ]);
    assert_clean_failure(&o, "output-frames");
    assert!(stderr(&o).contains("1..32"), "{}", stderr(&o));
}
