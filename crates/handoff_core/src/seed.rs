//! The one place where a random seed is derived from another.
//!
//! Every random stream of handoff starts from a base seed (the `seed` of a collection request,
//! of a training config or of an experiment) and a purpose. [`derive_seed`] is the only function
//! that turns the two into the seed of that stream, and [`SeedStream`] names every purpose, so
//! two streams cannot end up sharing a seed by accident and a reader finds each scheme in one
//! place.
//!
//! The formulas are frozen: changing one changes every dataset, split or evaluation drawn
//! through it. Each is pinned by a unit test below.
//!
//! ```
//! use handoff_core::seed::{derive_seed, SeedStream};
//! let episode = derive_seed(7, SeedStream::CollectionEpisode { index: 3 });
//! let first_attempt = derive_seed(episode, SeedStream::CollectionRetry { attempt: 0 });
//! assert_ne!(episode, first_attempt);
//! assert_eq!(derive_seed(2, SeedStream::EvaluationTrial { trial: 5 }), 1_020_005);
//! ```

/// What a derived seed is for. The base seed passed to [`derive_seed`] with each stream is
/// given in the variant's documentation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SeedStream {
    /// The scripted demonstrator's own stream (a person's pace, pauses, tremor and aiming
    /// error); the base is the episode's seed. Formula: `base ^ 0xd3e0_5eed`.
    Demonstrator,
    /// The play generator's stream (which behaviour comes next, its goals, speed, habits and
    /// noise); the base is the episode's seed. Formula: `base ^ 0x91a7_5eed`.
    Play,
    /// The seed of episode `index` of a collection request; the base is the request's seed.
    /// Formula: splitmix mixing of `base` and `index` (see [`mix`]).
    CollectionEpisode {
        /// The episode's index in the request (0-based).
        index: u64,
    },
    /// The seed of retry `attempt` (0 for the first try) of a demonstration; the base is the
    /// episode's seed. Formula: splitmix mixing of `base` and `attempt` (see [`mix`]).
    CollectionRetry {
        /// The attempt (0-based).
        attempt: u64,
    },
    /// The collection seed of an experiment's robot demonstrations; the base is the experiment
    /// seed. Formula: `base`.
    RobotDemoData,
    /// The collection seed of an experiment's human demonstrations; the base is the experiment
    /// seed. Formula: `base + 1`.
    HumanDemoData,
    /// The collection seed of an experiment's play data; the base is the experiment seed.
    /// Formula: `base + 2`.
    PlayData,
    /// The collection seed of an experiment's diagnostic robot demonstrations spread over the
    /// robot variant and every human variant; the base is the experiment seed.
    /// Formula: `base + 3`.
    RobotAllVariantsData,
    /// The shuffle that holds out validation episodes; the base is the training seed.
    /// Formula: `base + 0x9E37_79B9_7F4A_7C15` (wrapping).
    ValidationSplit,
    /// Which human frame each robot frame is paired with in CycleGAN's unpaired samples; the
    /// base is the training seed. Formula: `base ^ 0xc1c1_e6a0`.
    UnpairedFrames,
    /// The environment seed of evaluation trial `trial`; the base is the experiment seed.
    /// Formula: `1_000_000 + base * 10_000 + trial`, far from the seeds of collected data.
    EvaluationTrial {
        /// The trial's index within its variant (0-based).
        trial: u64,
    },
}

/// Offset of the validation split's stream from the training seed (the golden-ratio constant).
const SPLIT_OFFSET: u64 = 0x9E37_79B9_7F4A_7C15;
/// First seed of evaluation trials.
const EVAL_BASE: u64 = 1_000_000;
/// Seeds reserved for each experiment seed's evaluation trials.
const EVAL_PER_SEED: u64 = 10_000;

/// The seed of `stream` derived from `base`. Identical inputs give identical seeds on every
/// platform; see each [`SeedStream`] variant for its formula.
pub fn derive_seed(base: u64, stream: SeedStream) -> u64 {
    match stream {
        SeedStream::Demonstrator => base ^ 0xd3e0_5eed,
        SeedStream::Play => base ^ 0x91a7_5eed,
        SeedStream::CollectionEpisode { index } => mix(base, index),
        SeedStream::CollectionRetry { attempt } => mix(base, attempt),
        SeedStream::RobotDemoData => base,
        SeedStream::HumanDemoData => base + 1,
        SeedStream::PlayData => base + 2,
        SeedStream::RobotAllVariantsData => base + 3,
        SeedStream::ValidationSplit => base.wrapping_add(SPLIT_OFFSET),
        SeedStream::UnpairedFrames => base ^ 0xc1c1_e6a0,
        SeedStream::EvaluationTrial { trial } => EVAL_BASE + base * EVAL_PER_SEED + trial,
    }
}

