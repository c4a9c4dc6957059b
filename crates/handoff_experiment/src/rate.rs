//! Success rates over trials: the statistic every table of the experiment and `handoff eval`
//! reports.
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

    /// `self − other` with its 95 % interval (normal approximation over independent trials:
    /// `± 1.96 · sqrt(s.e.₁² + s.e.₂²)`).
    pub fn minus(&self, other: &Rate) -> Difference {
        let half = 1.96 * self.stderr_pct.hypot(other.stderr_pct);
        let points = self.mean_pct - other.mean_pct;
        Difference {
            points,
            low: points - half,
            high: points + half,
        }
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
    fn the_difference_interval_is_1_96_combined_standard_errors() {
        // 30 of 100 against 10 of 100: s.e. sqrt(.3·.7/100) = 4.583 and sqrt(.1·.9/100) = 3.0,
        // combined 5.477, half width 10.735.
        let a = Rate::of((0..100).map(|i| i < 30));
        let b = Rate::of((0..100).map(|i| i < 10));
        let d = a.minus(&b);
        assert!((d.points - 20.0).abs() < 1e-9);
        assert!(
            (d.low - 9.265).abs() < 1e-3 && (d.high - 30.735).abs() < 1e-3,
            "{d:?}"
        );
        assert!(d.excludes_zero());
        assert_eq!(
            d.text(),
            "+20.0 points, 95 % interval [+9.3, +30.7] (excludes zero)"
        );
        let close = Rate::of((0..20).map(|i| i < 11)).minus(&Rate::of((0..20).map(|i| i < 9)));
        assert!(!close.excludes_zero());
        // Two certain outcomes: no spread, the interval is the point.
        let sure = Rate::of([true; 5].into_iter()).minus(&Rate::of([false; 5].into_iter()));
        assert_eq!((sure.low, sure.high), (100.0, 100.0));
    }
}
