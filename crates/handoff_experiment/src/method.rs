//! The BC methods compared in the experiment and what each trains on.
use serde::{Deserialize, Serialize};

/// A BC method compared in the experiment (the paper's §5 and ablations of §5.3).
///
/// Everything that sets one method apart from another is in [`Method::recipe`]: adding a method
/// is one variant here and one row there.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Robot demos only.
    Robot,
    /// Robot demos and robot play data.
    RobotPlay,
    /// Robot demos and human demos translated into robot frames by a CycleGAN, labeled by the
    /// unmasked inverse model; nothing masked (the paper's strongest baseline).
    #[serde(rename = "cyclegan")]
    CycleGan,
    /// Robot demos and masked human demos labeled by the inverse model (the paper's method).
    Ours,
    /// Ablation: inverse model and policy trained and run on unmasked images.
    NoMask,
    /// Ablation: masked images, but the policy is not conditioned on grasp state.
    NoGraspState,
    /// Diagnostic: robot demos and masked human demos with the simulator's true actions and
    /// grasp states (an upper bound for the inverse model's labels).
    OursTrueLabels,
    /// Diagnostic: as many robot demos as [`Method::Robot`]'s, spread over the robot variant and
    /// every human variant (an upper bound for coverage).
    RobotAllVariants,
    /// Diagnostic: the masked, inverse-model-labeled human demos alone.
    HumanOnly,
    /// Diagnostic: the masked human demos alone with the simulator's true actions and grasp
    /// states (against [`Method::HumanOnly`]: what the labels cost, apart from the person's style).
    HumanTrueLabels,
    /// Diagnostic: [`Method::Ours`] with the human demos' labels at the person's own pace, as
    /// the paper trains on them (what the BC config's `human_pace = "match_robot"` adds).
    OursPersonPace,
}

/// Which images a network sees: the training config's mask, or none.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Images {
    /// The config's mask applied (the paper's top 36 %).
    Masked,
    /// No mask.
    Unmasked,
}

impl Images {
    /// Both, in the order their stages are planned.
    pub const ALL: [Images; 2] = [Images::Masked, Images::Unmasked];

    /// The folder and display name.
    pub fn name(self) -> &'static str {
        match self {
            Images::Masked => "masked",
            Images::Unmasked => "unmasked",
        }
    }
}

/// A dataset a policy trains on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// The robot demos (in the robot variant).
    RobotDemos,
    /// Robot play across the play variants.
    Play,
    /// The human demos, labeled by the inverse model trained on play with these images.
    LabeledHuman(Images),
    /// The human demos translated into robot frames by the CycleGAN, labeled by the unmasked
    /// inverse model.
    TranslatedHuman,
    /// The human demos labeled with the simulator's true actions and grasp states.
    TrueLabeledHuman,
    /// Robot demos spread over the robot variant and every human variant.
    RobotAllVariants,
}

/// What a method trains on and how its policy differs from the config.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Recipe {
    /// The spec-file name (also the method's folder name).
    pub key: &'static str,
    /// The column heading of the report (the paper's names).
    pub label: &'static str,
    /// The datasets the policy trains on, in order.
    pub sources: &'static [Source],
    /// The images the policy sees.
    pub images: Images,
    /// Whether the policy is conditioned on grasp state.
    pub grasp_state: bool,
    /// Whether the method is a diagnostic the simulator's ground truth allows: reported in its
    /// own table, never in the paper's comparison.
    pub diagnostic: bool,
    /// Whether the human demos' labels keep the person's pace whatever the BC config says.
    pub person_pace: bool,
}

impl Method {
    /// Every method, in the report's column order.
    pub const ALL: [Method; 11] = [
        Method::Robot,
        Method::RobotPlay,
        Method::CycleGan,
        Method::Ours,
        Method::NoMask,
        Method::NoGraspState,
        Method::OursTrueLabels,
        Method::RobotAllVariants,
        Method::HumanOnly,
        Method::HumanTrueLabels,
        Method::OursPersonPace,
    ];

