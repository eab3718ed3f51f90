//! Puts the source's git commit into `l0flow --version` (`L0FLOW_COMMIT`).
//!
//! The commit comes from, in order: the `L0FLOW_COMMIT` environment variable (for
//! packagers building from a tarball), the `.cargo_vcs_info.json` that `cargo package`
//! writes into a published crate, or `git rev-parse --short HEAD` in a checkout. Where none
//! answers (a source tarball without `.git`, no git installed) it is `unknown`, and the
//! build goes on.

use std::path::Path;
use std::process::Command;

fn main() {
    println!("cargo:rerun-if-env-changed=L0FLOW_COMMIT");
    let dir = std::env::var("CARGO_MANIFEST_DIR").unwrap_or_else(|_| ".".into());
    let commit = std::env::var("L0FLOW_COMMIT")
        .ok()
        .filter(|c| !c.trim().is_empty())
        .or_else(|| from_vcs_info(Path::new(&dir)))
        .or_else(|| from_git(Path::new(&dir)))
        .unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=L0FLOW_COMMIT={}", commit.trim());
}

/// A packaged crate: `{"git": {"sha1": "…"}, …}`.
fn from_vcs_info(dir: &Path) -> Option<String> {
    let text = std::fs::read_to_string(dir.join(".cargo_vcs_info.json")).ok()?;
    let at = text.find("\"sha1\"")?;
    let rest = &text[at + 6..];
    let start = rest.find('"')? + 1;
    let len = rest[start..].find('"')?;
    let sha = &rest[start..start + len];
    (sha.len() >= 7 && sha.bytes().all(|b| b.is_ascii_hexdigit()))
        .then(|| sha[..sha.len().min(9)].to_string())
}

/// A git checkout: the short commit, rebuilt when HEAD moves.
fn from_git(dir: &Path) -> Option<String> {
    let git = |args: &[&str]| -> Option<String> {
        let out = Command::new("git")
            .args(args)
            .current_dir(dir)
            .output()
            .ok()?;
        out.status
            .success()
            .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
            .filter(|s| !s.is_empty())
    };
    let sha = git(&["rev-parse", "--short=9", "HEAD"])?;
    if let Some(git_dir) = git(&["rev-parse", "--absolute-git-dir"]) {
        let git_dir = Path::new(&git_dir);
        // logs/HEAD grows on every commit and checkout; HEAD and packed-refs cover the rest.
        for f in ["logs/HEAD", "HEAD", "packed-refs"] {
            if git_dir.join(f).exists() {
                println!("cargo:rerun-if-changed={}", git_dir.join(f).display());
            }
        }
    }
    Some(sha)
}
