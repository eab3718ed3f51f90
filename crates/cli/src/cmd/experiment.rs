//! `l0flow experiment PAIR… -o DIR`: the paper's evaluation on real data — Table 1 and
//! Table 2 analogues, the κ convergence plot (Figure 3), and contact sheets (Figures 4–9) —
//! written as `DIR/results.md`, `DIR/results.json` and PNGs (docs/experiments/).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use l0flow_core::io::preview::{self, SheetOptions};
use l0flow_core::pipeline::Registration;
use l0flow_core::report::Report;
use l0flow_core::{interpolate, levelset, resolution, Dims, Field4, Method, Params};
use plotters::prelude::*;

use super::register::RegisterJob;
use super::{ensure_dir, load_pair, LoadArgs};
use crate::backend::{with_backend, BackendChoice};
use crate::output::Verbosity;

#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Pair folders, each holding A/ and B/ (default: the bundled droplets and dam break).
    pub pairs: Vec<PathBuf>,
    /// Output folder.
    #[arg(short, long, default_value = "l0flow-experiment")]
    pub output: PathBuf,
    /// Solve on this grid (XxYxZxT) instead of the data's: the inputs are resampled onto it.
    #[arg(long, value_name = "XxYxZxT", value_parser = resolution::parse_grid)]
    pub grid: Option<Dims>,
    /// κ values of the convergence plot (Figure 3), on the first pair, A→B. (With the
    /// default `l0_levels` = 1 κ acts on the finest level only; the paper's Figure 3
    /// varied it on every level.)
    #[arg(long, value_delimiter = ',', default_value = "1,1.2,1.5,2")]
    pub kappas: Vec<f32>,
    /// Frame of the α sweep (0-based; default: the middle frame).
    #[arg(long)]
    pub frame: Option<usize>,
    /// Compute backend.
    #[arg(long, value_enum, default_value_t = BackendChoice::Cpu)]
    pub backend: BackendChoice,
}

/// The paper's Table 1 (64⁴, its own metric implementation): initial, L2, L0.
const PAPER_TABLE1: [(&str, &str, f64, f64, f64); 4] = [
    ("droplets", "A→B", 4.1207, 1.1113, 0.9440),
    ("droplets", "B→A", 3.9823, 1.9747, 1.8369),
    ("dam break", "A→B", 4.0991, 0.6768, 0.6082),
    ("dam break", "B→A", 5.0944, 1.5366, 1.3622),
];

/// Plot text needs a font: DejaVu Sans is compiled in (licence: assets/DejaVuSans.LICENSE)
/// so that plots render the same on a machine without system fonts.
static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

#[derive(serde::Serialize)]
struct Row {
    pair: String,
    direction: String,
    dims: Dims,
    initial: f64,
    l2: f64,
    l0: f64,
    l0_projected: f64,
    /// L0 + projection on the inputs as stored (no re-distancing).
    l0_stored: f64,
    seconds_l2: f64,
    seconds_l0: f64,
    /// The target's separate pieces covered: volume-weighted recall (≥ 8 cells) and the
    /// share of pieces of ≥ 32 cells at least half covered, for L2, L0 and L0 as stored.
    pieces_l2: PieceCols,
    pieces_l0: PieceCols,
    pieces_l0_stored: PieceCols,
}

/// The two piece figures a table shows (docs/method.md §6).
#[derive(serde::Serialize, Clone, Copy)]
struct PieceCols {
    recall_8: Option<f64>,
    half_covered_32: Option<f64>,
}

impl PieceCols {
    fn of(m: &l0flow_core::levelset::PieceMeasure) -> Self {
        PieceCols {
            recall_8: m.class(8).and_then(|c| c.recall),
            half_covered_32: m.class(32).and_then(|c| c.half_covered),
        }
    }

    fn of_report(r: &Report) -> Self {
        r.pieces.as_ref().map_or(
            PieceCols {
                recall_8: None,
                half_covered_32: None,
            },
            Self::of,
        )
    }

    fn cell(&self) -> String {
        let pct = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{:.0}", 100.0 * v));
        format!("{} / {}", pct(self.recall_8), pct(self.half_covered_32))
    }
}

