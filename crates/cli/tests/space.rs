//! `l0flow space build|at|sheet` as a user runs them, on the bundled 2D droplets space
//! (`data/droplets` A and B at (0, 0) and (1, 0), `data/droplets2d` for (0, 1), (1, 1) and
//! the simulated centre), and the bad inputs: a clear one-line error and nothing written.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use l0flow_core::io;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn l0flow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_l0flow"))
        .args(args)
        // .uni headers hold a write time: fixed, so that runs compare byte for byte.
        .env("SOURCE_DATE_EPOCH", "1700000000")
        .output()
        .expect("run l0flow")
}

fn ok(o: &Output) -> String {
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "l0flow failed: {e}");
    String::from_utf8_lossy(&o.stdout).into_owned() + &e
}

/// Exit ≠ 0, an `l0flow: error:` line mentioning `what`, no panic.
fn fails(o: &Output, what: &str) {
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "expected a failure: {e}");
    assert!(!e.contains("panicked"), "panic: {e}");
    let line = e
        .lines()
        .find(|l| l.starts_with("l0flow: error:"))
        .unwrap_or_else(|| panic!("no error line in {e:?}"));
    assert!(line.contains(what), "{line:?} should mention {what:?}");
}

fn scratch(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("l0flow-space-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).unwrap();
    p
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn takes() -> Vec<(String, PathBuf)> {
    let r = repo().join("data");
    vec![
        ("0,0".into(), r.join("droplets/A")),
        ("1,0".into(), r.join("droplets/B")),
        ("0,1".into(), r.join("droplets2d/s0_h1")),
        ("1,1".into(), r.join("droplets2d/s1_h1")),
    ]
}

fn take_args(t: &[(String, PathBuf)]) -> Vec<String> {
    t.iter()
        .flat_map(|(at, p)| ["--take".to_string(), format!("{at}={}", p.display())])
        .collect()
}

fn load(p: &Path) -> l0flow_core::Field4 {
    io::load(p, Default::default()).unwrap().field
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

/// The whole user path at 32³ × 32: a four-take grid built (12 registrations, resumed
/// after a lost one), the simulated centre made within the bar, an edge point the same
/// bytes as `interpolate` with both flows, a take's point the take, a run of frames the
/// bytes of the whole run, a sheet, and points outside the square refused.
#[test]
fn a_built_space_makes_the_centre_an_edge_and_a_take() {
    let dir = scratch("grid");
    let sp = dir.join("space");
    let t = takes();
    let mut args = vec!["space", "build", "-o", s(&sp)];
    let ta = take_args(&t);
    args.extend(ta.iter().map(String::as_str));
    ok(&l0flow(&args));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sp.join("space.json")).unwrap()).unwrap();
    assert_eq!(json["complete"], true);
    assert_eq!(json["layout"], "grid");
    assert_eq!(json["flows"].as_array().unwrap().len(), 12);
    assert!(json["flows"][0]["report"]["final_error"].is_number());

    // A build killed during its last registration goes on there, and only there.
    let mut j = json.clone();
    j["flows"].as_array_mut().unwrap().pop();
    j["complete"] = false.into();
    std::fs::write(sp.join("space.json"), serde_json::to_string(&j).unwrap()).unwrap();
    let out = ok(&l0flow(&[&["-v"], &args[..]].concat()));
    assert_eq!(out.matches("(made before)").count(), 11, "{out}");
    // The droplets takes hold one volume of liquid (1.01×): no word on schemes.
    assert!(!out.contains("note:"), "{out}");

    let out_dir = dir.join("out");
    let o = ok(&l0flow(&[
        "space",
        "at",
        s(&sp),
        "--at",
        "0.5,0.5",
        "--at",
        "0.3,0",
        "--at",
        "1,0",
        "-o",
        s(&out_dir),
    ]));
    assert!(
        o.contains("nearest") && o.contains("pair") && o.contains("take"),
        "{o}"
    );

    // The centre against the simulated take: under 0.3× the cross-fade's error.
    let truth = load(&repo().join("data/droplets2d/s0.5_h0.5"));
    let made = load(&out_dir.join("at_0.50_0.50/data"));
    let fields: Vec<_> = t.iter().map(|(_, p)| load(p)).collect();
    let refs: Vec<_> = fields.iter().collect();
    let fade = l0flow_core::space::cross_fade(&refs, &[0.25; 4]);
    let (e, ef) = (
        l0flow_core::kernels::metric::error(&made, &truth),
        l0flow_core::kernels::metric::error(&fade, &truth),
    );
    assert!(
        e <= 0.3 * ef,
        "centre: error {e} % against the cross-fade's {ef} %"
    );
    // Its drop is there: the simulated take's separate pieces mostly covered.
    let o = l0flow(&[
        "error",
        s(&out_dir.join("at_0.50_0.50/data")),
        s(&repo().join("data/droplets2d/s0.5_h0.5")),
        "--json",
    ]);
    ok(&o);
    let ej: serde_json::Value = serde_json::from_str(&String::from_utf8_lossy(&o.stdout)).unwrap();
    let recall = ej["initial_pieces"]["classes"][0]["recall"]
        .as_f64()
        .unwrap();
    let half = ej["initial_pieces"]["classes"][1]["half_covered"]
        .as_f64()
        .unwrap();
    assert!(
        recall >= 0.9 && half == 1.0,
        "centre pieces: recall {recall}, half covered {half}"
    );
    // Its drop holds the takes' weighted drop volume wherever every take has one.
    use l0flow_core::levelset::drops;
    let per_take: Vec<Vec<Vec<f64>>> = fields.iter().map(drops::frame_drop_volumes).collect();
    let per_take: Vec<&[Vec<f64>]> = per_take.iter().map(Vec::as_slice).collect();
    let want = drops::blended_drop_volumes(&per_take, &[0.25; 4]);
    let got = drops::frame_drop_volumes(&made);
    let kept = (0..want.len())
        .filter_map(|t| {
            // The frames where every take has as many drops: the in-between has them too.
            let m = per_take[0][t].len();
            let plain = m > 0 && per_take.iter().all(|v| v[t].len() == m);
            plain.then(|| (t, want[t].iter().find(|w| w.len() == m).expect("a target")))
        })
        .inspect(|(t, w)| {
            assert_eq!(
                got[*t].len(),
                w.len(),
                "frame {t}: drops {:?} for {w:?}",
                got[*t]
            );
            for (g, w) in got[*t].iter().zip(w.iter()) {
                assert!(
                    (g - w).abs() <= 0.01 * w + 0.5,
                    "frame {t}: drop {g} for {w}"
                );
            }
        })
        .count();
    assert!(kept >= 5, "{kept} frames with one drop in every take");

    // An edge point: `interpolate` with both flows, byte for byte.
    let ib = dir.join("interp");
    ok(&l0flow(&[
        "interpolate",
        s(&t[0].1),
        s(&t[1].1),
        "--flow-ab",
        s(&sp.join("flows/1-2.npz")),
        "--flow-ba",
        s(&sp.join("flows/2-1.npz")),
        "--alpha",
        "0.3",
        "-o",
        s(&ib),
    ]));
    let (a, b) = (
        files(&ib.join("alpha_0.30/data")),
        files(&out_dir.join("at_0.30_0.00/data")),
    );
    assert_eq!(a.len(), 32);
    assert!(a == b, "the edge point differs from interpolate's bytes");
    // A take's point: the take.
    assert!(load(&out_dir.join("at_1.00_0.00/data")).data() == load(&t[1].1).data());

    // A run of frames: those frames of the whole run, byte for byte.
    let part = dir.join("part");
    ok(&l0flow(&[
        "space",
        "at",
        s(&sp),
        "--at",
        "0.5,0.5",
        "--output-frames",
        "5..9",
        "-o",
        s(&part),
    ]));
    let (whole, some) = (
        files(&out_dir.join("at_0.50_0.50/data")),
        files(&part.join("at_0.50_0.50/data")),
    );
    assert_eq!(some.len(), 5);
    assert!(
        some.iter().all(|f| whole.contains(f)),
        "a run of frames differs from the whole run"
    );

    // The sheet.
    let png = dir.join("sheet.png");
    ok(&l0flow(&[
        "space",
        "sheet",
        s(&sp),
        "--frame",
        "6",
        "--points",
        "3x3",
        "-o",
        s(&png),
    ]));
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));

    // Points outside the square: an error naming the point and the hull, nothing written.
    let bad = dir.join("bad");
    for (p, what) in [
        ("1.5,0.5", "(1.5, 0.5)"),
        ("0.5", "parameter"),
        ("0.5,x", "0.5,x"),
    ] {
        fails(
            &l0flow(&[
                "space",
                "at",
                s(&sp),
                "--at",
                "0.2,0.2",
                "--at",
                p,
                "-o",
                s(&bad),
            ]),
            what,
        );
        assert!(!bad.exists(), "a refused point wrote {}", bad.display());
    }
    let o = l0flow(&["space", "at", s(&sp), "--at", "1.5,0.5", "-o", s(&bad)]);
    fails(&o, "s in [0, 1], h in [0, 1]");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Bad takes, manifests and spaces: a clear error before anything is written.
