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
}
