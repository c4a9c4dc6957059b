//! Success rates over trials, the statistic every table of the experiment and `handoff eval`
//! reports, and the difference of two methods' rates over the starts they share.
use serde::Serialize;

/// Success rate and standard error over a set of trials, in percent.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Rate {
    /// Mean success, %.
    pub mean_pct: f64,
    /// Standard error of the mean, %.
    pub stderr_pct: f64,
    /// Trials.
    pub n: usize,
}

impl Rate {
    /// Binomial mean and standard error of `successes` in `n`.
    pub fn of(outcomes: impl Iterator<Item = bool>) -> Rate {
        let (mut n, mut k) = (0usize, 0usize);
        for s in outcomes {
            n += 1;
            k += usize::from(s);
        }
        let p = if n == 0 { 0.0 } else { k as f64 / n as f64 };
        let stderr = if n == 0 {
            0.0
        } else {
            (p * (1.0 - p) / n as f64).sqrt()
        };
        Rate {
            mean_pct: 100.0 * p,
            stderr_pct: 100.0 * stderr,
            n,
        }
    }

    /// `mean ± s.e.` with one decimal.
    pub fn text(&self) -> String {
        format!("{:.1} ± {:.1}", self.mean_pct, self.stderr_pct)
    }
}

/// `a − b` in points over paired starts, with its 95 % interval: `pairs[k]` holds the two
/// methods' success fractions over the variants start k was tried in. An evaluation replays
/// the same starts in every variant and for every method, so the starts are the independent
/// samples and the interval is `± 1.96 · sd(a_k − b_k) / √n` (infinite below two starts).
pub fn paired_difference(pairs: &[(f64, f64)]) -> Difference {
    let n = pairs.len() as f64;
    let diffs: Vec<f64> = pairs.iter().map(|(a, b)| 100.0 * (a - b)).collect();
    let points = diffs.iter().sum::<f64>() / n.max(1.0);
    let half = if pairs.len() < 2 {
        f64::INFINITY
    } else {
        let var = diffs.iter().map(|d| (d - points).powi(2)).sum::<f64>() / (n - 1.0);
        1.96 * (var / n).sqrt()
    };
    Difference {
        points,
        low: points - half,
        high: points + half,
    }
}

/// A difference of two success rates in points, with its 95 % interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Difference {
    /// Difference of the means, percentage points.
    pub points: f64,
    /// Lower end of the 95 % interval.
    pub low: f64,
    /// Upper end of the 95 % interval.
    pub high: f64,
}

impl Difference {
    /// Whether the 95 % interval lies entirely on one side of zero.
    pub fn excludes_zero(&self) -> bool {
        self.low > 0.0 || self.high < 0.0
    }

    /// `+12.5 points, 95 % interval [+1.2, +23.8] (excludes zero)`.
    pub fn text(&self) -> String {
        let verdict = match self.excludes_zero() {
            true => "excludes zero",
            false => "includes zero",
        };
        format!(
            "{:+.1} points, 95 % interval [{:+.1}, {:+.1}] ({verdict})",
            self.points, self.low, self.high
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_is_the_binomial_mean_and_standard_error() {
        let r = Rate::of([true, false, false, false].into_iter());
        assert_eq!((r.mean_pct, r.n), (25.0, 4));
        assert!((r.stderr_pct - 100.0 * (0.25f64 * 0.75 / 4.0).sqrt()).abs() < 1e-12);
        assert_eq!(r.text(), "25.0 ± 21.7");
        assert_eq!(Rate::of(std::iter::empty()).n, 0);
    }

    #[test]
    fn the_paired_interval_is_1_96_standard_errors_of_the_per_start_differences() {
        // Differences 50, 0, 50, 100 points: mean 50, sample sd 40.825, s.e. 20.412, half 40.008.
        let d = paired_difference(&[(1.0, 0.5), (0.5, 0.5), (0.5, 0.0), (1.0, 0.0)]);
        assert!((d.points - 50.0).abs() < 1e-9);
        assert!(
            (d.low - 9.992).abs() < 1e-3 && (d.high - 90.008).abs() < 1e-3,
            "{d:?}"
        );
        assert!(d.excludes_zero());
        // The same difference at every start: no spread, the interval is the point.
        let same = paired_difference(&[(0.5, 0.25); 3]);
        assert_eq!((same.low, same.high), (25.0, 25.0));
        // One start says nothing about the spread.
        let one = paired_difference(&[(1.0, 0.0)]);
        assert!(!one.excludes_zero() && one.points == 100.0);
    }
}
