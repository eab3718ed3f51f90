//! The documentation's checks: `--version` names the commit, and the checked-in
//! command-line reference (docs/cli.md) is what the current clap definitions render.

use std::path::PathBuf;
use std::process::Command;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn version_names_the_release_and_the_commit() {
    let out = Command::new(env!("CARGO_BIN_EXE_l0flow"))
        .arg("--version")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let prefix = format!("l0flow {} (commit ", env!("CARGO_PKG_VERSION"));
    assert!(text.starts_with(&prefix), "--version printed {text:?}");
    let commit = text[prefix.len()..].trim_end().trim_end_matches(')');
    assert!(
        commit == "unknown" || (commit.len() >= 7 && commit.bytes().all(|b| b.is_ascii_hexdigit())),
        "--version printed {text:?}: the commit should be a short hash or `unknown`"
    );
    assert_eq!(commit, l0flow_cli::COMMIT);
}

#[test]
fn the_cli_reference_is_current() {
    let out = Command::new(env!("CARGO_BIN_EXE_l0flow"))
        .arg("help-markdown")
        .output()
        .unwrap();
    assert!(out.status.success());
    let rendered = String::from_utf8(out.stdout).unwrap();
    assert_eq!(rendered, l0flow_cli::reference::markdown());
    let page = repo().join("docs/cli.md");
    if std::env::var_os("L0FLOW_BLESS").is_some() {
        std::fs::write(&page, &rendered).unwrap();
        return;
    }
    let checked_in = std::fs::read_to_string(&page).unwrap_or_default();
    if checked_in != rendered {
        let line = checked_in
            .lines()
            .zip(rendered.lines())
            .position(|(a, b)| a != b)
            .map_or_else(
                || checked_in.lines().count().min(rendered.lines().count()),
                |i| i,
            )
            + 1;
        panic!(
            "docs/cli.md is stale (first difference at line {line}): the command-line options \
             changed. Regenerate it with\n  cargo run --release -p l0flow-cli -- help-markdown > docs/cli.md\n\
             or\n  L0FLOW_BLESS=1 cargo test --release -p l0flow-cli --test docs\nand commit it."
        );
    }
}
