//! Tasks and their variants as data: the TOML schema, its validation and the [`Catalog`].
//!
//! A task file declares the instruction, action space, horizon, success criterion, the range of
//! the initial end-effector placement and a list of variants (background and objects). Builtin
//! task files live in `configs/tasks/` and are embedded with `include_str!`; others load with
//! [`Catalog::load_file`], or [`Catalog::resolve`] where a task name or a file path may be given. Unknown fields are errors, and every value is range-checked, with the
//! file and the dotted field path in the message. Lengths are metres, angles degrees, colours
//! display RGB in [0, 1].
//!
//! ```toml
//! name = "cube_grasping"
//! instruction = "Grasp the red cube and lift it off the table."
//! action_space = "position"            # or "position_rotation"
//! horizon = 40                         # most control steps of a demonstration
//! control_hz = 5                       # optional: control steps per second (default 5; a
//!                                      # divisor of 100, so a step is whole 10 ms physics steps)
//!
//! [success]                            # or { kind = "reach", object, max_distance_m }, or
//!                                      # { kind = "transfer", object, min_lift_m,
//!                                      #   region = { x_m, y_m } } (carried over the region),
//!                                      # or { kind = "place", object, onto } (let go on top
//!                                      #   of another object: stacking, pick-and-place; with
//!                                      #   inside = true: dropped into it, an open box)
//! kind = "lift"
//! object = "red_cube"
//! min_lift_m = 0.05                    # rise of the object's centre above its rest height
//!
//! [start]                              # fingertip point of the end-effector
//! x_m = [-0.05, 0.05]
//! y_m = [-0.05, 0.05]
//! z_m = [0.20, 0.24]
//!
//! [[variants]]
//! name = "green_plate"                 # plain { color, grain } | floral { palette } | plate {...}
//! background = { kind = "plate", table_color = [0.9, 0.9, 0.88], color = [0.2, 0.62, 0.25],
//!                radius_m = 0.26, thickness_m = 0.012, center_m = [0.0, 0.0],
//!                grain = 0.08 }        # optional: brightness mottling of table and plate
//! objects = [                          # shape "box" or "cylinder"; density and friction optional
//!   { name = "red_cube", shape = "box", size_m = [0.05, 0.05, 0.05], color = [0.75, 0.07, 0.06],
//!     placement = { x_m = [-0.15, 0.15], y_m = [-0.15, 0.15] }, yaw_deg = [-45.0, 45.0] },
//! ]
//!
//! [[subtasks]]                         # optional: shorter tasks inside this one, judged in
//! name = "grasp"                       # every rollout and known to the catalog as tasks of
//! instruction = "Grasp the red cube."  # their own (`cube_grasping.grasp`): robot demos of
//! success = { kind = "lift", object = "red_cube", min_lift_m = 0.05 }  # task generalization
//! ```
//! (Real files keep each inline table on one line, as TOML 1.0 requires.) An object may also
//! say `relative_to = "<earlier object>"` (its placement is then an offset from that object's
//! start: objects a fixed distance apart) and `fixed = true` (a plate to put things on, a
//! wall), and may be a compound, `parts = [{ shape, size_m, color, offset_m }, ...]` instead of
//! one `shape`, `size_m` and `color` (a toy, an open box). A 6-DoF task may turn the wrist at
//! the start: `[start_rotation]` with `roll_deg`, `pitch_deg`, `yaw_deg` ranges.
use crate::error::{Result, SimError};
use crate::shape::Shape;
use handoff_core::ActionSpace;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The builtin task files: (name, TOML text).
const BUILTIN_TASKS: [(&str, &str); 6] = [
    (
        "reaching",
        include_str!("../../../configs/tasks/reaching.toml"),
    ),
    (
        "cube_grasping",
        include_str!("../../../configs/tasks/cube_grasping.toml"),
    ),
    (
        "plate_clearing",
        include_str!("../../../configs/tasks/plate_clearing.toml"),
    ),
    (
        "cube_stacking",
        include_str!("../../../configs/tasks/cube_stacking.toml"),
    ),
    (
        "cube_pick_and_place",
        include_str!("../../../configs/tasks/cube_pick_and_place.toml"),
    ),
    (
        "toy_packing",
        include_str!("../../../configs/tasks/toy_packing.toml"),
    ),
];

/// A closed interval `[min, max]`, in the unit its field name says.
pub type Interval = [f32; 2];

/// An RGB colour in linear [0, 1] units.
pub type Rgb = [f32; 3];

/// One task: what to do, how it is judged and the environments it comes in.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    /// Task name (for example `cube_grasping`).
    pub name: String,
    /// The instruction a person would be given.
    pub instruction: String,
    /// The action space of the task.
    pub action_space: ActionSpace,
    /// Maximum number of control steps of a demonstration.
    pub horizon: usize,
    /// Control steps per second: how often the policy acts and the camera records (the
    /// datasets' `fps`). Absent: [`crate::CONTROL_HZ`], the rate of every builtin task.
    #[serde(default = "default_control_hz")]
    pub control_hz: u32,
    /// How success is judged from privileged state.
    pub success: SuccessSpec,
    /// Where the end-effector (the point between the fingertips) starts.
    pub start: PlacementRange,
    /// How the wrist starts turned, for 6-DoF tasks (absent: upright, camera facing +x).
    #[serde(default)]
    pub start_rotation: Option<StartRotation>,
    /// The environment variants.
    pub variants: Vec<VariantSpec>,
    /// Shorter tasks inside this one, in the order they happen (a grasp before the stacking):
    /// each is judged on its own in every rollout of the full task, and the catalog also knows
    /// each as a task of its own, `<task>.<subtask>` (robot demos that only grasp).
    #[serde(default)]
    pub subtasks: Vec<SubtaskSpec>,
}

/// A shorter task inside a task: the same scene and start, another instruction and criterion.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubtaskSpec {
    /// Subtask name (for example `grasp`), unique in the task.
    pub name: String,
    /// The instruction a person would be given for this part alone.
    pub instruction: String,
    /// How this part's success is judged.
    pub success: SuccessSpec,
}

/// The ranges of the wrist's starting rotation, in degrees (extrinsic roll about x, pitch
/// about y, yaw about z, applied in that order), for 6-DoF tasks.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartRotation {
    /// Roll about the world x axis, degrees.
    #[serde(default)]
    pub roll_deg: Interval,
    /// Pitch about the world y axis, degrees (positive tilts the camera down).
    #[serde(default)]
    pub pitch_deg: Interval,
    /// Yaw about the world z axis, degrees.
    #[serde(default)]
    pub yaw_deg: Interval,
}

/// The control rate of a task file that names none.
fn default_control_hz() -> u32 {
    crate::CONTROL_HZ as u32
}

