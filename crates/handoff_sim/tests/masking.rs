//! The embodiment stays in the top third of the image through whole demonstrations and play
//! (fingers under load included), so masking the top 36 % hides it.
use handoff_core::{Embodiment, Env, IMAGE_SIZE};
use handoff_sim::{Catalog, DemoStyle, Demonstrator, PlayGenerator, SimEnv};

const N: usize = IMAGE_SIZE as usize;

/// Lowest image row showing the hand, and the number of hand pixels (`usize::MAX` when an
/// object near the fingers may hide them).
fn hand_extent(env: &SimEnv) -> (usize, usize) {
    let mask = env.embodiment_mask();
    let lowest = (0..N)
        .filter(|r| mask[r * N..(r + 1) * N].iter().any(|m| *m))
        .max()
        .unwrap_or(0);
    let s = env.state();
    let near = s.objects.iter().any(|o| {
        (0..3)
            .map(|i| (o.position_m[i] - s.tcp_m[i]).powi(2))
            .sum::<f32>()
            < 0.1f32.powi(2)
    });
    (
        lowest,
        if near {
            usize::MAX
        } else {
            mask.iter().filter(|m| **m).count()
        },
    )
}

#[test]
fn hand_stays_in_the_top_third_during_demos_and_play() {
    let catalog = Catalog::builtin().unwrap();
    let task = catalog.task("cube_grasping").unwrap();
    for embodiment in [Embodiment::Robot, Embodiment::Human] {
        let style = match embodiment {
            Embodiment::Robot => DemoStyle::Robot,
            Embodiment::Human => DemoStyle::Human,
        };
        let mut env = SimEnv::new(task, "white", embodiment).unwrap();
        let (mut lowest, mut fewest) = (0, usize::MAX);
        for seed in 0..3 {
            env.reset(seed).unwrap();
            let mut expert = Demonstrator::new(style, &task.success, seed);
            for _ in 0..task.horizon {
                let done = env.step(&expert.act(&env.state())).unwrap().success;
                let (low, count) = hand_extent(&env);
                (lowest, fewest) = (lowest.max(low), fewest.min(count));
                if done {
                    break;
                }
            }
        }
        let mut play = PlayGenerator::new(1);
        for _ in 0..60 {
            env.step(&play.act(&env.state())).unwrap();
            let (low, count) = hand_extent(&env);
            (lowest, fewest) = (lowest.max(low), fewest.min(count));
        }
        println!("{embodiment:?}: lowest hand row {lowest}, fewest visible hand pixels {fewest}");
        assert!(lowest <= 33, "{embodiment:?}: hand reaches row {lowest}");
        assert!(
            fewest >= 100,
            "{embodiment:?}: a frame shows only {fewest} hand pixels"
        );
    }
}