/// Mixes `b` into `a` with two rounds of splitmix64, so that nearby pairs give unrelated seeds.
fn mix(a: u64, b: u64) -> u64 {
    splitmix(splitmix(a) ^ b.wrapping_mul(0x9e37_79b9_7f4a_7c15))
}

/// One step of the splitmix64 generator (Steele, Lea and Flood 2014) as a bijective hash.
fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demonstrator_stream_is_pinned() {
        assert_eq!(derive_seed(0, SeedStream::Demonstrator), 0xd3e0_5eed);
        assert_eq!(derive_seed(42, SeedStream::Demonstrator), 42 ^ 0xd3e0_5eed);
        assert_eq!(derive_seed(0xd3e0_5eed, SeedStream::Demonstrator), 0);
    }

    #[test]
    fn play_stream_is_pinned() {
        assert_eq!(derive_seed(0, SeedStream::Play), 0x91a7_5eed);
        assert_eq!(derive_seed(7, SeedStream::Play), 7 ^ 0x91a7_5eed);
        assert_eq!(derive_seed(u64::MAX, SeedStream::Play), !0x91a7_5eed);
    }

    #[test]
    fn collection_episode_stream_is_pinned() {
        let at = |base, index| derive_seed(base, SeedStream::CollectionEpisode { index });
        assert_eq!(at(0, 0), 0xa706_dd2f_4d19_7e6f);
        assert_eq!(at(7, 0), 0xb8b4_c297_7eab_ce45);
        assert_eq!(at(7, 1), 0x6e7c_e04a_63ac_7dd2);
        assert_eq!(at(9, 2), 0x0fc4_862f_713c_d653);
    }

    #[test]
    fn collection_retry_stream_is_pinned_and_shares_the_episode_mixing() {
        let retry = |base, attempt| derive_seed(base, SeedStream::CollectionRetry { attempt });
        let episode = |base, index| derive_seed(base, SeedStream::CollectionEpisode { index });
        assert_eq!(retry(0, 0), 0xa706_dd2f_4d19_7e6f);
        assert_eq!(retry(12345, 3), 0xa6fb_5805_0375_4c91);
        assert_eq!(retry(12345, 3), episode(12345, 3));
        assert_ne!(retry(12345, 3), retry(12345, 2));
    }

    #[test]
    fn experiment_data_streams_are_pinned() {
        assert_eq!(derive_seed(0, SeedStream::RobotDemoData), 0);
        assert_eq!(derive_seed(41, SeedStream::RobotDemoData), 41);
        assert_eq!(derive_seed(0, SeedStream::HumanDemoData), 1);
        assert_eq!(derive_seed(41, SeedStream::HumanDemoData), 42);
        assert_eq!(derive_seed(0, SeedStream::PlayData), 2);
        assert_eq!(derive_seed(41, SeedStream::PlayData), 43);
    }

    #[test]
    fn robot_all_variants_data_stream_is_pinned() {
        assert_eq!(derive_seed(0, SeedStream::RobotAllVariantsData), 3);
        assert_eq!(derive_seed(41, SeedStream::RobotAllVariantsData), 44);
    }

    #[test]
    fn unpaired_frames_stream_is_pinned() {
        assert_eq!(derive_seed(0, SeedStream::UnpairedFrames), 0xc1c1_e6a0);
        assert_eq!(derive_seed(3, SeedStream::UnpairedFrames), 3 ^ 0xc1c1_e6a0);
    }

    #[test]
    fn validation_split_stream_is_pinned() {
        assert_eq!(
            derive_seed(0, SeedStream::ValidationSplit),
            0x9E37_79B9_7F4A_7C15
        );
        assert_eq!(
            derive_seed(3, SeedStream::ValidationSplit),
            0x9E37_79B9_7F4A_7C18
        );
        assert_eq!(
            derive_seed(u64::MAX, SeedStream::ValidationSplit),
            0x9E37_79B9_7F4A_7C14
        );
    }

    #[test]
    fn evaluation_trial_stream_is_pinned() {
        let trial = |base, trial| derive_seed(base, SeedStream::EvaluationTrial { trial });
        assert_eq!(trial(0, 0), 1_000_000);
        assert_eq!(trial(0, 19), 1_000_019);
        assert_eq!(trial(3, 7), 1_030_007);
    }

    #[test]
    fn splitmix_matches_the_reference_sequence() {
        // The first outputs of the reference splitmix64 seeded with 0 (x advanced by the golden
        // ratio each call, which `splitmix` does on entry).
        assert_eq!(splitmix(0), 0xe220_a839_7b1d_cdaf);
        assert_eq!(splitmix(0x9e37_79b9_7f4a_7c15), 0x6e78_9e6a_a1b9_65f4);
    }
}