/// What separates a task's name from a subtask's in the catalog (`cube_stacking.grasp`).
pub const SUBTASK_SEPARATOR: char = '.';

/// How a task's success is judged from privileged state.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SuccessSpec {
    /// The fingertip point comes within `max_distance_m` of the object's surface.
    Reach {
        /// The object to reach (an object name of every variant).
        object: String,
        /// Largest fingertip-to-surface distance that counts, in metres.
        max_distance_m: f32,
    },
    /// The object's centre rises `min_lift_m` above where it rested at the start.
    Lift {
        /// The object to lift (an object name of every variant).
        object: String,
        /// Smallest rise that counts, in metres.
        min_lift_m: f32,
    },
    /// The object is carried, lifted at least `min_lift_m`, until its centre is over `region`
    /// (plate clearing: off the plate, to its right).
    Transfer {
        /// The object to carry (an object name of every variant).
        object: String,
        /// Smallest rise above its rest height while carried, in metres.
        min_lift_m: f32,
        /// Where its centre (x, y) must arrive, in metres (world frame; `z_m` is not allowed).
        region: PlacementRange,
    },
    /// The object is put down on another and let go (cube stacking, pick-and-place): the
    /// gripper open, the object's bottom within 1 cm of `onto`'s top and its centre over
    /// `onto`'s top face.
    Place {
        /// The object to carry (an object name of every variant).
        object: String,
        /// The object to put it on (another object name of every variant; a plate to place
        /// things on is a `fixed` object).
        onto: String,
        /// Into `onto` instead (an open box): let go with its centre over `onto`'s footprint
        /// and below its rim, dropped in from just above the rim.
        #[serde(default)]
        inside: bool,
    },
}

impl SuccessSpec {
    /// The object the criterion is about.
    pub fn object(&self) -> &str {
        match self {
            SuccessSpec::Reach { object, .. }
            | SuccessSpec::Lift { object, .. }
            | SuccessSpec::Transfer { object, .. }
            | SuccessSpec::Place { object, .. } => object,
        }
    }

    /// Every object the criterion names: the object, and for `place` the one it goes onto.
    pub fn objects(&self) -> Vec<&str> {
        match self {
            SuccessSpec::Place { object, onto, .. } => vec![object, onto],
            other => vec![other.object()],
        }
    }

    /// Where a transfer must bring the object, for the `transfer` criterion.
    pub fn region(&self) -> Option<&PlacementRange> {
        match self {
            SuccessSpec::Transfer { region, .. } => Some(region),
            SuccessSpec::Reach { .. } | SuccessSpec::Lift { .. } | SuccessSpec::Place { .. } => {
                None
            }
        }
    }

    fn validate(&self) -> std::result::Result<(), FieldError> {
        let (field, value, lo, hi) = match self {
            SuccessSpec::Reach { max_distance_m, .. } => {
                ("success.max_distance_m", *max_distance_m, 0.001, 0.2)
            }
            SuccessSpec::Lift { min_lift_m, .. } => {
                ("success.min_lift_m", *min_lift_m, 0.005, 0.25)
            }
            SuccessSpec::Transfer {
                min_lift_m, region, ..
            } => {
                validate_range("success.region.x_m", region.x_m, -0.38, 0.38)?;
                validate_range("success.region.y_m", region.y_m, -0.38, 0.38)?;
                if region.z_m.is_some() {
                    return Err((
                        "success.region.z_m".into(),
                        "is not allowed: a region is an area of the table (x_m, y_m)".into(),
                    ));
                }
                ("success.min_lift_m", *min_lift_m, 0.005, 0.25)
            }
            SuccessSpec::Place { object, onto, .. } if object == onto => {
                return Err((
                    "success.onto".into(),
                    format!("must name another object than `object` (both are `{object}`)"),
                ));
            }
            SuccessSpec::Place { .. } => return Ok(()),
        };
        if !(lo..=hi).contains(&value) {
            return Err((
                field.into(),
                format!("must be in [{lo}, {hi}], got {value}"),
            ));
        }
        Ok(())
    }
}

/// A box-shaped range of positions on or above the table, in metres (world frame: x forward,
/// y left, z up, table top at z = 0).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlacementRange {
    /// Range of x, in metres.
    pub x_m: Interval,
    /// Range of y, in metres.
    pub y_m: Interval,
    /// Range of z, in metres (for the end-effector: the fingertip height above the table).
    #[serde(default)]
    pub z_m: Option<Interval>,
}

/// One environment variant of a task.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantSpec {
    /// Variant name (for example `rainbow_floral`).
    pub name: String,
    /// What the table looks like.
    pub background: Background,
    /// The movable objects.
    pub objects: Vec<ObjectSpec>,
}

/// The fixed round plate of a [`Background::Plate`], in metres (world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plate {
    /// The plate colour.
    pub color: Rgb,
    /// The plate's brightness variation (as the `grain` of a plain table).
    pub grain: f32,
    /// Plate radius, metres.
    pub radius_m: f32,
    /// Plate thickness, metres.
    pub thickness_m: f32,
    /// Plate centre (x, y) on the table, metres.
    pub center_m: [f32; 2],
}

impl Plate {
    /// The plate's geometry: a flat upright cylinder, centred half its thickness above the table.
    pub fn shape(&self) -> Shape {
        Shape::Cylinder {
            radius_m: self.radius_m,
            half_height_m: 0.5 * self.thickness_m,
        }
    }

    /// Whether table point (x, y) lies on the plate (its rim included).
    fn covers(&self, x_m: f32, y_m: f32) -> bool {
        (x_m - self.center_m[0]).hypot(y_m - self.center_m[1]) <= self.radius_m
    }
}

impl Background {
    /// The plate on the table, if this background has one.
    pub fn plate(&self) -> Option<Plate> {
        match *self {
            Background::Plate {
                color,
                grain,
                radius_m,
                thickness_m,
                center_m,
                ..
            } => Some(Plate {
                color,
                grain,
                radius_m,
                thickness_m,
                center_m,
            }),
            Background::Plain { .. } | Background::Floral { .. } => None,
        }
    }

    /// Height of the support under the objects' starting area (a plate's top, or the table at
    /// 0), metres.
    pub fn support_height_m(&self) -> f32 {
        self.plate().map_or(0.0, |p| p.thickness_m)
    }

    /// Height of the support surface at table point (x, y): the plate's top on the plate, the
    /// table (0) elsewhere, metres.
    pub fn support_height_at_m(&self, x_m: f32, y_m: f32) -> f32 {
        match self.plate() {
            Some(plate) if plate.covers(x_m, y_m) => plate.thickness_m,
            Some(_) | None => 0.0,
        }
    }

