//! The experiment spec file (TOML) and the [`Plan`] it resolves to: every name checked against
//! the task catalog, every training config read, overridden and validated, before any work.
use crate::error::{ExperimentError, Result};
use crate::eval::EvalSpec;
use crate::method::{Images, Method, Source};
use handoff_core::seed::{derive_seed, SeedStream};
use handoff_core::{Embodiment, EpisodeKind};
use handoff_learn::config::HumanPace;
use handoff_learn::{BcTrainConfig, CycleGanTrainConfig, IdmTrainConfig, LearnError, MaskSpec};
use handoff_sim::{Catalog, StyleGap};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Which network config to use and how long to train it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkSpec {
    /// The training config TOML, relative to the spec file.
    pub config: PathBuf,
    /// Training steps (overrides the config's).
    pub steps: Option<usize>,
}

/// One task of the experiment: what to collect and where to evaluate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    /// Task name from the catalog, or the path of a task file (ending in `.toml`, relative to
    /// the spec file).
    pub task: String,
    /// This entry's name in the experiment: its folders, stage names, table heading and
    /// `play_from` target (default: the task's name). Two entries of one task (its environment-
    /// and its task-generalization experiment) need different ids.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// The one variant the robot demos are collected in.
    pub robot_variant: String,
    /// Number of robot demos.
    pub robot_demos: usize,
    /// Variants the human demos are collected in.
    pub human_variants: Vec<String>,
    /// Human demos per human variant.
    pub human_demos_per_variant: usize,
    /// Variants the robot play data covers (none with `play_from`).
    #[serde(default)]
    pub play_variants: Vec<String>,
    /// Steps of robot play (0 with `play_from`).
    #[serde(default)]
    pub play_steps: usize,
    /// Length of each play episode, steps (default [`handoff_sim::PLAY_EPISODE_STEPS`]): each
    /// episode starts from the task's start, so shorter episodes show the start more often.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub play_episode_steps: Option<usize>,
    /// Train on the play data of this earlier task of the spec instead of collecting its own:
    /// its play, its inverse models (so the labels come from them) and its CycleGAN's robot
    /// domain. The paper shares each play set between an environment-generalization and a
    /// task-generalization experiment (reaching with cube stacking, cube grasping with cube
    /// pick-and-place).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub play_from: Option<String>,
    /// Variants the policies are evaluated in (default: the robot variant and the human variants).
    #[serde(default)]
    pub eval_variants: Vec<String>,
    /// Rollouts per variant.
    pub trials: usize,
    /// How far the simulated person's style is from the robot expert's, 0 to 1 (default 1: the
    /// full human style; 0: the person demonstrates as the scripted expert does).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub human_style_gap: Option<f32>,
    /// Task generalization: the robot demos perform only this subtask of the task (for example
    /// `grasp`), while the human demos and the evaluation do the whole task. Absent: the robot
    /// demos do the whole task (environment generalization).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot_subtask: Option<String>,
    /// With `robot_subtask`: the fraction of human demos that begin only once that subtask is
    /// done (the paper's human videos of "the portions of the task that follow the grasp"; the
    /// rest show the whole task). Absent: every human demo shows the whole task.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub human_after_subtask: Option<f32>,
    /// This task's own BC training config (and steps), relative to the spec file, instead of
    /// the experiment's `[bc]`: every method of the task trains with it, each still with its
    /// own images and grasp-state choice.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bc: Option<NetworkSpec>,
}

impl TaskSpec {
    /// The evaluation variants, defaulted.
    pub fn eval_variants(&self) -> Vec<String> {
        if !self.eval_variants.is_empty() {
            return self.eval_variants.clone();
        }
        let mut v = vec![self.robot_variant.clone()];
        v.extend(
            self.human_variants
                .iter()
                .filter(|h| **h != self.robot_variant)
                .cloned(),
        );
        v
    }
}

/// The whole experiment file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    /// A name for the experiment.
    pub name: String,
    /// Base seed of every stage.
    pub seed: u64,
    /// The methods to train and evaluate.
    pub methods: Vec<Method>,
    /// The inverse dynamics model.
    pub idm: NetworkSpec,
    /// The BC policies.
    pub bc: NetworkSpec,
    /// The CycleGAN of the `cyclegan` method (needed only with it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cyclegan: Option<NetworkSpec>,
    /// The tasks.
    pub tasks: Vec<TaskSpec>,
}