    /// The method's data sources and policy overrides.
    pub fn recipe(self) -> Recipe {
        use Images::{Masked, Unmasked};
        use Source::{
            LabeledHuman, Play, RobotAllVariants, RobotDemos, TranslatedHuman, TrueLabeledHuman,
        };
        let r = |key, label, sources, images, grasp_state| Recipe {
            key,
            label,
            sources,
            images,
            grasp_state,
            diagnostic: false,
            person_pace: false,
        };
        let diagnostic = |key, label, sources| Recipe {
            diagnostic: true,
            ..r(key, label, sources, Masked, true)
        };
        match self {
            Method::Robot => r("robot", "robot", &[RobotDemos], Masked, true),
            Method::RobotPlay => r(
                "robot_play",
                "robot + play",
                &[RobotDemos, Play],
                Masked,
                true,
            ),
            Method::CycleGan => r(
                "cyclegan",
                "robot + human w/ CycleGAN",
                &[RobotDemos, TranslatedHuman],
                Unmasked,
                true,
            ),
            Method::Ours => r(
                "ours",
                "robot + human w/ mask (ours)",
                &[RobotDemos, LabeledHuman(Masked)],
                Masked,
                true,
            ),
            Method::NoMask => r(
                "no_mask",
                "robot + human, no mask",
                &[RobotDemos, LabeledHuman(Unmasked)],
                Unmasked,
                true,
            ),
            Method::NoGraspState => r(
                "no_grasp_state",
                "robot + human w/ mask, no grasp state",
                &[RobotDemos, LabeledHuman(Masked)],
                Masked,
                false,
            ),
            Method::OursTrueLabels => diagnostic(
                "ours_true_labels",
                "robot + human w/ true labels",
                &[RobotDemos, TrueLabeledHuman],
            ),
            Method::RobotAllVariants => diagnostic(
                "robot_all_variants",
                "robot in every variant",
                &[RobotAllVariants],
            ),
            Method::HumanOnly => diagnostic("human_only", "human only", &[LabeledHuman(Masked)]),
            Method::HumanTrueLabels => diagnostic(
                "human_true_labels",
                "human w/ true labels",
                &[TrueLabeledHuman],
            ),
            Method::OursPersonPace => Recipe {
                person_pace: true,
                ..diagnostic(
                    "ours_person_pace",
                    "ours, labels at the person's pace",
                    &[RobotDemos, LabeledHuman(Masked)],
                )
            },
        }
    }

    /// The spec-file name of the method.
    pub fn key(self) -> &'static str {
        self.recipe().key
    }

    /// The column heading used in the report (the paper's names).
    pub fn label(self) -> &'static str {
        self.recipe().label
    }

    /// Whether the method is a diagnostic (reported apart from the paper's methods).
    pub fn is_diagnostic(self) -> bool {
        self.recipe().diagnostic
    }

    /// Whether the method trains on `source`.
    pub fn uses(self, source: Source) -> bool {
        self.recipe().sources.contains(&source)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_the_serde_names_and_every_paper_method_starts_from_robot_demos() {
        for m in Method::ALL {
            let json = serde_json::to_string(&m).unwrap();
            assert_eq!(json, format!("\"{}\"", m.key()));
            if m.is_diagnostic() {
                continue;
            }
            assert_eq!(
                m.recipe().sources.first(),
                Some(&Source::RobotDemos),
                "{m:?}"
            );
        }
    }

    #[test]
    fn the_ablations_differ_from_ours_in_one_thing_each() {
        let ours = Method::Ours.recipe();
        let no_mask = Method::NoMask.recipe();
        assert_eq!(no_mask.images, Images::Unmasked);
        assert!(Method::NoMask.uses(Source::LabeledHuman(Images::Unmasked)));
        let no_grasp = Method::NoGraspState.recipe();
        assert_eq!(
            (no_grasp.sources, no_grasp.images),
            (ours.sources, ours.images)
        );
        assert!(ours.grasp_state && !no_grasp.grasp_state);
        let cyclegan = Method::CycleGan.recipe();
        assert_eq!(
            cyclegan.sources,
            [Source::RobotDemos, Source::TranslatedHuman]
        );
        assert_eq!(
            (cyclegan.images, cyclegan.grasp_state),
            (Images::Unmasked, true)
        );
    }

    #[test]
    fn the_diagnostics_come_after_the_paper_methods_and_see_what_ours_sees() {
        let paper: Vec<Method> = Method::ALL
            .into_iter()
            .filter(|m| !m.is_diagnostic())
            .collect();
        assert_eq!(paper, Method::ALL[..6]);
        let ours = Method::Ours.recipe();
        for m in &Method::ALL[6..] {
            let d = m.recipe();
            assert!(d.diagnostic, "{m:?}");
            assert_eq!((d.images, d.grasp_state), (ours.images, ours.grasp_state));
        }
        let true_labels = Method::OursTrueLabels.recipe().sources;
        assert_eq!(true_labels, [Source::RobotDemos, Source::TrueLabeledHuman]);
        assert_eq!(
            Method::HumanOnly.recipe().sources,
            [Source::LabeledHuman(Images::Masked)]
        );
        assert!(!Method::RobotAllVariants.uses(Source::RobotDemos));
        assert_eq!(
            Method::HumanTrueLabels.recipe().sources,
            [Source::TrueLabeledHuman]
        );
    }
}