    fn validate(&self) -> std::result::Result<(), FieldError> {
        match self {
            Background::Plain { color, grain } => {
                validate_color("background.color", *color)?;
                validate_value("background.grain", *grain, 0.0, MAX_GRAIN)
            }
            Background::Floral { .. } => Ok(()),
            Background::Plate {
                table_color,
                color,
                grain,
                radius_m,
                thickness_m,
                center_m,
            } => {
                validate_color("background.table_color", *table_color)?;
                validate_color("background.color", *color)?;
                validate_value("background.grain", *grain, 0.0, MAX_GRAIN)?;
                validate_value("background.radius_m", *radius_m, 0.03, 0.4)?;
                validate_value("background.thickness_m", *thickness_m, 0.002, 0.05)?;
                validate_value("background.center_m[0]", center_m[0], -0.3, 0.3)?;
                validate_value("background.center_m[1]", center_m[1], -0.3, 0.3)
            }
        }
    }
}

/// The table's appearance.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Background {
    /// A plain table of one colour.
    Plain {
        /// The table colour.
        color: Rgb,
        /// How far the surface's brightness strays from `color`, as a fraction (0 = perfectly
        /// uniform, 0.08 = within ±8 %): a faint static mottling at 1-4 cm, as real table tops
        /// and plates have. A perfectly uniform surface shows nothing that moves where no object
        /// is in view, so an inverse model cannot tell motion there. Default 0.
        #[serde(default)]
        grain: f32,
    },
    /// A floral printed cloth.
    Floral {
        /// Which colours the flowers come in.
        palette: FloralPalette,
    },
    /// A plain table with a round plate (fixed) centred under the objects' range.
    Plate {
        /// The table colour around the plate.
        table_color: Rgb,
        /// The plate colour.
        color: Rgb,
        /// Brightness variation of both the table and the plate (as for a plain table).
        #[serde(default)]
        grain: f32,
        /// Plate radius, in metres.
        radius_m: f32,
        /// Plate thickness, in metres.
        thickness_m: f32,
        /// Plate centre (x, y) on the table, in metres.
        center_m: [f32; 2],
    },
}

/// The colour schemes of the floral cloths.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FloralPalette {
    /// Flowers of every hue on a cream cloth.
    Rainbow,
    /// Green and yellow-green flowers on a pale green cloth.
    Green,
    /// Blue and violet flowers on a pale blue cloth.
    Blue,
}

/// One movable object. In task files its geometry is spelled `shape = "box"` or
/// `shape = "cylinder"` plus `size_m`, the full size (x, y, z) in metres (a cylinder's x and y
/// sizes are its diameter and must match), and `color`; parsing turns them into one [`Shape`].
/// A compound object (a toy, an open box) lists `parts` instead, each with its own shape, size,
/// colour and `offset_m` from the object's origin; the object's frame is then centred on the
/// parts' bounding box.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(try_from = "ObjectFile")]
pub struct ObjectSpec {
    /// Object name, unique in the variant (the success criterion refers to it).
    pub name: String,
    /// The object's geometry, centred on the object's origin: its one shape, or the bounding
    /// box of its parts (what placement, reaching and placing go by).
    pub shape: Shape,
    /// The object's colour (a compound object's first part's).
    pub color: Rgb,
    /// The solids the object is made of (one, the `shape` itself, for a simple object): what
    /// the physics collides and the renderer draws.
    pub parts: Vec<ObjectPart>,
    /// Density, in kg/m³ (wood ≈ 600, foam sponge ≈ 80).
    pub density_kg_m3: f32,
    /// Friction coefficient.
    pub friction: f32,
    /// Where the object's centre may start (z is ignored: objects start resting on their support).
    pub placement: PlacementRange,
    /// Interval of the initial yaw, in degrees.
    pub yaw_deg: Interval,
    /// The highest above its bottom that a hand can pinch it, metres (a folded towel or a
    /// sponge only low down); `None`: wherever the demonstrator's habit says.
    pub max_grip_height_m: Option<f32>,
    /// The earlier object of the variant whose starting centre `placement` is relative to
    /// (objects that start a fixed distance apart: the blue cube beside the red one); `None`:
    /// `placement` is in table coordinates.
    pub relative_to: Option<String>,
    /// Fixed to the table (a plate to put things on): never moves, never grasped.
    pub fixed: bool,
}

/// One solid of an object, in the object's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectPart {
    /// The part's geometry, centred on its own origin.
    pub shape: Shape,
    /// Where the part's origin sits in the object's frame, metres.
    pub offset_m: [f32; 3],
    /// The part's colour.
    pub color: Rgb,
}

/// An object part as a task file spells it.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PartFile {
    shape: ShapeName,
    size_m: [f32; 3],
    color: Rgb,
    #[serde(default)]
    offset_m: [f32; 3],
}

/// An object as a task file spells it.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ObjectFile {
    name: String,
    #[serde(default)]
    shape: Option<ShapeName>,
    #[serde(default)]
    size_m: Option<[f32; 3]>,
    #[serde(default)]
    color: Option<Rgb>,
    #[serde(default)]
    parts: Option<Vec<PartFile>>,
    #[serde(default = "default_density")]
    density_kg_m3: f32,
    #[serde(default = "default_friction")]
    friction: f32,
    placement: PlacementRange,
    #[serde(default)]
    yaw_deg: Interval,
    #[serde(default)]
    max_grip_height_m: Option<f32>,
    #[serde(default)]
    relative_to: Option<String>,
    #[serde(default)]
    fixed: bool,
}

/// How a task file names an object's [`Shape`] (the file-format edge only).
#[derive(Clone, Copy, Deserialize)]
#[serde(rename_all = "snake_case")]
enum ShapeName {
    Box,
    Cylinder,
}

/// The [`Shape`] a task file's `shape` and `size_m` spell.
fn shape_of(name: ShapeName, size_m: [f32; 3], object: &str) -> std::result::Result<Shape, String> {
    let [x, y, z] = size_m;
    match name {
        ShapeName::Box => Ok(Shape::Box {
            half_extents_m: size_m.map(|s| s * 0.5),
        }),
        ShapeName::Cylinder if (x - y).abs() > 1e-6 => Err(format!(
            "object `{object}`: field `size_m`: a cylinder needs equal x and y sizes (its diameter), got {size_m:?}"
        )),
        ShapeName::Cylinder => Ok(Shape::Cylinder {
            radius_m: x * 0.5,
            half_height_m: z * 0.5,
        }),
    }
}

