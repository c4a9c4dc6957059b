//! `metrics.csv` (one row per validation pass) and the loss curve drawn from it.
use crate::error::{LearnError, Result};
use crate::plot::{write_png, Chart, Series, BLUE, RED};
use crate::run_dir::RunDir;
use std::io::Write;
use std::path::PathBuf;

/// One row of `metrics.csv`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricsRow {
    /// Optimizer steps done.
    pub step: usize,
    /// Mean training loss since the previous row.
    pub train_loss: f32,
    /// Validation loss (empty in the file when there is no validation split).
    pub val_loss: Option<f32>,
    /// Training throughput since the previous row.
    pub samples_per_s: f32,
}

/// `metrics.csv`, appended row by row.
pub struct MetricsLog {
    path: PathBuf,
}

const METRICS_HEADER: &str = "step,train_loss,val_loss,samples_per_s";

impl MetricsLog {
    /// Opens the metrics file of `run`, keeping only rows up to `resume_step` (0: a fresh file).
    pub fn open(run: &RunDir, resume_step: usize) -> Result<Self> {
        let log = MetricsLog::open_existing(run);
        let kept: Vec<MetricsRow> = match resume_step {
            0 => Vec::new(),
            s => log.rows()?.into_iter().filter(|r| r.step <= s).collect(),
        };
        let mut text = format!("{METRICS_HEADER}\n");
        kept.iter().for_each(|r| text.push_str(&r.to_line()));
        std::fs::write(&log.path, text).map_err(|e| LearnError::io(&log.path, e))?;
        Ok(log)
    }

    /// The metrics file of a run, read as it is.
    pub fn open_existing(run: &RunDir) -> Self {
        MetricsLog {
            path: run.metrics(),
        }
    }

    /// Appends one row.
    pub fn append(&self, row: &MetricsRow) -> Result<()> {
        let mut file = std::fs::OpenOptions::new()
            .append(true)
            .open(&self.path)
            .map_err(|e| LearnError::io(&self.path, e))?;
        file.write_all(row.to_line().as_bytes())
            .map_err(|e| LearnError::io(&self.path, e))
    }

    /// All rows in the file (a missing file has none).
    pub fn rows(&self) -> Result<Vec<MetricsRow>> {
        let text = match std::fs::read_to_string(&self.path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(LearnError::io(&self.path, e)),
        };
        text.lines()
            .skip(1)
            .filter(|l| !l.is_empty())
            .map(|l| self.parse_line(l))
            .collect()
    }

    fn parse_line(&self, line: &str) -> Result<MetricsRow> {
        let bad = || {
            LearnError::config(
                "metrics.csv",
                format!("{:?}: unreadable row `{line}`", self.path),
            )
        };
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 4 {
            return Err(bad());
        }
        let val_loss = match f[2] {
            "" => None,
            v => Some(v.parse().map_err(|_| bad())?),
        };
        Ok(MetricsRow {
            step: f[0].parse().map_err(|_| bad())?,
            train_loss: f[1].parse().map_err(|_| bad())?,
            val_loss,
            samples_per_s: f[3].parse().map_err(|_| bad())?,
        })
    }
}

impl MetricsRow {
    fn to_line(self) -> String {
        let val = self.val_loss.map_or(String::new(), |v| v.to_string());
        format!(
            "{},{},{},{}\n",
            self.step, self.train_loss, val, self.samples_per_s
        )
    }
}

/// `loss.png`: training loss (red) and validation loss (blue) against the step.
pub fn write_loss_plot(run: &RunDir, metrics: &MetricsLog) -> Result<()> {
    write_png(&run.loss_plot(), &[loss_chart(&metrics.rows()?)])
}

/// The chart of `loss.png`: training loss (red) and validation loss (blue) against the step.
pub fn loss_chart(rows: &[MetricsRow]) -> Chart {
    let train = rows.iter().map(|r| (r.step as f32, r.train_loss)).collect();
    let val = rows
        .iter()
        .filter_map(|r| r.val_loss.map(|v| (r.step as f32, v)))
        .collect();
    let series = vec![
        Series {
            label: "train".into(),
            points: train,
            color: RED,
        },
        Series {
            label: "validation".into(),
            points: val,
            color: BLUE,
        },
    ];
    Chart::lines("loss", "step", series)
}