/// An in-between at α = 0.5 against the simulation of the in-between parameters.
#[derive(serde::Serialize)]
struct MidRow {
    pair: String,
    a: f64,
    b: f64,
    cross_fade: f64,
    one_way: f64,
    two_way: f64,
    pieces_cross_fade: PieceCols,
    pieces_two_way: PieceCols,
    /// The paper's scaled warp, two-way, for comparison.
    two_way_scaled: f64,
    pieces_two_way_scaled: PieceCols,
}

fn register(
    backend: BackendChoice,
    s: &Field4,
    t: &Field4,
    params: &Params,
    v: Verbosity,
) -> anyhow::Result<Registration> {
    with_backend(
        backend,
        RegisterJob {
            source: std::borrow::Cow::Borrowed(s),
            target: std::borrow::Cow::Borrowed(t),
            params,
            verbosity: v,
            profile: false,
            events: None,
        },
    )
}

fn load(pair: &Path, grid: Option<Dims>) -> anyhow::Result<(Field4, Field4)> {
    let (a, b) = (pair.join("A"), pair.join("B"));
    match grid {
        None => {
            let (fa, fb) = load_pair(&LoadArgs::default(), &a, &b)?;
            Ok((fa.field, fb.field))
        }
        Some(g) => {
            let la = LoadArgs::default();
            let (mut ra, mut rb) = (la.reader(&a)?, la.reader(&b)?);
            Ok((
                resolution::downsample(&mut ra, g)?,
                resolution::downsample(&mut rb, g)?,
            ))
        }
    }
}

fn pair_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

/// Table 2: per level and residual iteration, error, factor and seconds, L0 next to L2.
fn table2(l0: &Report, l2: &Report) -> String {
    let mut s = String::from(
        "| level | iteration | L0 error % | L0 factor | L0 s | L2 error % | L2 factor | L2 s |\n|---|---|---|---|---|---|---|---|\n",
    );
    for (a, b) in l0.levels.iter().zip(&l2.levels) {
        let d = a.dims;
        let n = a.iterations.len().max(b.iterations.len());
        for k in 0..n {
            let cell = |r: Option<&l0flow_core::report::IterationReport>| match r {
                Some(it) => format!(
                    "{:.4}{} | {:.1}% | {:.2}",
                    it.error,
                    if it.accepted { "" } else { " (discarded)" },
                    100.0 * it.factor,
                    it.seconds
                ),
                None => "| | ".into(),
            };
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} |",
                if k == 0 {
                    format!("{}x{}x{}x{}", d.nx, d.ny, d.nz, d.nt)
                } else {
                    String::new()
                },
                k + 1,
                cell(a.iterations.get(k)),
                cell(b.iterations.get(k))
            );
        }
    }
    s
}

/// Error after every residual iteration, across levels (the x axis of Figure 3).
fn curve(r: &Report) -> Vec<(f64, f64)> {
    let mut out = vec![(0.0, r.initial_error)];
    let mut k = 0.0;
    for lv in &r.levels {
        for it in &lv.iterations {
            k += 1.0;
            out.push((k, it.error));
        }
    }
    out
}

/// Figure 3: error against iteration for each κ, as a PNG.
fn plot_kappas(path: &Path, curves: &[(f32, Vec<(f64, f64)>)]) -> anyhow::Result<()> {
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    let (w, h) = (720u32, 440u32);
    let mut rgb = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        let x_max = curves
            .iter()
            .flat_map(|(_, c)| c.iter().map(|p| p.0))
            .fold(1.0, f64::max);
        let y: Vec<f64> = curves
            .iter()
            .flat_map(|(_, c)| c.iter().map(|p| p.1))
            .collect();
        let y_min = y.iter().cloned().fold(f64::INFINITY, f64::min).max(1e-6);
        let y_max = y.iter().cloned().fold(0.0, f64::max).max(y_min * 10.0);
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Error vs residual iteration (all levels), L0",
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..x_max, (y_min * 0.8..y_max * 1.25).log_scale())
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        chart
            .configure_mesh()
            .x_desc("residual iteration")
            .y_desc("error (% of the 4D domain)")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        let colours = [RED, BLUE, GREEN, MAGENTA, CYAN, BLACK];
        for (i, (kappa, c)) in curves.iter().enumerate() {
            let col = colours[i % colours.len()];
            chart
                .draw_series(LineSeries::new(c.iter().cloned(), col.stroke_width(2)))
                .map_err(|e| anyhow::anyhow!("plot: {e}"))?
                .label(format!("κ = {kappa}"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col));
            chart
                .draw_series(c.iter().map(|&p| Circle::new(p, 3, col.filled())))
                .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        root.present().map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    }
    preview::write_png(path, w as usize, h as usize, &rgb)?;
    Ok(())
}