/// The object's parts, re-centred on their bounding box, and that box.
fn compound(
    parts: Vec<PartFile>,
    object: &str,
) -> std::result::Result<(Vec<ObjectPart>, Shape), String> {
    if parts.is_empty() || parts.len() > 12 {
        return Err(format!(
            "object `{object}`: field `parts`: needs 1 to 12 parts, got {}",
            parts.len()
        ));
    }
    let mut solids = parts
        .into_iter()
        .map(|p| {
            Ok(ObjectPart {
                shape: shape_of(p.shape, p.size_m, object)?,
                offset_m: p.offset_m,
                color: p.color,
            })
        })
        .collect::<std::result::Result<Vec<_>, String>>()?;
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for part in &solids {
        let half = part.shape.half_extents().to_array();
        for axis in 0..3 {
            lo[axis] = lo[axis].min(part.offset_m[axis] - half[axis]);
            hi[axis] = hi[axis].max(part.offset_m[axis] + half[axis]);
        }
    }
    let center: [f32; 3] = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]));
    for part in &mut solids {
        part.offset_m = std::array::from_fn(|a| part.offset_m[a] - center[a]);
    }
    let half_extents_m = std::array::from_fn(|a| 0.5 * (hi[a] - lo[a]));
    Ok((solids, Shape::Box { half_extents_m }))
}

impl TryFrom<ObjectFile> for ObjectSpec {
    type Error = String;

    fn try_from(file: ObjectFile) -> std::result::Result<ObjectSpec, String> {
        let name = file.name;
        let (parts, shape, color) = match (file.parts, file.shape, file.size_m, file.color) {
            (Some(parts), None, None, None) => {
                let (parts, bounds) = compound(parts, &name)?;
                let color = parts[0].color;
                (parts, bounds, color)
            }
            (None, Some(shape), Some(size_m), Some(color)) => {
                let shape = shape_of(shape, size_m, &name)?;
                let part = ObjectPart {
                    shape,
                    offset_m: [0.0; 3],
                    color,
                };
                (vec![part], shape, color)
            }
            _ => {
                return Err(format!(
                    "object `{name}`: give either `shape`, `size_m` and `color`, or `parts`"
                ))
            }
        };
        Ok(ObjectSpec {
            name,
            shape,
            color,
            parts,
            density_kg_m3: file.density_kg_m3,
            friction: file.friction,
            placement: file.placement,
            yaw_deg: file.yaw_deg,
            max_grip_height_m: file.max_grip_height_m,
            relative_to: file.relative_to,
            fixed: file.fixed,
        })
    }
}

fn default_density() -> f32 {
    600.0
}

fn default_friction() -> f32 {
    0.9
}

impl TaskSpec {
    /// Parses and validates a task from TOML text; `path` names the source in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<TaskSpec> {
        let spec: TaskSpec = toml::from_str(text).map_err(|e| SimError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        spec.validate(path)?;
        Ok(spec)
    }

    /// Reads, parses and validates a task file.
    pub fn from_file(path: &Path) -> Result<TaskSpec> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        TaskSpec::from_toml_str(&text, path)
    }

    /// The variant called `name`.
    pub fn variant(&self, name: &str) -> Result<&VariantSpec> {
        self.variants
            .iter()
            .find(|v| v.name == name)
            .ok_or_else(|| SimError::UnknownVariant {
                task: self.name.clone(),
                variant: name.to_string(),
                known: self.variant_names().join(", "),
            })
    }

    /// The time between two control steps, seconds.
    pub fn control_period_s(&self) -> f32 {
        1.0 / self.control_hz as f32
    }

    /// The variant names, in file order.
    pub fn variant_names(&self) -> Vec<&str> {
        self.variants.iter().map(|v| v.name.as_str()).collect()
    }

    fn validate(&self, path: &Path) -> Result<()> {
        let bad = |field: String, reason: String| SimError::Invalid {
            path: path.to_path_buf(),
            field,
            reason,
        };
        if self.name.trim().is_empty() {
            return Err(bad("name".into(), "must not be empty".into()));
        }
        if self.name.contains(SUBTASK_SEPARATOR) {
            return Err(bad(
                "name".into(),
                format!("must not contain `{SUBTASK_SEPARATOR}` (it separates subtask names)"),
            ));
        }
        if self.horizon == 0 || self.horizon > 10_000 {
            return Err(bad(
                "horizon".into(),
                format!("must be in 1..=10000, got {}", self.horizon),
            ));
        }
        let steps_per_second = (1.0 / crate::PHYSICS_DT_S).round() as u32;
        if steps_per_second.checked_rem(self.control_hz) != Some(0) {
            let rates: Vec<String> = (1..=steps_per_second)
                .filter(|&r| steps_per_second.checked_rem(r) == Some(0))
                .map(|r| r.to_string())
                .collect();
            return Err(bad(
                "control_hz".into(),
                format!(
                    "must divide {steps_per_second}, so that a control step is a whole number of \
                     {} ms physics steps ({}), got {}",
                    (crate::PHYSICS_DT_S * 1e3).round(),
                    rates.join(", "),
                    self.control_hz
                ),
            ));
        }
        self.success.validate().map_err(|(f, r)| bad(f, r))?;
        self.validate_subtasks().map_err(|(f, r)| bad(f, r))?;
        validate_range("start.x_m", self.start.x_m, -0.35, 0.35).map_err(|(f, r)| bad(f, r))?;
        validate_range("start.y_m", self.start.y_m, -0.35, 0.35).map_err(|(f, r)| bad(f, r))?;
        let z = self.start.z_m.ok_or_else(|| {
            bad(
                "start.z_m".into(),
                "is required for the end-effector".into(),
            )
        })?;
        validate_range("start.z_m", z, 0.02, 0.35).map_err(|(f, r)| bad(f, r))?;
        if let Some(r) = &self.start_rotation {
            if self.action_space != ActionSpace::PositionRotation {
                return Err(bad(
                    "start_rotation".into(),
                    "needs action_space = \"position_rotation\" (a 3-DoF wrist never turns)".into(),
                ));
            }
            for (field, range) in [
                ("roll_deg", r.roll_deg),
                ("pitch_deg", r.pitch_deg),
                ("yaw_deg", r.yaw_deg),
            ] {
                validate_range(&format!("start_rotation.{field}"), range, -90.0, 90.0)
                    .map_err(|(f, r)| bad(f, r))?;
            }
        }
        if self.variants.is_empty() {
            return Err(bad(
                "variants".into(),
                "at least one variant is needed".into(),
            ));
        }
        for (i, variant) in self.variants.iter().enumerate() {
            if self.variants[..i].iter().any(|v| v.name == variant.name) {
                return Err(bad(
                    format!("variants[{i}].name"),
                    format!("duplicate variant `{}`", variant.name),
                ));
            }
            variant
                .validate(i, &self.criteria())
                .map_err(|(f, r)| bad(f, r))?;
        }
        Ok(())
    }

    /// The task's criterion and its subtasks' criteria.
    fn criteria(&self) -> Vec<&SuccessSpec> {
        std::iter::once(&self.success)
            .chain(self.subtasks.iter().map(|s| &s.success))
            .collect()
    }

    fn validate_subtasks(&self) -> std::result::Result<(), FieldError> {
        for (i, sub) in self.subtasks.iter().enumerate() {
            let at = |f: &str| format!("subtasks[{i}].{f}");
            if sub.name.trim().is_empty() || sub.name.contains(SUBTASK_SEPARATOR) {
                return Err((
                    at("name"),
                    format!("must be a non-empty name without `{SUBTASK_SEPARATOR}`"),
                ));
            }
            if self.subtasks[..i].iter().any(|s| s.name == sub.name) {
                return Err((at("name"), format!("duplicate subtask `{}`", sub.name)));
            }
            sub.success
                .validate()
                .map_err(|(f, r)| (format!("subtasks[{i}].{f}"), r))?;
        }
        Ok(())
    }

    /// The task's subtask `name` as a task of its own: the same scene, start and horizon, the
    /// subtask's instruction and criterion, named `<task>.<subtask>`.
    pub fn subtask(&self, name: &str) -> Option<TaskSpec> {
        let sub = self.subtasks.iter().find(|s| s.name == name)?;
        Some(TaskSpec {
            name: format!("{}{SUBTASK_SEPARATOR}{}", self.name, sub.name),
            instruction: sub.instruction.clone(),
            success: sub.success.clone(),
            subtasks: vec![],
            ..self.clone()
        })
    }

    /// The subtask names, in file order.
    pub fn subtask_names(&self) -> Vec<&str> {
        self.subtasks.iter().map(|s| s.name.as_str()).collect()
    }
}