/// How much one collection gathers (the stage-key form of `handoff_sim::Amount`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CollectAmount {
    /// This many episodes.
    Episodes(usize),
    /// At least this many steps.
    Steps(usize),
}

impl CollectAmount {
    /// The simulator's form.
    pub fn to_sim(self) -> handoff_sim::Amount {
        match self {
            CollectAmount::Episodes(n) => handoff_sim::Amount::Episodes(n),
            CollectAmount::Steps(n) => handoff_sim::Amount::Steps(n),
        }
    }

    /// Episodes or steps: the length of a progress bar.
    pub fn count(self) -> usize {
        match self {
            CollectAmount::Episodes(n) | CollectAmount::Steps(n) => n,
        }
    }
}

/// The datasets a task collects (each only where a planned method needs it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DataKind {
    /// Robot demos in the robot variant.
    RobotDemos,
    /// Human demos in the human variants.
    HumanDemos,
    /// Robot play across the play variants.
    Play,
    /// Diagnostic robot demos, as many as [`DataKind::RobotDemos`], spread over the robot variant
    /// and every human variant.
    RobotAllVariants,
}

impl DataKind {
    /// Every kind, in planning order.
    pub const ALL: [DataKind; 4] = [
        DataKind::RobotDemos,
        DataKind::HumanDemos,
        DataKind::Play,
        DataKind::RobotAllVariants,
    ];

    /// The seed stream its collection draws from.
    fn seed_stream(self) -> SeedStream {
        match self {
            DataKind::RobotDemos => SeedStream::RobotDemoData,
            DataKind::HumanDemos => SeedStream::HumanDemoData,
            DataKind::Play => SeedStream::PlayData,
            DataKind::RobotAllVariants => SeedStream::RobotAllVariantsData,
        }
    }

    /// The folder name.
    pub fn name(self) -> &'static str {
        match self {
            DataKind::RobotDemos => "robot_demos",
            DataKind::HumanDemos => "human_demos",
            DataKind::Play => "play",
            DataKind::RobotAllVariants => "robot_all_variants",
        }
    }
}

/// One dataset to collect: the simulator request, resolved.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Collection {
    /// Task name.
    pub task: String,
    /// Which of the task's datasets.
    pub data: DataKind,
    /// Who holds the camera.
    pub embodiment: Embodiment,
    /// Demos or play.
    pub kind: EpisodeKind,
    /// Variants cycled through.
    pub variants: Vec<String>,
    /// How much.
    pub amount: CollectAmount,
    /// Base seed.
    pub seed: u64,
    /// The simulated person's style gap (human demos; absent: the default full gap, so the
    /// stage keys of specs that do not set it are unchanged).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub style_gap: Option<f32>,
    /// Human demos that begin after a subtask: its name and the fraction of them (absent:
    /// every demo whole, so the stage keys of specs that do not set it are unchanged).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub after_subtask: Option<(String, f32)>,
    /// Play cut into episodes of this many steps (absent: [`handoff_sim::PLAY_EPISODE_STEPS`]).
    /// The stage key holds the length either way, so it is not serialized here.
    #[serde(skip)]
    pub play_episode_steps: Option<usize>,
}

impl Collection {
    /// The length of this collection's play episodes.
    pub fn play_episode_steps(&self) -> usize {
        self.play_episode_steps
            .unwrap_or(handoff_sim::PLAY_EPISODE_STEPS)
    }

    /// The simulator's style gap of this collection.
    pub fn style_gap(&self) -> StyleGap {
        self.style_gap
            .and_then(StyleGap::new)
            .unwrap_or(StyleGap::FULL)
    }
}

/// One task, resolved: its collections and its evaluation.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskPlan {
    /// Task name (in the catalog).
    pub task: String,
    /// The entry's name in the experiment (the spec's `id`, or the task name): folders, stage
    /// names, tables.
    pub id: String,
    /// For a task loaded from a file, the FNV-1a hash of the file's text (hex): collection and
    /// evaluation stages key on it, so editing the file reruns them. `None` for builtin tasks.
    pub task_file: Option<String>,
    /// The variant of the robot demos.
    pub robot_variant: String,
    /// The subtask the robot demos perform (task generalization), if not the whole task.
    pub robot_subtask: Option<String>,
    /// The earlier task whose play data and inverse models this one shares, if any.
    pub play_from: Option<String>,
    /// Every dataset it may collect, in [`DataKind::ALL`] order.
    pub collections: [Collection; 4],
    /// Where and how often every policy is evaluated.
    pub eval: EvalSpec,
    /// The task's own BC config (the spec's `bc` of the task), if it has one.
    pub bc: Option<BcTrainConfig>,
}

