//! A run's `metrics.csv` (design §9): one row per finished epoch, its columns defined here once
//! for the trainer that writes it and every tool that reads it.
//!
//! ```text
//! epoch,loss,reg,prob,comm,val_min_ade,val_min_fde,val_ade,val_fde,lr,grad_norm,grad_norm_max,clipped_steps,skipped_steps,seconds
//! 1,0.775236,0.548125,2.544492,-0.546760,0.190114,0.352303,0.458556,1.011483,1.000e-3,0.392195,1.366503,8,0,275.63
//! ```
//!
//! Legend: loss = L_reg + λ_prob L_prob + λ_comm L_comm and its three terms, each the mean over
//! the epoch's steps; val_* the val split's minADE_K / minFDE_K and the most probable mode's
//! ADE / FDE; lr the learning rate of the epoch's last step; grad_norm the mean global gradient
//! norm before clipping over the steps not skipped, grad_norm_max the largest; clipped_steps
//! and skipped_steps the steps clipped and skipped (non-finite gradients); seconds the epoch's
//! wall time with its validation. Losses and scores print 6 decimals, lr 3 significant digits,
//! seconds 2 decimals, so a row read and written again keeps its bytes.

use std::path::Path;

use anyhow::{Context, Result, anyhow};
use serde::{Deserialize, Serialize, Serializer};

/// One row of `metrics.csv`: one finished epoch (see the module docs for each column).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpochRow {
    /// Epoch, 1-based.
    pub epoch: usize,
    /// Mean total loss.
    #[serde(serialize_with = "six")]
    pub loss: f64,
    /// Mean L_reg.
    #[serde(serialize_with = "six")]
    pub reg: f64,
    /// Mean L_prob.
    #[serde(serialize_with = "six")]
    pub prob: f64,
    /// Mean L_comm.
    #[serde(serialize_with = "six")]
    pub comm: f64,
    /// Val minADE_K.
    #[serde(serialize_with = "six")]
    pub val_min_ade: f64,
    /// Val minFDE_K.
    #[serde(serialize_with = "six")]
    pub val_min_fde: f64,
    /// Val ADE of the most probable mode.
    #[serde(serialize_with = "six")]
    pub val_ade: f64,
    /// Val FDE of the most probable mode.
    #[serde(serialize_with = "six")]
    pub val_fde: f64,
    /// Learning rate of the epoch's last step.
    #[serde(serialize_with = "sci")]
    pub lr: f64,
    /// Mean gradient norm before clipping.
    #[serde(serialize_with = "six")]
    pub grad_norm: f64,
    /// Largest gradient norm.
    #[serde(serialize_with = "six")]
    pub grad_norm_max: f64,
    /// Steps whose gradient was clipped.
    pub clipped_steps: usize,
    /// Steps skipped.
    pub skipped_steps: usize,
    /// Wall time of the epoch with its validation, s.
    #[serde(serialize_with = "two")]
    pub seconds: f64,
}

fn six<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&format!("{v:.6}"))
}

fn sci<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&format!("{v:.3e}"))
}

fn two<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&format!("{v:.2}"))
}

/// The text of a `metrics.csv` holding `rows`: the header, then one line per row.
///
/// # Errors
/// Only if the csv writer fails, which writing to memory does not.
pub fn to_csv(rows: &[EpochRow]) -> Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    if rows.is_empty() {
        w.write_record(HEADER)?;
    }
    for r in rows {
        w.serialize(r)?;
    }
    w.into_inner()
        .map_err(|e| anyhow!("writing metrics.csv: {}", e.error()))
}

/// The columns, in order.
pub const HEADER: [&str; 15] = [
    "epoch",
    "loss",
    "reg",
    "prob",
    "comm",
    "val_min_ade",
    "val_min_fde",
    "val_ade",
    "val_fde",
    "lr",
    "grad_norm",
    "grad_norm_max",
    "clipped_steps",
    "skipped_steps",
    "seconds",
];