type FieldError = (String, String);

impl VariantSpec {
    fn validate(&self, i: usize, criteria: &[&SuccessSpec]) -> std::result::Result<(), FieldError> {
        let at = |f: &str| format!("variants[{i}].{f}");
        if self.name.trim().is_empty() {
            return Err((at("name"), "must not be empty".into()));
        }
        self.background.validate().map_err(|(f, r)| (at(&f), r))?;
        if self.objects.is_empty() || self.objects.len() > 8 {
            return Err((
                at("objects"),
                format!("needs 1 to 8 objects, got {}", self.objects.len()),
            ));
        }
        for (j, object) in self.objects.iter().enumerate() {
            if self.objects[..j].iter().any(|o| o.name == object.name) {
                return Err((
                    at(&format!("objects[{j}].name")),
                    format!("duplicate object `{}`", object.name),
                ));
            }
            object
                .validate()
                .map_err(|(f, r)| (at(&format!("objects[{j}].{f}")), r))?;
            if let Some(base) = &object.relative_to {
                if !self.objects[..j].iter().any(|o| o.name == *base) {
                    return Err((
                        at(&format!("objects[{j}].relative_to")),
                        format!("`{base}` is not an object listed before `{}`", object.name),
                    ));
                }
            }
        }
        let names: Vec<&str> = self.objects.iter().map(|o| o.name.as_str()).collect();
        for criterion in criteria {
            for name in criterion.objects() {
                if !names.contains(&name) {
                    return Err((
                        at("objects"),
                        format!(
                            "the success object `{name}` is missing (objects: {})",
                            names.join(", ")
                        ),
                    ));
                }
            }
            let carried = criterion.object();
            if self.objects.iter().any(|o| o.name == carried && o.fixed) {
                return Err((
                    at("objects"),
                    format!("the success object `{carried}` is fixed: it cannot be moved"),
                ));
            }
        }
        Ok(())
    }
}

impl ObjectSpec {
    fn validate(&self) -> std::result::Result<(), FieldError> {
        if self.name.trim().is_empty() {
            return Err(("name".into(), "must not be empty".into()));
        }
        for (axis, size) in self.shape.size_m().iter().enumerate() {
            if !(0.005..=0.3).contains(size) {
                return Err((
                    format!("size_m[{axis}]"),
                    format!("must be in [0.005, 0.3] m, got {size}"),
                ));
            }
        }
        validate_color("color", self.color)?;
        for (i, part) in self.parts.iter().enumerate() {
            for (axis, size) in part.shape.size_m().iter().enumerate() {
                if !(0.002..=0.3).contains(size) {
                    return Err((
                        format!("parts[{i}].size_m[{axis}]"),
                        format!("must be in [0.002, 0.3] m, got {size}"),
                    ));
                }
            }
            validate_color(&format!("parts[{i}].color"), part.color)?;
        }
        if !(10.0..=20_000.0).contains(&self.density_kg_m3) {
            return Err((
                "density_kg_m3".into(),
                format!("must be in [10, 20000], got {}", self.density_kg_m3),
            ));
        }
        if !(0.0..=3.0).contains(&self.friction) {
            return Err((
                "friction".into(),
                format!("must be in [0, 3], got {}", self.friction),
            ));
        }
        validate_range("placement.x_m", self.placement.x_m, -0.35, 0.35)?;
        validate_range("placement.y_m", self.placement.y_m, -0.35, 0.35)?;
        validate_range("yaw_deg", self.yaw_deg, -180.0, 180.0)?;
        match self.max_grip_height_m {
            Some(h) => validate_value(
                "max_grip_height_m",
                h,
                0.002,
                2.0 * self.shape.half_extents()[2],
            ),
            None => Ok(()),
        }
    }
}

/// One number (a size, a point's coordinate) inside `[lo, hi]`.
/// The largest brightness variation (`grain`) a plain table or plate may have.
const MAX_GRAIN: f32 = 0.5;

fn validate_value(
    field: &str,
    value: f32,
    lo: f32,
    hi: f32,
) -> std::result::Result<(), FieldError> {
    if !(value.is_finite() && (lo..=hi).contains(&value)) {
        return Err((
            field.into(),
            format!("must be in [{lo}, {hi}], got {value}"),
        ));
    }
    Ok(())
}

fn validate_range(
    field: &str,
    range: Interval,
    lo: f32,
    hi: f32,
) -> std::result::Result<(), FieldError> {
    let [a, b] = range;
    if !(a.is_finite() && b.is_finite()) || a > b || a < lo || b > hi {
        return Err((
            field.into(),
            format!("must be an ordered range inside [{lo}, {hi}], got [{a}, {b}]"),
        ));
    }
    Ok(())
}

fn validate_color(field: &str, color: Rgb) -> std::result::Result<(), FieldError> {
    if color.iter().any(|c| !(0.0..=1.0).contains(c)) {
        return Err((
            field.into(),
            format!("components must be in [0, 1], got {color:?}"),
        ));
    }
    Ok(())
}

/// Whether a task argument is a file path rather than a task name.
pub fn is_task_file(task: &str) -> bool {
    task.ends_with(".toml") || task.contains(std::path::MAIN_SEPARATOR) || task.contains('/')
}

/// The tasks the simulator knows: the builtins, plus any loaded from files.
#[derive(Clone, Debug)]
pub struct Catalog {
    tasks: Vec<TaskSpec>,
    /// The TOML text of each task loaded from a file, by task name.
    file_texts: Vec<(String, String)>,
}