impl TaskPlan {
    /// The collection of one kind.
    pub fn collection(&self, data: DataKind) -> &Collection {
        &self.collections[data as usize]
    }
}

/// A spec resolved against its file's folder and checked against the catalog.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// The experiment's name.
    pub name: String,
    /// Base seed of every stage.
    pub seed: u64,
    /// The methods, in report column order, each once.
    pub methods: Vec<Method>,
    /// The inverse-model config as read, steps override applied, validated.
    pub idm: IdmTrainConfig,
    /// The BC config as read, steps override applied, validated.
    pub bc: BcTrainConfig,
    /// The CycleGAN config as read, steps override applied, validated (with the `cyclegan` method).
    pub cyclegan: Option<CycleGanTrainConfig>,
    /// The tasks, in spec order.
    pub tasks: Vec<TaskPlan>,
}

impl Plan {
    /// The inverse models the methods need (masked first), each trained once per task; the
    /// unmasked one also labels the CycleGAN's translations.
    pub fn idm_images(&self) -> Vec<Images> {
        let needs = |i: Images| {
            self.methods.iter().any(|m| {
                m.uses(Source::LabeledHuman(i))
                    || (i == Images::Unmasked && m.uses(Source::TranslatedHuman))
            })
        };
        Images::ALL.into_iter().filter(|&i| needs(i)).collect()
    }

    /// Whether a method trains on CycleGAN translations.
    pub fn uses_cyclegan(&self) -> bool {
        self.methods.iter().any(|m| m.uses(Source::TranslatedHuman))
    }

    /// The inverse-model config for `images`.
    pub fn idm_config(&self, images: Images) -> IdmTrainConfig {
        let mut config = self.idm.clone();
        config.mask = mask(config.mask, images);
        config
    }

    /// The experiment's BC config for `method`: its images and grasp-state override applied.
    pub fn bc_config(&self, method: Method) -> BcTrainConfig {
        method_bc_config(&self.bc, method)
    }

    /// The BC config of `method` on `task`: the task's own config if it has one, else the
    /// experiment's, with the method's images and grasp-state override applied.
    pub fn task_bc_config(&self, task: &TaskPlan, method: Method) -> BcTrainConfig {
        method_bc_config(task.bc.as_ref().unwrap_or(&self.bc), method)
    }
}

/// `config` with `method`'s images, grasp state and pacing applied.
fn method_bc_config(config: &BcTrainConfig, method: Method) -> BcTrainConfig {
    let recipe = method.recipe();
    let mut config = config.clone();
    config.mask = mask(config.mask, recipe.images);
    config.network.grasp_state = recipe.grasp_state;
    if recipe.person_pace {
        config.human_pace = HumanPace::AsLabeled;
    }
    config
}

fn mask(configured: MaskSpec, images: Images) -> MaskSpec {
    match images {
        Images::Masked => configured,
        Images::Unmasked => MaskSpec::none(),
    }
}

impl ExperimentSpec {
    /// Parses a spec file.
    pub fn from_file(path: &Path) -> Result<ExperimentSpec> {
        let text = std::fs::read_to_string(path).map_err(|source| ExperimentError::Io {
            path: path.into(),
            source,
        })?;
        toml::from_str(&text).map_err(|e| ExperimentError::Spec {
            path: path.into(),
            reason: e.to_string(),
        })
    }

