//! The embodiment stays in the top third of the image through whole demonstrations and play
//! (fingers under load included), so masking the top 36 % hides it.
use handoff_core::{Embodiment, Env, IMAGE_SIZE};
use handoff_sim::{Catalog, DemoStyle, Demonstrator, PlayGenerator, SimEnv, StyleGap};

const N: usize = IMAGE_SIZE as usize;

/// Lowest image row showing the hand (`None` when no pixel does), and the number of hand pixels
/// (`None` when an object near the fingers may hide them).
fn hand_extent(env: &SimEnv) -> (Option<usize>, Option<usize>) {
    let mask = env.embodiment_mask();
    let lowest = (0..N)
        .filter(|r| mask[r * N..(r + 1) * N].iter().any(|m| *m))
        .max();
    let s = env.state();
    let near = s.objects.iter().any(|o| {
        (0..3)
            .map(|i| (o.position_m[i] - s.tcp_in_world_m[i]).powi(2))
            .sum::<f32>()
            < 0.1f32.powi(2)
    });
    let count = (!near).then(|| mask.iter().filter(|m| **m).count());
    (lowest, count)
}

/// The extremes seen over many frames: the lowest hand row, the fewest hand pixels where they
/// cannot be hidden, and how many frames gave each.
#[derive(Default)]
struct Extremes {
    lowest_row: usize,
    fewest_pixels: Option<usize>,
    frames_with_hand: usize,
    frames_counted: usize,
}

impl Extremes {
    fn see(&mut self, env: &SimEnv) {
        let (lowest, count) = hand_extent(env);
        if let Some(row) = lowest {
            self.lowest_row = self.lowest_row.max(row);
            self.frames_with_hand += 1;
        }
        if let Some(count) = count {
            self.fewest_pixels = Some(self.fewest_pixels.map_or(count, |f| f.min(count)));
            self.frames_counted += 1;
        }
    }
}

#[test]
fn hand_stays_in_the_top_third_during_demos_and_play() {
    let catalog = Catalog::builtin().unwrap();
    let task = catalog.task("cube_grasping").unwrap();
    for embodiment in [Embodiment::Robot, Embodiment::Human] {
        let style = DemoStyle::of(embodiment, StyleGap::FULL);
        let mut env = SimEnv::new(task, "white", embodiment).unwrap();
        let mut seen = Extremes::default();
        let mut frames = 0;
        for seed in 0..3 {
            env.reset(seed).unwrap();
            let mut expert = Demonstrator::new(style, &task.success, seed);
            for _ in 0..task.horizon {
                let done = env.step(&expert.act(&env.state())).unwrap().success;
                seen.see(&env);
                frames += 1;
                if done {
                    break;
                }
            }
        }
        let mut play = PlayGenerator::new(1);
        for _ in 0..60 {
            env.step(&play.act(&env.state())).unwrap();
            seen.see(&env);
            frames += 1;
        }
        let (lowest, fewest) = (seen.lowest_row, seen.fewest_pixels);
        println!("{embodiment:?}: lowest hand row {lowest}, fewest visible hand pixels {fewest:?}");
        assert_eq!(
            seen.frames_with_hand, frames,
            "{embodiment:?}: the hand is missing from some frames"
        );
        assert!(
            seen.frames_counted >= 20,
            "{embodiment:?}: only {} of {frames} frames had the hand clear of objects",
            seen.frames_counted
        );
        assert!(lowest <= 33, "{embodiment:?}: hand reaches row {lowest}");
        let fewest = fewest.expect("frames_counted > 0");
        assert!(
            fewest >= 100,
            "{embodiment:?}: a frame shows only {fewest} hand pixels"
        );
    }
}
