//! Writing a command's output files: one place for the folder and the error kind.

use std::path::Path;

use anyhow::Context;

use crate::cli_error::{CliResult, RuntimeContext};

/// Creates the output folder (and its parents) if missing.
pub fn create_dir(dir: &Path) -> CliResult {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("creating {}", dir.display()))
        .runtime_err()
}

/// Writes `text` to `dir/name`; a failure is a runtime error (exit 1).
pub fn write(dir: &Path, name: &str, text: &str) -> CliResult {
    let path = dir.join(name);
    std::fs::write(&path, text)
        .with_context(|| format!("writing {}", path.display()))
        .runtime_err()
}

/// One point of a front, as [`front_csv`] writes it.
pub struct FrontRow<'a> {
    pub objectives: &'a [f64],
    pub metrics: &'a [f64],
    pub violation: f64,
    pub x: &'a [f64],
}

/// A front as CSV: the objectives (named as the front names them), the
/// metrics, `violation`, then one column per variable (`x1`, `x2`, … where a
/// variable has no name). Numbers are written so that they read back to the
/// same bits (`NaN`, `inf`, `-inf` where not finite). `apex optimize`'s
/// `front.csv` and `apex job front --csv` are both this, so a local run's
/// front and a job's compare as text.
pub fn front_csv(
    objective_names: &[String],
    metric_names: &[String],
    variable_names: &[String],
    rows: &[FrontRow<'_>],
) -> String {
    let nvars = rows
        .iter()
        .map(|r| r.x.len())
        .max()
        .unwrap_or(0)
        .max(variable_names.len());
    let mut header: Vec<String> = objective_names.to_vec();
    header.extend(metric_names.iter().cloned());
    header.push("violation".into());
    for i in 0..nvars {
        header.push(
            variable_names
                .get(i)
                .cloned()
                .unwrap_or_else(|| format!("x{}", i + 1)),
        );
    }
    let mut out = header
        .iter()
        .map(|h| csv_field(h))
        .collect::<Vec<_>>()
        .join(",");
    out.push('\n');
    for r in rows {
        let mut row: Vec<String> = Vec::new();
        let pad = |vals: &[f64], n: usize, row: &mut Vec<String>| {
            for i in 0..n {
                row.push(vals.get(i).map(|v| number(*v)).unwrap_or_default());
            }
        };
        pad(r.objectives, objective_names.len(), &mut row);
        pad(r.metrics, metric_names.len(), &mut row);
        row.push(number(r.violation));
        pad(r.x, nvars, &mut row);
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

/// A number as CSV text that reads back to the same bits.
fn number(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else if v.is_nan() {
        "NaN".into()
    } else if v > 0.0 {
        "inf".into()
    } else {
        "-inf".into()
    }
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}