    /// Checks every name against the catalog, reads and validates both training configs (with
    /// the steps overrides) against every task's images and actions, before any work is done.
    /// Task files named by `task` are loaded into `catalog` (the stages then key on their text).
    pub fn plan(self, path: &Path, catalog: &mut Catalog) -> Result<Plan> {
        let bad = |reason: String| ExperimentError::Spec {
            path: path.into(),
            reason,
        };
        let methods = self.methods().map_err(bad)?;
        let base = path.parent().unwrap_or(Path::new("."));
        let (idm, bc) = read_networks(base, &self.idm, &self.bc).map_err(bad)?;
        let cyclegan = match (&self.cyclegan, methods.contains(&Method::CycleGan)) {
            (Some(spec), _) => Some(read_cyclegan(base, spec).map_err(bad)?),
            (None, true) => return Err(bad(CYCLEGAN_NEEDED.into())),
            (None, false) => None,
        };
        let mut plan = Plan {
            name: self.name.clone(),
            seed: self.seed,
            methods,
            idm,
            bc,
            cyclegan,
            tasks: vec![],
        };
        for t in &self.tasks {
            let name = catalog
                .resolve(&t.task, base)
                .map_err(|e| bad(format!("tasks: {e}")))?;
            let id = t.id.clone().unwrap_or_else(|| name.clone());
            if id.is_empty()
                || !id
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
            {
                return Err(bad(format!(
                    "task {name}: id {id:?} must be letters, digits, `_` or `-` (it names folders)"
                )));
            }
            if plan.tasks.iter().any(|p| p.id == id) {
                return Err(bad(format!(
                    "task {id} is listed twice: an experiment names its folders after each \
                     entry, so give the second one an `id` of its own"
                )));
            }
            let t = TaskSpec {
                task: name,
                id: Some(id),
                ..t.clone()
            };
            let task = self.task_plan(&t, &plan, catalog, base).map_err(bad)?;
            plan.tasks.push(task);
        }
        if plan.tasks.is_empty() {
            return Err(bad("`tasks` must not be empty".into()));
        }
        Ok(plan)
    }

    /// The methods in report order; an empty list or a repeated method is an error.
    fn methods(&self) -> std::result::Result<Vec<Method>, String> {
        if self.methods.is_empty() {
            return Err("`methods` must not be empty".into());
        }
        let mut sorted = self.methods.clone();
        sorted.sort();
        if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
            return Err(format!("method {:?} is listed twice", w[0].key()));
        }
        Ok(Method::ALL
            .into_iter()
            .filter(|m| self.methods.contains(m))
            .collect())
    }

    fn task_plan(
        &self,
        t: &TaskSpec,
        plan: &Plan,
        catalog: &Catalog,
        base: &Path,
    ) -> std::result::Result<TaskPlan, String> {
        let task = catalog.task(&t.task).map_err(|e| format!("tasks: {e}"))?;
        let known = task.variant_names();
        let all = std::iter::once(&t.robot_variant)
            .chain(&t.human_variants)
            .chain(&t.play_variants)
            .chain(&t.eval_variants);
        for v in all {
            if !known.contains(&v.as_str()) {
                return Err(format!(
                    "task {}: unknown variant {v:?}; known: {}",
                    t.task,
                    known.join(", ")
                ));
            }
        }
        if t.robot_demos == 0
            || t.trials == 0
            || t.human_variants.is_empty()
            || t.human_demos_per_variant == 0
        {
            return Err(format!("task {}: robot_demos, trials, human_variants and human_demos_per_variant must be non-zero", t.task));
        }
        if let Some(sub) = t.robot_subtask.as_deref() {
            if task.subtask(sub).is_none() {
                return Err(format!(
                    "task {}: unknown robot_subtask {sub:?}; the task's subtasks: {}",
                    t.task,
                    none_or_list(&task.subtask_names())
                ));
            }
        }
        match (t.human_after_subtask, &t.robot_subtask) {
            (Some(f), _) if !(0.0..=1.0).contains(&f) => {
                return Err(format!(
                    "task {}: human_after_subtask {f} must be within [0, 1]",
                    t.task
                ))
            }
            (Some(_), None) => {
                return Err(format!(
                "task {}: human_after_subtask needs robot_subtask (the part the human demos skip)",
                t.task
            ))
            }
            _ => {}
        }
        if let Some(gap) = t.human_style_gap.filter(|g| StyleGap::new(*g).is_none()) {
            return Err(format!(
                "task {}: human_style_gap {gap} must be within [0, 1]",
                t.task
            ));
        }
        let needs_play = plan.methods.iter().any(|m| {
            m.recipe().sources.iter().any(|s| {
                matches!(
                    s,
                    Source::Play | Source::LabeledHuman(_) | Source::TranslatedHuman
                )
            })
        });
        if let Some(from) = &t.play_from {
            let Some(source) = plan.tasks.iter().find(|p| p.id == *from) else {
                return Err(format!(
                    "task {}: play_from {from:?} is not a task (or id) listed before it",
                    t.task
                ));
            };
            if source.play_from.is_some() {
                return Err(format!(
                    "task {}: play_from {from:?} shares another task's play itself; name that task",
                    t.task
                ));
            }
            let source_space = catalog.task(&source.task).map_err(|e| e.to_string())?;
            if source_space.action_space != task.action_space {
                return Err(format!(
                    "task {}: play_from {from:?} acts in another action space",
                    t.task
                ));
            }
            if t.play_steps != 0 || !t.play_variants.is_empty() || t.play_episode_steps.is_some() {
                return Err(format!(
                    "task {}: its play comes from {from}; remove play_steps, play_variants and play_episode_steps",
                    t.task
                ));
            }
        } else if t.play_episode_steps == Some(0) {
            return Err(format!(
                "task {}: play_episode_steps must be at least 1",
                t.task
            ));
        } else if needs_play && (t.play_steps == 0 || t.play_variants.is_empty()) {
            return Err(format!(
                "task {}: robot_play and the inverse model need play_steps and play_variants",
                t.task
            ));
        }
        let bc = match &t.bc {
            Some(spec) => Some(read_bc(base, &format!("task {}: bc", t.task), spec)?),
            None => None,
        };
        let task_bc = bc.as_ref().unwrap_or(&plan.bc);
        check_networks(plan, task_bc, &t.task, task.action_space.dim())?;
        Ok(TaskPlan {
            task: t.task.clone(),
            id: t.id.clone().unwrap_or_else(|| t.task.clone()),
            task_file: catalog
                .file_text(&t.task)
                .map(|text| format!("{:016x}", crate::stage::fnv1a(text.as_bytes()))),
            robot_variant: t.robot_variant.clone(),
            robot_subtask: t.robot_subtask.clone(),
            play_from: t.play_from.clone(),
            collections: DataKind::ALL.map(|data| collection(t, data, self.seed)),
            eval: EvalSpec {
                task: t.task.clone(),
                variants: t.eval_variants(),
                trials: t.trials,
                seed: self.seed,
            },
            bc,
        })
    }
}