/// Reads a `metrics.csv`.
///
/// # Errors
/// An unreadable file, a header that is not [`HEADER`], or a row that does not parse: the
/// message names the file, the line and the field.
pub fn read(path: &Path) -> Result<Vec<EpochRow>> {
    let mut reader =
        csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let header = reader
        .headers()
        .with_context(|| format!("{}: line 1", path.display()))?
        .clone();
    if header.iter().ne(HEADER) {
        let got: Vec<&str> = header.iter().collect();
        return Err(anyhow!(
            "{}: line 1: the header is `{}`, not metrics.csv's `{}`",
            path.display(),
            got.join(","),
            HEADER.join(",")
        ));
    }
    let mut rows = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let line = i + 2;
        let record = record.with_context(|| format!("{}: line {line}", path.display()))?;
        let row: EpochRow = record.deserialize(Some(&header)).map_err(|e| {
            let field = match e.kind() {
                csv::ErrorKind::Deserialize { err, .. } => err
                    .field()
                    .and_then(|f| HEADER.get(f as usize))
                    .map_or(String::new(), |f| format!(", field `{f}`")),
                _ => String::new(),
            };
            anyhow!("{}: line {line}{field}: {e}", path.display())
        })?;
        rows.push(row);
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHIPPED: &str = "epoch,loss,reg,prob,comm,val_min_ade,val_min_fde,val_ade,val_fde,lr,grad_norm,grad_norm_max,clipped_steps,skipped_steps,seconds\n\
        1,0.775236,0.548125,2.544492,-0.546760,0.190114,0.352303,0.458556,1.011483,1.000e-3,0.392195,1.366503,8,0,275.63\n\
        2,0.700000,0.500000,2.400000,-0.550000,0.180000,0.340000,0.440000,0.990000,9.755e-4,0.380000,1.200000,3,1,270.10\n";

    #[test]
    fn a_written_file_reads_back_to_its_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        std::fs::write(&path, SHIPPED).unwrap();
        let rows = read(&path).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[1].lr, 9.755e-4);
        assert_eq!((rows[1].clipped_steps, rows[1].skipped_steps), (3, 1));
        assert_eq!(String::from_utf8(to_csv(&rows).unwrap()).unwrap(), SHIPPED);
        // The header alone when there is no row yet.
        assert_eq!(
            String::from_utf8(to_csv(&[]).unwrap()).unwrap(),
            format!("{}\n", HEADER.join(","))
        );
    }

    #[test]
    fn every_shipped_models_metrics_read_back_to_their_bytes() {
        let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
        let mut seen = 0;
        for entry in std::fs::read_dir(&models).unwrap() {
            let path = entry.unwrap().path().join("metrics.csv");
            if !path.exists() {
                continue;
            }
            let rows = read(&path).unwrap();
            assert!(!rows.is_empty(), "{}", path.display());
            let text = std::fs::read_to_string(&path).unwrap();
            assert_eq!(
                String::from_utf8(to_csv(&rows).unwrap()).unwrap(),
                text,
                "{}",
                path.display()
            );
            seen += 1;
        }
        assert!(seen >= 7, "only {seen} shipped metrics.csv");
    }

    #[test]
    fn bad_rows_name_the_file_line_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        std::fs::write(&path, SHIPPED.replace("2,0.700000", "2,fast")).unwrap();
        let e = read(&path).unwrap_err().to_string();
        assert!(
            e.contains("metrics.csv") && e.contains("line 3") && e.contains("field `loss`"),
            "{e}"
        );
        std::fs::write(&path, SHIPPED.replace("grad_norm_max,", "")).unwrap();
        let e = read(&path).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("header"), "{e}");
        let missing = dir.path().join("none.csv");
        assert!(read(&missing).unwrap_err().to_string().contains("none.csv"));
    }
}