impl Catalog {
    /// The builtin tasks (`reaching`, `cube_grasping`, `plate_clearing`, `cube_stacking`,
    /// `cube_pick_and_place`) and their subtasks.
    pub fn builtin() -> Result<Catalog> {
        let tasks = BUILTIN_TASKS
            .iter()
            .map(|(name, text)| {
                TaskSpec::from_toml_str(text, &PathBuf::from(format!("builtin:{name}.toml")))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Catalog {
            tasks: tasks.iter().flat_map(with_subtasks).collect(),
            file_texts: Vec::new(),
        })
    }

    /// Adds (or replaces, by name) a task read from `path`; returns its name.
    pub fn load_file(&mut self, path: &Path) -> Result<String> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let spec = TaskSpec::from_toml_str(&text, path)?;
        let name = spec.name.clone();
        self.tasks.retain(|t| parent_name(&t.name) != name);
        self.tasks.extend(with_subtasks(&spec));
        self.file_texts.retain(|(n, _)| *n != name);
        self.file_texts.push((name.clone(), text));
        Ok(name)
    }

    /// The TOML text of a task loaded from a file; `None` for a builtin task, whose text is
    /// compiled in and covered by [`crate::SIM_REVISION`] (a test pins the builtin texts to the
    /// revision). Cached experiment stages key on it.
    pub fn file_text(&self, name: &str) -> Option<&str> {
        self.file_texts
            .iter()
            .find(|(n, _)| n == parent_name(name))
            .map(|(_, text)| text.as_str())
    }

    /// What a `--task` argument or a spec's `task` names: a task file (a path ending in `.toml`,
    /// relative to `base`), which is loaded, or a known task's name. Returns the task's name.
    pub fn resolve(&mut self, task: &str, base: &Path) -> Result<String> {
        if is_task_file(task) {
            return self.load_file(&base.join(task));
        }
        self.task(task).map(|t| t.name.clone())
    }

    /// The task called `name`.
    pub fn task(&self, name: &str) -> Result<&TaskSpec> {
        self.tasks
            .iter()
            .find(|t| t.name == name)
            .ok_or_else(|| SimError::UnknownTask {
                name: name.to_string(),
                known: self.names().join(", "),
            })
    }

    /// The task names, in load order.
    pub fn names(&self) -> Vec<&str> {
        self.tasks.iter().map(|t| t.name.as_str()).collect()
    }
}

/// A task and each of its subtasks as tasks of their own (`<task>.<subtask>`).
fn with_subtasks(spec: &TaskSpec) -> Vec<TaskSpec> {
    std::iter::once(spec.clone())
        .chain(spec.subtasks.iter().filter_map(|s| spec.subtask(&s.name)))
        .collect()
}

