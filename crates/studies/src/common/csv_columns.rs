//! The named numeric columns of a CSV file with a header row (the dive folder's `nav.csv`, the
//! simulator's `truth/trajectory.csv`), for the studies that measure a dive against its truth.

use anyhow::Context;
use std::path::Path;

/// Every row's values of the columns `names`, in that order; the error names the file and the missing
/// column, or the line and column that is not a number.
pub fn read_columns<const N: usize>(path: &Path, names: [&str; N]) -> anyhow::Result<Vec<[f64; N]>> {
    let text = std::fs::read_to_string(path).with_context(|| path.display().to_string())?;
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap_or("").split(',').map(str::trim).collect();
    let mut cols = [0usize; N];
    for (c, n) in cols.iter_mut().zip(names) {
        *c = head
            .iter()
            .position(|h| *h == n)
            .with_context(|| format!("{}: no `{n}` column", path.display()))?;
    }
    let mut rows = Vec::new();
    for (k, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let f: Vec<&str> = line.split(',').collect();
        let mut row = [0.0; N];
        for (v, &c) in row.iter_mut().zip(&cols) {
            *v = f
                .get(c)
                .and_then(|s| s.trim().parse::<f64>().ok())
                .with_context(|| {
                    format!(
                        "{}: line {}: column {} is not a number",
                        path.display(),
                        k + 2,
                        c + 1
                    )
                })?;
        }
        rows.push(row);
    }
    Ok(rows)
}