#[test]
fn bad_spaces_fail_cleanly_and_write_nothing() {
    let dir = scratch("bad");
    let out = dir.join("space");
    let t = takes();
    let a = format!("0,0={}", t[0].1.display());
    let b = format!("1,0={}", t[1].1.display());
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--take".into(), a.clone()], "at least two takes"),
        (
            vec![
                "--take".into(),
                a.clone(),
                "--take".into(),
                a.replace("0,0", "0,0"),
            ],
            "both at (0, 0)",
        ),
        (
            vec![
                "--take".into(),
                a.clone(),
                "--take".into(),
                format!("1={}", t[1].1.display()),
            ],
            "same parameters",
        ),
        (
            vec![
                "--take".into(),
                a.clone(),
                "--take".into(),
                "1,0=/no/such/take".into(),
            ],
            "/no/such/take",
        ),
        (
            vec![
                "--take".into(),
                a.clone(),
                "--take".into(),
                b.replace("1,0=", ""),
            ],
            "S,H=TAKE",
        ),
        (
            vec![
                "--take".into(),
                a.clone(),
                "--take".into(),
                b.clone(),
                "--take".into(),
                format!("2,0={}", t[2].1.display()),
            ],
            "on a line",
        ),
    ];
    for (takes, what) in cases {
        let mut args = vec![
            "space".to_string(),
            "build".into(),
            "-o".into(),
            s(&out).into(),
        ];
        args.extend(takes);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        fails(&l0flow(&args), what);
        assert!(!out.exists(), "a refused build wrote {}", out.display());
    }
    // Takes of different sizes.
    let small = dir.join("small");
    ok(&l0flow(&[
        "resample",
        s(&t[1].1),
        "--grid",
        "16x16x16x32",
        "-o",
        s(&small),
    ]));
    let o = l0flow(&[
        "space",
        "build",
        "-o",
        s(&out),
        "--take",
        &format!("0={}", t[0].1.display()),
        "--take",
        &format!("1={}", small.display()),
    ]);
    fails(&o, "share one grid");
    assert!(!out.exists());
    // Bad manifests.
    for (text, what) in [
        (
            "[[take]]\nat = [0, 0]\npath = \"a\"\ncolour = 1\n",
            "colour",
        ),
        (
            "scheme = \"best\"\n[[take]]\nat = 0\npath = \"a\"\n",
            "scheme",
        ),
        ("", "no takes"),
        ("[[take]]\nat = [0, 0, 0]\npath = \"a\"\n", "one or two"),
    ] {
        let m = dir.join("space.toml");
        std::fs::write(&m, text).unwrap();
        fails(&l0flow(&["space", "build", s(&m), "-o", s(&out)]), what);
        assert!(!out.exists());
    }
    // Not a space, and a space whose build did not finish.
    fails(
        &l0flow(&["space", "at", s(&dir), "--at", "0.5", "-o", s(&out)]),
        "not a space",
    );
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Takes that differ in how much liquid they hold (the dam break's blocks: B 1.34× A) and
/// a point between three of them: `space build` says that nearest carries one take's
/// liquid and which schemes carry every take's (not on a line: pairs carry both takes),
/// and `space at` reports the base, the fuller of two takes of one weight.
#[test]
fn a_space_of_takes_with_more_and_less_liquid_names_the_schemes_that_carry_it() {
    let dir = scratch("volumes");
    let r = repo().join("data/dambreak");
    let (a, b) = (r.join("A"), r.join("B"));
    let triangle = [
        format!("--take=0,0={}", a.display()),
        format!("--take=1,0={}", b.display()),
        format!("--take=0,1={}", a.display()),
    ];
    let cheap = ["--frames", "1..6", "--max-residual-iters", "1"];
    let sp = dir.join("space");
    let mut args = vec!["space", "build", "-o", s(&sp)];
    args.extend(triangle.iter().map(String::as_str));
    args.extend(cheap);
    let out = ok(&l0flow(&args));
    let note = out
        .lines()
        .find(|l| l.starts_with("l0flow: note:"))
        .unwrap_or_else(|| panic!("no note in {out}"));
    assert!(note.contains("the take at (1, 0) holds 1.3"), "{note}");
    assert!(
        note.contains("the take at (0, 0) (over its frames)"),
        "{note}"
    );
    assert!(
        note.contains("--scheme shared") && !note.contains("tensor"),
        "{note}"
    );
    // Nearest's base: the heaviest take, and of two of one weight the fuller (B).
    let out = dir.join("out");
    let o = ok(&l0flow(&[
        "space",
        "at",
        s(&sp),
        "--at",
        "0.375,0.25",
        "--at",
        "0.25,0.25",
        "-o",
        s(&out),
        "--format",
        "npy",
    ]));
    assert!(
        o.contains("(0.375, 0.25): ") && o.contains("(nearest from the take at (1, 0), "),
        "{o}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("space_at.json")).unwrap()).unwrap();
    let bases: Vec<_> = report["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p["weights"].clone(), p["base"].clone()))
        .collect();
    assert_eq!(
        bases,
        [
            (
                serde_json::json!([0.375, 0.375, 0.25]),
                serde_json::json!([1.0, 0.0])
            ),
            (
                serde_json::json!([0.5, 0.25, 0.25]),
                serde_json::json!([0.0, 0.0])
            ),
        ]
    );
    // Asked for shared, or on a line: nothing to say.
    let shared = dir.join("shared");
    let mut args = vec!["space", "build", "-o", s(&shared), "--scheme", "shared"];
    args.extend(triangle.iter().map(String::as_str));
    args.extend(cheap);
    assert!(!ok(&l0flow(&args)).contains("note:"));
    let line = dir.join("line");
    let mut args = vec!["space", "build", "-o", s(&line)];
    let pair = [
        format!("--take=0={}", a.display()),
        format!("--take=1={}", b.display()),
    ];
    args.extend(pair.iter().map(String::as_str));
    args.extend(cheap);
    assert!(!ok(&l0flow(&args)).contains("note:"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A one-parameter space from a manifest: the line's weights, `at_0.25/`, and the pair's
/// bytes at its point.
#[test]
fn a_manifest_space_on_a_line() {
    let dir = scratch("line");
    let t = takes();
    let m = dir.join("space.toml");
    std::fs::write(
        &m,
        format!(
            "[[take]]\nat = 0.0\npath = \"{}\"\n[[take]]\nat = 1.0\npath = \"{}\"\n[params]\nmax_residual_iters = 2\n",
            t[0].1.display(),
            t[1].1.display()
        ),
    )
    .unwrap();
    let sp = dir.join("line");
    ok(&l0flow(&["space", "build", s(&m), "-o", s(&sp)]));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sp.join("space.json")).unwrap()).unwrap();
    assert_eq!(json["layout"], "line");
    assert_eq!(json["params"]["max_residual_iters"], 2);
    let out = dir.join("out");
    ok(&l0flow(&[
        "space",
        "at",
        s(&sp),
        "--at",
        "0.25",
        "-o",
        s(&out),
        "--format",
        "npy",
    ]));
    assert!(out.join("at_0.25.npy").is_file());
    let ib = dir.join("interp");
    ok(&l0flow(&[
        "interpolate",
        s(&t[0].1),
        s(&t[1].1),
        "--flow-ab",
        s(&sp.join("flows/1-2.npz")),
        "--flow-ba",
        s(&sp.join("flows/2-1.npz")),
        "--alpha",
        "0.25",
        "-o",
        s(&ib),
        "--format",
        "npy",
    ]));
    assert!(
        std::fs::read(ib.join("alpha_0.25.npy")).unwrap()
            == std::fs::read(out.join("at_0.25.npy")).unwrap()
    );
    fails(
        &l0flow(&[
            "space",
            "at",
            s(&sp),
            "--at",
            "1.25",
            "-o",
            s(&dir.join("x")),
        ]),
        "s in [0, 1]",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A space registered on a coarser grid (`--grid`): a point between two takes is
/// `interpolate`'s frame-by-frame in-between with the pair's flows, byte for byte; a
/// point between three takes is refused, nothing written.
#[test]
fn a_space_registered_on_a_coarser_grid() {
    let dir = scratch("coarse");
    let t = takes();
    let sp = dir.join("space");
    ok(&l0flow(&[
        "space",
        "build",
        "--grid",
        "16x16x16x16",
        "-o",
        s(&sp),
        "--take",
        &format!("0,0={}", t[0].1.display()),
        "--take",
        &format!("1,0={}", t[1].1.display()),
        "--take",
        &format!("0,1={}", t[2].1.display()),
    ]));
    let out = dir.join("out");
    ok(&l0flow(&[
        "space",
        "at",
        s(&sp),
        "--at",
        "0.3,0",
        "--at",
        "0,1",
        "-o",
        s(&out),
    ]));
    let ib = dir.join("interp");
    ok(&l0flow(&[
        "interpolate",
        s(&t[0].1),
        s(&t[1].1),
        "--flow-ab",
        s(&sp.join("flows/1-2.npz")),
        "--flow-ba",
        s(&sp.join("flows/2-1.npz")),
        "--alpha",
        "0.3",
        "-o",
        s(&ib),
    ]));
    assert!(files(&ib.join("alpha_0.30/data")) == files(&out.join("at_0.30_0.00/data")));
    assert!(load(&out.join("at_0.00_1.00/data")).data() == load(&t[2].1).data());
    let bad = dir.join("bad");
    fails(
        &l0flow(&["space", "at", s(&sp), "--at", "0.2,0.2", "-o", s(&bad)]),
        "between 3 takes",
    );
    assert!(!bad.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A bundled take as a whole Blender UNI cache: its first `nt` frames' `phi_` and a FLIP
/// particle at the centre of every liquid cell (`pp_`), as a resumable bake holds them.
fn whole_take(src: &Path, dst: &Path, nt: u32) {
    use l0flow_core::io::mantaflow;
    let data = dst.join("data");
    std::fs::create_dir_all(&data).unwrap();
    for t in 1..=nt {
        let name = format!("phi_{t:04}.uni");
        std::fs::copy(src.join(&name), data.join(&name)).unwrap();
        let g = io::uni::read(&src.join(&name)).unwrap();
        let (dims, phi) = ([g.header.dim_x, g.header.dim_y, g.header.dim_z], g.data);
        let mut pos = Vec::new();
        for (i, &v) in phi.iter().enumerate() {
            if v < 0.0 {
                let (x, y, z) = (
                    i % dims[0],
                    (i / dims[0]) % dims[1],
                    i / (dims[0] * dims[1]),
                );
                pos.push([x as f32 + 0.5, y as f32 + 0.5, z as f32 + 0.5]);
            }
        }
        let flag = vec![0; pos.len()];
        let p = mantaflow::Particles { dims, pos, flag };
        mantaflow::write_particles(&data.join(format!("pp_{t:04}.uni")), &p).unwrap();
    }
}

/// The fraction of a point's particles that lie in its in-between's liquid (ψ < 1 cell).
fn particles_in_liquid(data: &Path, t: u32) -> (usize, f64) {
    use l0flow_core::io::mantaflow;
    let p = mantaflow::read_particles(&data.join(format!("pp_{t:04}.uni"))).unwrap();
    let g = io::uni::read(&data.join(format!("phi_{t:04}.uni"))).unwrap();
    let (dims, phi) = ([g.header.dim_x, g.header.dim_y, g.header.dim_z], g.data);
    let at = |q: &[f32; 3]| {
        let c = [0, 1, 2].map(|k| (q[k].floor().max(0.0) as usize).min(dims[k] - 1));
        phi[(c[2] * dims[1] + c[1]) * dims[0] + c[0]]
    };
    let inside = p.pos.iter().filter(|q| at(q) < 1.0).count();
    (p.pos.len(), inside as f64 / p.pos.len().max(1) as f64)
}

/// Points of a space of whole Blender caches are whole caches too: a take's point carries
/// the take's particles unmoved, a pair's point is `interpolate`'s whole cache, and a point
/// between three takes carries each take's particles into its in-between's liquid; the
/// level set is the one `--phi-only`-free `space at` writes for level sets alone.
#[test]
fn points_of_whole_caches_are_whole_caches() {
    let dir = scratch("whole");
    let r = repo().join("data");
    let src = [
        ("0,0", r.join("droplets/A")),
        ("1,0", r.join("droplets/B")),
        ("0,1", r.join("droplets2d/s0_h1")),
    ];
    let nt = 8;
    let mut args = vec!["-q".to_string(), "space".into(), "build".into()];
    for (k, (at, p)) in src.iter().enumerate() {
        let take = dir.join(format!("take{k}"));
        whole_take(p, &take, nt);
        args.extend(["--take".into(), format!("{at}={}", take.display())]);
    }
    let sp = dir.join("space");
    args.extend(["-o".into(), s(&sp).into()]);
    ok(&l0flow(
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
    ));
    let out = dir.join("out");
    ok(&l0flow(&[
        "-q",
        "space",
        "at",
        s(&sp),
        "--at",
        "0,0",
        "--at",
        "0.5,0",
        "--at",
        "0.25,0.5",
        "-o",
        s(&out),
    ]));
    // A take's point: the take's particles, all of them, where they were.
    let own = io::mantaflow::read_particles(&dir.join("take0/data/pp_0004.uni")).unwrap();
    let at_take =
        io::mantaflow::read_particles(&out.join("at_0.00_0.00/data/pp_0004.uni")).unwrap();
    assert_eq!(own.pos.len(), at_take.pos.len());
    assert!(own.pos.iter().zip(&at_take.pos).all(|(a, b)| a == b));
    // Three takes: each frame's particles in the in-between's liquid.
    let mid = out.join("at_0.25_0.50/data");
    for t in 1..=nt {
        let (n, inside) = particles_in_liquid(&mid, t);
        assert!(
            n > 100 && inside > 0.95,
            "frame {t}: {n} particles, {inside:.3} in the liquid"
        );
    }
    // The level sets are those of the level sets alone.
    let phi_only = dir.join("phi");
    ok(&l0flow(&[
        "-q",
        "space",
        "at",
        s(&sp),
        "--at",
        "0.25,0.5",
        "-o",
        s(&phi_only),
        "--format",
        "npy",
    ]));
    let whole = load(&mid);
    let alone = load(&phi_only.join("at_0.25_0.50.npy"));
    assert_eq!(whole.data(), alone.data());
    // A pair's point: interpolate's whole cache.
    let flows = sp.join("flows");
    let int = dir.join("interp");
    ok(&l0flow(&[
        "-q",
        "interpolate",
        s(&dir.join("take0")),
        s(&dir.join("take1")),
        "--flow-ab",
        s(&flows.join("1-2.npz")),
        "--flow-ba",
        s(&flows.join("2-1.npz")),
        "--alpha",
        "0.5",
        "-o",
        s(&int),
    ]));
    for t in [1, 4, nt] {
        let name = format!("pp_{t:04}.uni");
        let a = io::mantaflow::read_particles(&int.join("alpha_0.50/data").join(&name)).unwrap();
        let b = io::mantaflow::read_particles(&out.join("at_0.50_0.00/data").join(&name)).unwrap();
        assert_eq!(a, b, "frame {t}");
    }
    assert_eq!(
        load(&int.join("alpha_0.50/data")).data(),
        load(&out.join("at_0.50_0.00/data")).data()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
