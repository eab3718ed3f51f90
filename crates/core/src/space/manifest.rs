//! `space.toml`: a space's takes and build settings in a file, the same as the command
//! line's `--take S[,H]=TAKE` list and options.
//!
//! ```toml
//! scheme = "merged"          # optional
//! grid = "32x32x32x32"       # optional: register on this grid (as --grid)
//! backend = "cpu"            # optional
//!
//! [[take]]
//! at = [0.0, 0.0]            # or at = 0.25 for one parameter
//! path = "takes/s0_h0"       # relative to the manifest's folder
//!
//! [params]                   # optional: registration parameters, as register --config
//! beta_s = 0.05
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::{Point, Scheme};
use crate::error::{Error, Result};
use crate::params::Params;

/// A parsed `space.toml`.
#[derive(Clone, Debug)]
pub struct Manifest {
    /// Each take's point and path (resolved against the manifest's folder).
    pub takes: Vec<(Point, PathBuf)>,
    /// The scheme, when given.
    pub scheme: Option<Scheme>,
    /// The registration grid, when given (`XxYxZxT`).
    pub grid: Option<String>,
    /// The backend, when given.
    pub backend: Option<String>,
    /// Registration parameters, when given.
    pub params: Option<Params>,
    /// The `[params]` table as TOML text (a parameter file of its own, as `--config`).
    pub params_toml: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    #[serde(default)]
    take: Vec<RawTake>,
    scheme: Option<String>,
    grid: Option<String>,
    backend: Option<String>,
    params: Option<toml::Value>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTake {
    at: toml::Value,
    path: PathBuf,
}

impl Manifest {
    /// Reads and checks `path`.
    pub fn load(path: &Path) -> Result<Manifest> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::parse(&text, base).map_err(|e| Error::file(path, e))
    }

    /// Parses manifest text; take paths are resolved against `base`.
    pub fn parse(text: &str, base: &Path) -> std::result::Result<Manifest, String> {
        let raw: Raw = toml::from_str(text).map_err(|e| e.to_string().trim().replace('\n', " "))?;
        if raw.take.is_empty() {
            return Err("no takes: list them as [[take]] tables with `at` and `path`".into());
        }
        let mut takes = Vec::new();
        for (k, t) in raw.take.iter().enumerate() {
            let at = match &t.at {
                toml::Value::Float(x) => vec![*x],
                toml::Value::Integer(x) => vec![*x as f64],
                toml::Value::Array(v) => v
                    .iter()
                    .map(|x| match x {
                        toml::Value::Float(f) => Ok(*f),
                        toml::Value::Integer(i) => Ok(*i as f64),
                        _ => Err(()),
                    })
                    .collect::<std::result::Result<Vec<f64>, ()>>()
                    .map_err(|_| format!("take {}: `at` must hold numbers", k + 1))?,
                _ => return Err(format!("take {}: `at` must be a number or [s, h]", k + 1)),
            };
            if !(1..=2).contains(&at.len()) || at.iter().any(|x| !x.is_finite()) {
                return Err(format!(
                    "take {}: `at` must be one or two finite numbers, got {:?}",
                    k + 1,
                    at
                ));
            }
            takes.push((Point(at), base.join(&t.path)));
        }
        let scheme = raw.scheme.as_deref().map(str::parse).transpose()?;
        let (params, params_toml) = match raw.params {
            None => (None, None),
            Some(v) => {
                let text = toml::to_string(&v).map_err(|e| e.to_string())?;
                let p = Params::from_toml(&text)
                    .map_err(|e| format!("[params]: {}", e.trim().replace('\n', " ")))?;
                p.validate().map_err(|e| format!("[params]: {e}"))?;
                (Some(p), Some(text))
            }
        };
        Ok(Manifest {
            takes,
            scheme,
            grid: raw.grid,
            backend: raw.backend,
            params,
            params_toml,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manifests_parse_and_bad_ones_say_why() {
        let m = Manifest::parse(
            "scheme = \"nearest\"\n[[take]]\nat = [0, 0.5]\npath = \"a\"\n[[take]]\nat = [1.0, 0.5]\npath = \"b\"\n[params]\nbeta_s = 0.1\n",
            Path::new("/x"),
        )
        .unwrap();
        assert_eq!(m.takes[1].0, Point(vec![1.0, 0.5]));
        assert_eq!(m.takes[0].1, PathBuf::from("/x/a"));
        assert_eq!(m.scheme, Some(Scheme::Nearest));
        assert_eq!(m.params.unwrap().beta_s, Some(0.1));
        for (bad, says) in [
            ("", "no takes"),
            ("[[take]]\nat = \"x\"\npath = \"a\"\n", "`at`"),
            ("[[take]]\nat = [1, 2, 3]\npath = \"a\"\n", "one or two"),
            ("[[take]]\nat = 1\npath = \"a\"\ncolour = 2\n", "colour"),
            (
                "scheme = \"best\"\n[[take]]\nat = 1\npath = \"a\"\n",
                "scheme",
            ),
            (
                "[[take]]\nat = 1\npath = \"a\"\n[params]\nbeta_q = 1\n",
                "beta_q",
            ),
        ] {
            let e = Manifest::parse(bad, Path::new(".")).unwrap_err();
            assert!(e.contains(says), "{bad:?}: {e}");
        }
    }
}
