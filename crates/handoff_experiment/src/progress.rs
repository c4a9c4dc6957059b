//! Progress bars of long stages.
use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` items labelled `what`.
pub fn bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    let template = format!("  {what} [{{bar:30}}] {{pos}}/{{len}} ({{per_sec}}, eta {{eta}})");
    bar.set_style(
        ProgressStyle::with_template(&template).unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}
