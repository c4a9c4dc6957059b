//! What a dataset's demonstrations do around their first close: the mean action (x, y, z,
//! gripper) at each step from two before the first step observed closed to eight after, over
//! every episode that closes (labeled or true actions).
//!
//! `cargo run --profile dev -p handoff_core --example around_close -- <dataset> [true]`
use handoff_core::Dataset;
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let root = args.first().ok_or("usage: around_close <dataset> [true]")?;
    let truth = args.get(1).is_some_and(|a| a == "true");
    let data = Dataset::read(Path::new(root))?;
    const BEFORE: usize = 2;
    const AFTER: usize = 9;
    // Per offset: the summed action (x, y, z, gripper) and how many episodes had that step.
    let mut sums = vec![([0.0f64; 4], 0usize); BEFORE + AFTER];
    for episode in &data.episodes {
        let Some(first) = episode
            .steps
            .iter()
            .position(|s| s.observation.grasp_state < 0.0)
        else {
            continue;
        };
        for (k, (sum, count)) in sums.iter_mut().enumerate() {
            let Some(step) = (first + k)
                .checked_sub(BEFORE)
                .and_then(|i| episode.steps.get(i))
            else {
                continue;
            };
            let action = if truth {
                &step.true_action
            } else {
                &step.action
            };
            let Some(a) = action else { continue };
            for (s, v) in sum
                .iter_mut()
                .zip(a.delta_position.iter().chain([&a.gripper]))
            {
                *s += f64::from(*v);
            }
            *count += 1;
        }
    }
    for (k, (s, count)) in sums.iter().enumerate() {
        let n = (*count).max(1) as f64;
        println!(
            "{:+3}  x {:+.3} y {:+.3} z {:+.3} grip {:+.2}  (n {count})",
            k as i64 - BEFORE as i64,
            s[0] / n,
            s[1] / n,
            s[2] / n,
            s[3] / n,
        );
    }
    Ok(())
}