/// The request of one of a task's datasets.
fn collection(t: &TaskSpec, data: DataKind, seed: u64) -> Collection {
    let (embodiment, kind, variants, amount) = match data {
        DataKind::RobotDemos => (
            Embodiment::Robot,
            EpisodeKind::Demo,
            vec![t.robot_variant.clone()],
            CollectAmount::Episodes(t.robot_demos),
        ),
        DataKind::HumanDemos => (
            Embodiment::Human,
            EpisodeKind::Demo,
            t.human_variants.clone(),
            CollectAmount::Episodes(t.human_demos_per_variant * t.human_variants.len()),
        ),
        DataKind::Play => (
            Embodiment::Robot,
            EpisodeKind::Play,
            t.play_variants.clone(),
            CollectAmount::Steps(t.play_steps),
        ),
        DataKind::RobotAllVariants => (
            Embodiment::Robot,
            EpisodeKind::Demo,
            robot_and_human_variants(t),
            CollectAmount::Episodes(t.robot_demos),
        ),
    };
    // Robot demos of a task-generalization task do only its subtask (`<task>.<subtask>`).
    let task = match (&t.robot_subtask, embodiment, kind) {
        (Some(sub), Embodiment::Robot, EpisodeKind::Demo) => {
            format!("{}{}{sub}", t.task, handoff_sim::SUBTASK_SEPARATOR)
        }
        _ => t.task.clone(),
    };
    Collection {
        task,
        data,
        embodiment,
        kind,
        variants,
        amount,
        seed: derive_seed(seed, data.seed_stream()),
        style_gap: t
            .human_style_gap
            .filter(|_| data == DataKind::HumanDemos)
            .and_then(StyleGap::new)
            .and_then(StyleGap::recorded),
        after_subtask: match (data, &t.robot_subtask, t.human_after_subtask) {
            (DataKind::HumanDemos, Some(sub), Some(f)) => Some((sub.clone(), f)),
            _ => None,
        },
        play_episode_steps: t.play_episode_steps.filter(|_| data == DataKind::Play),
    }
}