/// The task a catalog name belongs to: `cube_stacking` for `cube_stacking.grasp`.
fn parent_name(name: &str) -> &str {
    name.split(SUBTASK_SEPARATOR).next().unwrap_or(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_tasks_parse_with_the_paper_variants() {
        let catalog = Catalog::builtin().unwrap();
        assert_eq!(
            catalog.names(),
            vec![
                "reaching",
                "cube_grasping",
                "plate_clearing",
                "plate_clearing.grasp",
                "cube_stacking",
                "cube_stacking.grasp",
                "cube_pick_and_place",
                "cube_pick_and_place.grasp",
                "toy_packing",
                "toy_packing.grasp"
            ]
        );
        let reaching = catalog.task("reaching").unwrap();
        assert_eq!(
            reaching.variant_names(),
            vec![
                "no_distractors",
                "blue_cube",
                "green_sponge",
                "both_distractors"
            ]
        );
        let grasping = catalog.task("cube_grasping").unwrap();
        assert_eq!(grasping.variants.len(), 7);
        // Toy packing: the paper's twelve evaluation toys and six more seen only in play.
        let toys = catalog.task("toy_packing").unwrap();
        assert_eq!(toys.variants.len(), 18);
        assert_eq!(toys.action_space, ActionSpace::PositionRotation);
        assert!(toys
            .variants
            .iter()
            .all(|v| v.objects.iter().any(|o| o.parts.len() > 1)));
    }

    #[test]
    fn unknown_task_and_variant_list_the_known_ones() {
        let catalog = Catalog::builtin().unwrap();
        let err = catalog.task("juggling").unwrap_err().to_string();
        assert!(
            err.contains("juggling") && err.contains("cube_grasping"),
            "{err}"
        );
        let err = catalog
            .task("reaching")
            .unwrap()
            .variant("purple")
            .unwrap_err()
            .to_string();
        assert!(err.contains("purple") && err.contains("blue_cube"), "{err}");
    }

    #[test]
    fn subtasks_are_tasks_of_their_own_in_the_same_scene() {
        let catalog = Catalog::builtin().unwrap();
        let stacking = catalog.task("cube_stacking").unwrap();
        assert_eq!(stacking.subtask_names(), ["grasp"]);
        let grasp = catalog.task("cube_stacking.grasp").unwrap();
        assert_eq!(grasp.name, "cube_stacking.grasp");
        assert!(matches!(grasp.success, SuccessSpec::Lift { .. }));
        assert!(grasp.subtasks.is_empty());
        assert_eq!(
            (&grasp.variants, &grasp.start, grasp.horizon),
            (&stacking.variants, &stacking.start, stacking.horizon)
        );
        assert!(stacking.subtask("lift").is_none());
        // A task loaded from a file brings its subtasks, and its text keys them too.
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("stack.toml");
        let text = BUILTIN_TASKS[3].1.replacen("cube_stacking", "my_stack", 1);
        std::fs::write(&path, &text).unwrap();
        let mut catalog = catalog;
        assert_eq!(catalog.load_file(&path).unwrap(), "my_stack");
        assert!(catalog.task("my_stack.grasp").is_ok());
        assert_eq!(catalog.file_text("my_stack.grasp"), Some(text.as_str()));
        assert_eq!(catalog.file_text("cube_stacking.grasp"), None);
    }

    #[test]
    fn compound_objects_centre_their_parts_on_the_bounding_box() {
        let toy = r#"{ name = "red_cube", parts = [
            { shape = "box", size_m = [0.04, 0.03, 0.04], color = [0.1, 0.1, 0.1] },
            { shape = "cylinder", size_m = [0.03, 0.03, 0.02], color = [0.9, 0.8, 0.7], offset_m = [0.0, 0.0, 0.03] },
          ], placement = { x_m = [-0.1, 0.1], y_m = [-0.1, 0.1] } },"#
            .replace('\n', " ");
        let text = BUILTIN_TASKS[1].1.replacen(
            "{ name = \"red_cube\", shape = \"box\", size_m = [0.05, 0.05, 0.05], color = [0.75, 0.07, 0.06], placement = { x_m = [-0.15, 0.15], y_m = [-0.15, 0.15] }, yaw_deg = [-45.0, 45.0] },",
            &toy,
            1,
        );
        let task = TaskSpec::from_toml_str(&text, Path::new("toy.toml")).unwrap();
        let object = &task.variants[0].objects[0];
        assert_eq!(object.parts.len(), 2);
        // z runs from -0.02 (the body's bottom) to 0.04 (the head's top): centre 0.01.
        let half = object.shape.half_extents().to_array();
        assert!(
            (half[2] - 0.03).abs() < 1e-6 && (half[0] - 0.02).abs() < 1e-6,
            "{half:?}"
        );
        assert!((object.parts[0].offset_m[2] + 0.01).abs() < 1e-6);
        assert!((object.parts[1].offset_m[2] - 0.02).abs() < 1e-6);
        assert_eq!(object.color, [0.1, 0.1, 0.1]);
        let both = text.replacen("parts = [", "color = [0.0, 0.0, 0.0], parts = [", 1);
        let err = TaskSpec::from_toml_str(&both, Path::new("both.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("either") && err.contains("parts"), "{err}");
        let empty = text.replacen(
            "size_m = [0.03, 0.03, 0.02]",
            "size_m = [0.03, 0.03, 0.0005]",
            1,
        );
        let err = TaskSpec::from_toml_str(&empty, Path::new("thin.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("parts[1].size_m[2]"), "{err}");
        // The simulator builds it: it rests on its bottom and shows both colours.
        let mut env = crate::SimEnv::new(&task, "white", handoff_core::Embodiment::Robot).unwrap();
        use handoff_core::Env;
        env.reset(0).unwrap();
        let state = env.state();
        assert!(
            (state.objects[0].position_m[2] - 0.03).abs() < 2e-3,
            "{state:?}"
        );
    }

    #[test]
    fn place_relative_and_fixed_objects_are_checked() {
        let stacking = BUILTIN_TASKS[3].1;
        let check = |text: String, needle: &str| {
            let err = TaskSpec::from_toml_str(&text, Path::new("t.toml"))
                .unwrap_err()
                .to_string();
            assert!(err.contains("t.toml") && err.contains(needle), "{err}");
        };
        check(
            stacking.replacen("onto = \"blue_cube\"", "onto = \"red_cube\"", 1),
            "success.onto",
        );
        check(
            stacking.replacen("onto = \"blue_cube\"", "onto = \"green_cube\"", 1),
            "green_cube",
        );
        check(
            stacking.replacen(
                "relative_to = \"red_cube\"",
                "relative_to = \"blue_cube\"",
                1,
            ),
            "objects[1].relative_to",
        );
        check(
            stacking.replacen(
                "object = \"red_cube\", min_lift_m",
                "object = \"cube\", min_lift_m",
                1,
            ),
            "`cube` is missing",
        );
        check(
            stacking.replacen("name = \"grasp\"", "name = \"grasp.it\"", 1),
            "subtasks[0].name",
        );
        check(
            stacking.replacen(
                "[0.75, 0.07, 0.06],",
                "[0.75, 0.07, 0.06], fixed = true,",
                1,
            ),
            "is fixed",
        );
        check(
            stacking.replacen("cube_stacking", "cube.stacking", 1),
            "name",
        );
    }

    /// Absent, the control rate is 5 Hz; a rate whose period is no whole number of physics
    /// steps is refused, naming the field and the rates that are.
    #[test]
    fn the_control_rate_is_five_hz_unless_the_file_sets_a_whole_number_of_physics_steps() {
        let text = BUILTIN_TASKS[1].1;
        let parse = |t: &str| TaskSpec::from_toml_str(t, Path::new("t.toml"));
        assert_eq!(parse(text).unwrap().control_hz, 5);
        let with =
            |hz: &str| text.replacen("horizon = ", &format!("control_hz = {hz}\nhorizon = "), 1);
        let four = parse(&with("4")).unwrap();
        assert_eq!((four.control_hz, four.control_period_s()), (4, 0.25));
        for bad in ["0", "3", "7", "200"] {
            let err = parse(&with(bad)).unwrap_err().to_string();
            assert!(
                err.contains("control_hz") && err.contains("1, 2, 4, 5"),
                "{err}"
            );
        }
    }

    #[test]
    fn unknown_field_is_named_with_the_file() {
        let text = BUILTIN_TASKS[0].1.replacen("horizon", "horizen", 1);
        let err = TaskSpec::from_toml_str(&text, Path::new("my_task.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("my_task.toml") && err.contains("horizen"),
            "{err}"
        );
    }

    #[test]
    fn unknown_field_inside_a_tagged_table_is_rejected() {
        let text =
            BUILTIN_TASKS[1]
                .1
                .replacen("kind = \"plain\",", "kind = \"plain\", shiny = true,", 1);
        let err = TaskSpec::from_toml_str(&text, Path::new("shiny.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("shiny.toml") && err.contains("shiny"), "{err}");
        let text = BUILTIN_TASKS[1]
            .1
            .replacen("kind = \"lift\"", "kind = \"juggle\"", 1);
        let err = TaskSpec::from_toml_str(&text, Path::new("j.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("juggle"), "{err}");
    }

    #[test]
    fn out_of_range_value_names_the_field() {
        let text = BUILTIN_TASKS[1].1.replacen(
            "size_m = [0.05, 0.05, 0.05]",
            "size_m = [0.05, 0.9, 0.05]",
            1,
        );
        let err = TaskSpec::from_toml_str(&text, Path::new("cube.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("cube.toml") && err.contains("variants[0].objects[0].size_m[1]"),
            "{err}"
        );
    }

    #[test]
    fn shape_spellings_become_shapes() {
        let catalog = Catalog::builtin().unwrap();
        let cube = &catalog.task("cube_grasping").unwrap().variants[0].objects[0];
        assert_eq!(
            cube.shape,
            Shape::Box {
                half_extents_m: [0.025; 3]
            }
        );
        let text = BUILTIN_TASKS[1].1.replacen(
            "shape = \"box\", size_m = [0.05, 0.05, 0.05]",
            "shape = \"cylinder\", size_m = [0.04, 0.04, 0.1]",
            1,
        );
        let task = TaskSpec::from_toml_str(&text, Path::new("can.toml")).unwrap();
        assert_eq!(
            task.variants[0].objects[0].shape,
            Shape::Cylinder {
                radius_m: 0.02,
                half_height_m: 0.05
            }
        );
        let oval = text.replacen(
            "size_m = [0.04, 0.04, 0.1]",
            "size_m = [0.04, 0.06, 0.1]",
            1,
        );
        let err = TaskSpec::from_toml_str(&oval, Path::new("oval.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("oval.toml") && err.contains("size_m") && err.contains("cylinder"),
            "{err}"
        );
        let ball = text.replacen("shape = \"cylinder\"", "shape = \"sphere\"", 1);
        let err = TaskSpec::from_toml_str(&ball, Path::new("ball.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("sphere"), "{err}");
    }

    #[test]
    fn plate_backgrounds_raise_the_support_on_the_plate_only() {
        let catalog = Catalog::builtin().unwrap();
        let task = catalog.task("cube_grasping").unwrap();
        let plate = &task.variant("blue_plate").unwrap().background;
        let p = plate.plate().unwrap();
        assert_eq!((p.radius_m, p.thickness_m), (0.26, 0.012));
        assert_eq!(plate.support_height_m(), 0.012);
        assert_eq!(plate.support_height_at_m(0.1, -0.1), 0.012);
        assert_eq!(plate.support_height_at_m(0.3, 0.0), 0.0);
        let white = &task.variant("white").unwrap().background;
        assert!(white.plate().is_none());
        assert_eq!(white.support_height_m(), 0.0);
        assert_eq!(white.support_height_at_m(0.0, 0.0), 0.0);
    }

    #[test]
    fn transfer_regions_are_areas_of_the_table() {
        let catalog = Catalog::builtin().unwrap();
        let clearing = catalog.task("plate_clearing").unwrap();
        let region = clearing
            .success
            .region()
            .expect("plate clearing is a transfer");
        assert!(region.y_m[1] < -0.1, "the region lies to the plate's right");
        assert!(catalog
            .task("cube_grasping")
            .unwrap()
            .success
            .region()
            .is_none());
        let text = BUILTIN_TASKS[2].1;
        let with_z = text.replacen(
            "y_m = [-0.32, -0.16] }",
            "y_m = [-0.32, -0.16], z_m = [0.0, 0.1] }",
            1,
        );
        let err = TaskSpec::from_toml_str(&with_z, Path::new("z.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("success.region.z_m"), "{err}");
        let outside = text.replacen("y_m = [-0.32, -0.16] }", "y_m = [-0.5, -0.16] }", 1);
        let err = TaskSpec::from_toml_str(&outside, Path::new("far.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("success.region.y_m"), "{err}");
    }

    #[test]
    fn a_plate_centre_is_a_point() {
        let text =
            BUILTIN_TASKS[1]
                .1
                .replacen("center_m = [0.0, 0.0]", "center_m = [0.03, -0.02]", 1);
        let task = TaskSpec::from_toml_str(&text, Path::new("off.toml")).unwrap();
        let plate = task.variants.iter().find_map(|v| v.background.plate());
        assert_eq!(plate.unwrap().center_m, [0.03, -0.02]);
        let far = BUILTIN_TASKS[1]
            .1
            .replacen("center_m = [0.0, 0.0]", "center_m = [0.5, 0.0]", 1);
        let err = TaskSpec::from_toml_str(&far, Path::new("far.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("background.center_m[0]") && err.contains("0.5"),
            "{err}"
        );
    }

    #[test]
    fn grain_is_optional_and_range_checked() {
        let grainy = |grain: &str| {
            BUILTIN_TASKS[1].1.replacen(
                "center_m = [0.0, 0.0]",
                &format!("center_m = [0.0, 0.0], grain = {grain}"),
                1,
            )
        };
        let task = TaskSpec::from_toml_str(&grainy("0.08"), Path::new("g.toml")).unwrap();
        let plates: Vec<f32> = task
            .variants
            .iter()
            .filter_map(|v| Some(v.background.plate()?.grain))
            .collect();
        assert_eq!(plates, [0.08, 0.0, 0.0], "only the first plate is mottled");
        let err = TaskSpec::from_toml_str(&grainy("0.7"), Path::new("g.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("background.grain") && err.contains("0.7"),
            "{err}"
        );
    }

    #[test]
    fn resolve_takes_a_name_or_a_task_file() {
        let dir = tempfile::tempdir().unwrap();
        let text = BUILTIN_TASKS[0]
            .1
            .replacen("name = \"reaching\"", "name = \"file_reach\"", 1);
        std::fs::write(dir.path().join("reach2.toml"), text).unwrap();
        let mut catalog = Catalog::builtin().unwrap();
        assert_eq!(catalog.resolve("reaching", dir.path()).unwrap(), "reaching");
        assert_eq!(
            catalog.resolve("reach2.toml", dir.path()).unwrap(),
            "file_reach"
        );
        assert!(catalog.task("file_reach").is_ok());
        assert!(catalog
            .file_text("file_reach")
            .unwrap()
            .contains("file_reach"));
        assert!(catalog.file_text("reaching").is_none());
        let err = catalog.resolve("nope.toml", dir.path()).unwrap_err();
        assert!(err.to_string().contains("nope.toml"), "{err}");
        assert!(catalog.resolve("juggling", dir.path()).is_err());
    }

    #[test]
    fn missing_success_object_is_reported() {
        let text =
            BUILTIN_TASKS[0]
                .1
                .replacen("object = \"red_cube\"", "object = \"gold_cube\"", 1);
        let err = TaskSpec::from_toml_str(&text, Path::new("r.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("gold_cube"), "{err}");
    }

    #[test]
    fn load_file_reads_a_user_task() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mine.toml");
        std::fs::write(
            &path,
            BUILTIN_TASKS[0]
                .1
                .replacen("name = \"reaching\"", "name = \"my_reach\"", 1),
        )
        .unwrap();
        let mut catalog = Catalog::builtin().unwrap();
        assert_eq!(catalog.load_file(&path).unwrap(), "my_reach");
        assert!(catalog.task("my_reach").is_ok());
        let missing = catalog
            .load_file(&dir.path().join("nope.toml"))
            .unwrap_err()
            .to_string();
        assert!(missing.contains("nope.toml"), "{missing}");
    }

    /// The builtin task files are compiled in and keyed by [`crate::SIM_REVISION`] alone, so
    /// editing one must come with a bump (or cached experiment stages would reuse data of the old
    /// text). On a deliberate change: bump `SIM_REVISION`, then set both values here.
    #[test]
    fn builtin_task_files_change_only_with_the_simulator_revision() {
        use handoff_core::hash::{fnv1a_extend, FNV1A_START};
        let hash = BUILTIN_TASKS.iter().fold(FNV1A_START, |h, (name, text)| {
            fnv1a_extend(fnv1a_extend(h, name.as_bytes()), text.as_bytes())
        });
        assert_eq!(
            (crate::SIM_REVISION, hash),
            (10, 0xf716_e9c6_1ca6_17f0),
            "the builtin task files changed: bump SIM_REVISION and set the pair here to (new revision, {hash:#018x})"
        );
    }
}