pub fn run(a: ExperimentArgs, v: Verbosity) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let pairs = if a.pairs.is_empty() {
        let root = super::demo::bundled_data();
        let data = root.parent().context("bundled data folder")?.to_path_buf();
        vec![data.join("droplets"), data.join("dambreak")]
    } else {
        a.pairs.clone()
    };
    ensure_dir(&a.output)?;
    let quiet = Verbosity::Quiet;
    let l2_params = Params {
        method: Method::L2,
        project: false,
        ..Params::default()
    };
    let l0_params = Params::default();
    let l0_stored_params = Params {
        redistance: false,
        ..Params::default()
    };
    let mut rows = Vec::new();
    let mut md = String::new();
    let mut first_reports: Option<(Report, Report)> = None;
    let mut sheets = Vec::new();
    let mut mids: Vec<MidRow> = Vec::new();
    for pair in &pairs {
        let name = pair_name(pair);
        let (fa, fb) = load(pair, a.grid)?;
        let d = fa.dims();
        // About 128 pixels a tile, whatever the grid: small PNGs to commit.
        let sheet = SheetOptions {
            scale: (128 / d.nx.max(d.nz)).max(1),
            ..SheetOptions::default()
        };
        let mut l0_flows = Vec::new();
        for (dir, s, t) in [("A→B", &fa, &fb), ("B→A", &fb, &fa)] {
            if v != Verbosity::Quiet {
                eprintln!("== {name} {dir} ({d}): L2, L0 + projection, L0 as stored");
            }
            let r2 = register(a.backend, s, t, &l2_params, quiet)?;
            let r0 = register(a.backend, s, t, &l0_params, quiet)?;
            let r0s = register(a.backend, s, t, &l0_stored_params, quiet)?;
            let l0 = r0
                .report
                .projection
                .as_ref()
                .map_or(r0.report.final_error, |p| p.error_before);
            rows.push(Row {
                pair: name.clone(),
                direction: dir.into(),
                dims: d,
                initial: r0.report.initial_error,
                l2: r2.report.final_error,
                l0,
                l0_projected: r0.report.final_error,
                l0_stored: r0s.report.final_error,
                seconds_l2: r2.report.seconds,
                seconds_l0: r0.report.seconds,
                pieces_l2: PieceCols::of_report(&r2.report),
                pieces_l0: PieceCols::of_report(&r0.report),
                pieces_l0_stored: PieceCols::of_report(&r0s.report),
            });
            if first_reports.is_none() {
                first_reports = Some((r0.report.clone(), r2.report.clone()));
            }
            if dir == "A→B" {
                // Figures 4–8: source, W(source, u) for L2 and for L0, target (α = 1).
                let (w2, w0) = (r2.warped(s), r0.warped(s));
                let p = a.output.join(format!("{name}_l2_vs_l0.png"));
                preview::contact_sheet(
                    &p,
                    &[("source A", s), ("L2", &w2), ("L0", &w0), ("target B", t)],
                    &sheet,
                )?;
                sheets.push(p);
            }
            l0_flows.push(r0.u);
        }
        // Against the simulated in-between, when the pair has one (datagen's variant M).
        if pair.join("M").is_dir() {
            let fm = match a.grid {
                None => LoadArgs::default().load(&pair.join("M"))?.field,
                Some(g) => {
                    resolution::downsample(&mut LoadArgs::default().reader(&pair.join("M"))?, g)?
                }
            };
            anyhow::ensure!(
                fm.dims() == d,
                "{}: M is {} but A is {d}",
                pair.display(),
                fm.dims()
            );
            let cpu = &l0flow_core::cpu::CpuBackend;
            // The product's default: two-way, the volume kept.
            let mut half =
                interpolate::interpolate(cpu, &fa, &fb, &l0_flows[0], Some(&l0_flows[1]), 0.5)?;
            levelset::volume::keep_blended_volume(&mut half, &fa, &fb, 0.5);
            let one_way = interpolate::interpolate(cpu, &fa, &fb, &l0_flows[0], None, 0.5)?;
            let scaled = interpolate::interpolate_with(
                cpu,
                &fa,
                &fb,
                &l0_flows[0],
                Some(&l0_flows[1]),
                0.5,
                interpolate::Scheme::Scaled,
            )?;
            let fade = interpolate::cross_fade(&fa, &fb, 0.5);
            let e = |a: &Field4, b: &Field4| resolution::Measures::of(a, b).error;
            mids.push(MidRow {
                pair: name.clone(),
                a: e(&fa, &fm),
                b: e(&fb, &fm),
                cross_fade: e(&fade, &fm),
                one_way: e(&one_way, &fm),
                two_way: e(&half, &fm),
                pieces_cross_fade: PieceCols::of(&levelset::pieces(&fade, &fm)),
                pieces_two_way: PieceCols::of(&levelset::pieces(&half, &fm)),
                two_way_scaled: e(&scaled, &fm),
                pieces_two_way_scaled: PieceCols::of(&levelset::pieces(&scaled, &fm)),
            });
            let p = a.output.join(format!("{name}_alpha05_vs_simulated.png"));
            preview::contact_sheet(
                &p,
                &[
                    ("A", &fa),
                    ("cross-fade", &fade),
                    ("l0flow 0.5", &half),
                    ("simulated M", &fm),
                    ("B", &fb),
                ],
                &SheetOptions::default(),
            )?;
            sheets.push(p);
        }
        // Figure 9: the α sweep at one frame, two-way with the L0 flows.
        let frame = a.frame.unwrap_or(d.nt / 2).min(d.nt - 1);
        let alphas = [0.0f32, 0.25, 0.5, 0.75, 1.0];
        let n = d.frame_len();
        let mut sweep = Field4::zeros(Dims {
            nt: alphas.len(),
            ..d
        });
        for (k, &al) in alphas.iter().enumerate() {
            let mut f = interpolate::interpolate(
                &l0flow_core::cpu::CpuBackend,
                &fa,
                &fb,
                &l0_flows[0],
                Some(&l0_flows[1]),
                al,
            )?;
            levelset::volume::keep_blended_volume(&mut f, &fa, &fb, al);
            sweep.data_mut()[k * n..(k + 1) * n].copy_from_slice(f.frame(frame));
        }
        let p = a.output.join(format!("{name}_alpha_sweep.png"));
        preview::contact_sheet(
            &p,
            &[("α 0 .. 1", &sweep)],
            &SheetOptions {
                columns: alphas.len(),
                ..sheet.clone()
            },
        )?;
        sheets.push(p);
    }
    // Figure 3: κ sweep on the first pair, A→B, L0 without projection.
    let (fa, fb) = load(&pairs[0], a.grid)?;
    let mut curves = Vec::new();
    for &kappa in &a.kappas {
        if v != Verbosity::Quiet {
            eprintln!("== {} A→B: L0 with κ = {kappa}", pair_name(&pairs[0]));
        }
        let p = Params {
            kappa,
            project: false,
            ..Params::default()
        };
        p.validate()?;
        let r = register(a.backend, &fa, &fb, &p, quiet)?;
        curves.push((kappa, curve(&r.report)));
    }
    let plot = a.output.join("kappa_convergence.png");
    plot_kappas(&plot, &curves)?;

    // results.md
    let _ = writeln!(md, "# l0flow experiment results\n");
    let _ =
        writeln!(
        md,
        "Inputs: {}{}. Backend: {:?}. Defaults of `l0flow_core::Params` (L2 without projection; inputs re-distanced unless \"as stored\").\n",
        pairs
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
        a.grid.map(|g| format!(", solved on {g}")).unwrap_or_default(),
        a.backend
    );
    let _ = writeln!(md, "## Table 1: errors (% of the 4D domain)\n");
    let _ = writeln!(md, "| pair | dir | grid | initial | L2 | L0 | L0 + projection | L0 + projection, as stored | L2/initial | L0/initial | s L2 | s L0 |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.1} | {:.1} |",
            r.pair,
            r.direction,
            r.dims,
            r.initial,
            r.l2,
            r.l0,
            r.l0_projected,
            r.l0_stored,
            r.l2 / r.initial,
            r.l0 / r.initial,
            r.seconds_l2,
            r.seconds_l0
        );
    }
    let _ = writeln!(md, "\nThe target's separate liquid pieces (docs/method.md §6) in W(source, u): % of their cells covered (pieces ≥ 8 cells) / % of the pieces of ≥ 32 cells at least half covered:\n");
    let _ = writeln!(
        md,
        "| pair | dir | L2 | L0 + projection | L0 + projection, as stored |\n|---|---|---|---|---|"
    );
    for r in &rows {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} |",
            r.pair,
            r.direction,
            r.pieces_l2.cell(),
            r.pieces_l0.cell(),
            r.pieces_l0_stored.cell()
        );
    }
    let _ = writeln!(
        md,
        "\nThe paper's Table 1 (64⁴; its ratios for comparison):\n"
    );
    let _ = writeln!(md, "| pair | dir | initial | L2 | L0 | L2/initial | L0/initial |\n|---|---|---|---|---|---|---|");
    for (p, dir, i, l2, l0) in PAPER_TABLE1 {
        let _ = writeln!(
            md,
            "| {p} | {dir} | {i:.4} | {l2:.4} | {l0:.4} | {:.3} | {:.3} |",
            l2 / i,
            l0 / i
        );
    }
    if let Some((r0, r2)) = &first_reports {
        let _ = writeln!(
            md,
            "\n## Table 2: per level and residual iteration ({} A→B)\n",
            pair_name(&pairs[0])
        );
        md.push_str(&table2(r0, r2));
    }
    if !mids.is_empty() {
        let _ = writeln!(
            md,
            "\n## α = 0.5 against the simulated in-between (variant M)\n"
        );
        let _ = writeln!(md, "Error (docs/method.md §6, %) of each animation against M, the simulation of the parameters halfway between A's and B's:\n");
        let _ = writeln!(md, "| pair | A | B | cross-fade ½A + ½B | scaled warp, two-way | material, one-way | material, two-way, volume kept (default) | M's pieces: cross-fade | scaled | material |\n|---|---|---|---|---|---|---|---|---|---|");
        for m in &mids {
            let _ = writeln!(
                md,
                "| {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {} | {} | {} |",
                m.pair,
                m.a,
                m.b,
                m.cross_fade,
                m.two_way_scaled,
                m.one_way,
                m.two_way,
                m.pieces_cross_fade.cell(),
                m.pieces_two_way_scaled.cell(),
                m.pieces_two_way.cell()
            );
        }
        let _ = writeln!(md, "\n(Pieces: % of M's separate-piece cells covered, pieces ≥ 8 cells / % of its pieces of ≥ 32 cells at least half covered.)");
    }
    let _ = writeln!(md, "\n## Figure 3: convergence for κ = {:?}\n", a.kappas);
    let _ = writeln!(md, "![κ convergence](kappa_convergence.png)\n");
    let _ = writeln!(
        md,
        "| κ | final error % | residual iterations |\n|---|---|---|"
    );
    for (k, c) in &curves {
        let _ = writeln!(
            md,
            "| {k} | {:.4} | {} |",
            c.last().map_or(0.0, |p| p.1),
            c.len() - 1
        );
    }
    let _ = writeln!(md, "\n## Figures 4–9: contact sheets\n");
    for p in &sheets {
        let f = p.file_name().unwrap().to_string_lossy();
        let _ = writeln!(md, "![{f}]({f})\n");
    }
    let _ = writeln!(md, "Total time: {:.0} s.", t0.elapsed().as_secs_f64());
    l0flow_core::io::atomic::write_bytes(&a.output.join("results.md"), md.as_bytes())?;
    let json = serde_json::json!({
        "table1": rows,
        "alpha05_vs_simulated": mids,
        "kappa_curves": curves.iter().map(|(k, c)| serde_json::json!({"kappa": k, "curve": c})).collect::<Vec<_>>(),
        "table2_first_pair_a2b": first_reports.as_ref().map(|(r0, r2)| serde_json::json!({"l0": r0, "l2": r2})),
    });
    l0flow_core::io::atomic::write_bytes(
        &a.output.join("results.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    if v != Verbosity::Quiet {
        print!("{md}");
        println!("wrote {}", a.output.join("results.md").display());
    }
    Ok(())
}