/// A list of names for a message, or "none".
fn none_or_list(names: &[&str]) -> String {
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

/// The robot variant, then every human variant not already listed.
fn robot_and_human_variants(t: &TaskSpec) -> Vec<String> {
    let mut variants = vec![t.robot_variant.clone()];
    for v in &t.human_variants {
        if !variants.contains(v) {
            variants.push(v.clone());
        }
    }
    variants
}

/// Reads a training config relative to the spec, applies the steps override and validates it.
/// Both training configs of a spec, read relative to `base` with their steps overrides.
pub(crate) fn read_networks(
    base: &Path,
    idm: &NetworkSpec,
    bc: &NetworkSpec,
) -> std::result::Result<(IdmTrainConfig, BcTrainConfig), String> {
    let idm = read_network(base, "idm", idm, IdmTrainConfig::from_toml_file, |c, s| {
        c.train.steps = s;
        c.validate()
    })?;
    Ok((idm, read_bc(base, "bc", bc)?))
}

/// A BC config of a spec (`field` names it in errors), read relative to `base` with its steps
/// override.
fn read_bc(
    base: &Path,
    field: &str,
    spec: &NetworkSpec,
) -> std::result::Result<BcTrainConfig, String> {
    read_network(base, field, spec, BcTrainConfig::from_toml_file, |c, s| {
        c.train.steps = s;
        c.validate()
    })
}

/// Why a spec with the `cyclegan` method and no `[cyclegan]` section is refused.
pub(crate) const CYCLEGAN_NEEDED: &str = "method cyclegan needs a [cyclegan] section naming its \
    training config (e.g. config = \"../cyclegan/cpu.toml\")";

/// The CycleGAN config of a spec, read relative to `base` with its steps override.
pub(crate) fn read_cyclegan(
    base: &Path,
    spec: &NetworkSpec,
) -> std::result::Result<CycleGanTrainConfig, String> {
    read_network(
        base,
        "cyclegan",
        spec,
        CycleGanTrainConfig::from_toml_file,
        |c, s| {
            c.train.steps = s;
            c.validate()
        },
    )
}

fn read_network<C>(
    base: &Path,
    field: &str,
    spec: &NetworkSpec,
    read: fn(&Path) -> handoff_learn::Result<C>,
    set_steps: fn(&mut C, usize) -> handoff_learn::Result<()>,
) -> std::result::Result<C, String> {
    let full = base.join(&spec.config);
    if !full.is_file() {
        return Err(format!("{field}.config: no such file {}", full.display()));
    }
    let mut config = read(&full).map_err(|e| format!("{field}.config: {e}"))?;
    if let Some(steps) = spec.steps {
        set_steps(&mut config, steps).map_err(|e| format!("{field}.steps = {steps}: {e}"))?;
    }
    Ok(config)
}

/// Both networks resolve for the robot camera's images and the task's action dimension, and a
/// policy trained on labeled human data masks its images as the inverse model that labeled them.
fn check_networks(
    plan: &Plan,
    bc: &BcTrainConfig,
    task: &str,
    action_dim: usize,
) -> std::result::Result<(), String> {
    let camera = handoff_sim::camera_info(Embodiment::Robot);
    let image_size = [camera.height as usize, camera.width as usize];
    let fail = |what: &str, e: LearnError| format!("task {task}: {what}: {e}");
    plan.idm
        .resolve(image_size, action_dim)
        .map_err(|e| fail("idm", e))?;
    bc.resolve(image_size, action_dim)
        .map_err(|e| fail("bc", e))?;
    if let Some(cyclegan) = &plan.cyclegan {
        cyclegan
            .resolve(image_size, action_dim)
            .map_err(|e| fail("cyclegan", e))?;
    }
    for &m in &plan.methods {
        for &s in m.recipe().sources {
            let labeled_by = match s {
                Source::LabeledHuman(images) => Some(images),
                Source::TranslatedHuman => Some(Images::Unmasked),
                _ => None,
            };
            if let Some(images) = labeled_by {
                let (idm, bc) = (plan.idm_config(images).mask, method_bc_config(bc, m).mask);
                if idm != bc {
                    return Err(format!(
                        "method {}: the policy's mask {bc:?} differs from the mask {idm:?} of the inverse model that labels its human data",
                        m.key()
                    ));
                }
            }
        }
    }
    Ok(())
}
