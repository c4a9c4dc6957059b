//! The eye-in-hand renderer: a CPU ray caster written for this simulator's scenes.
//!
//! Scenes are a textured table plane plus boxes, spheres and upright cylinders. Each pixel casts
//! one ray through its centre; pixels whose hit (primitive or shadow) differs from a neighbour's
//! are re-sampled with four more rays, which anti-aliases edges at a fraction of the cost of full
//! supersampling. Light is ambient plus one directional light from above with cast shadows. Every
//! primitive's screen-space bounding rectangle (its box clipped at the camera plane) is computed
//! once per frame, so a ray only tests the primitives whose rectangle meets its row and its block
//! of ten columns, nearest first, and stops at the first one that cannot come closer than its
//! best hit (the larger of the distances to its bounding sphere and box). Shadow rays from a
//! primitive try only the casters whose rectangle in the light's view overlaps the primitive's,
//! then reject them by that rectangle and a bounding sphere; a table point tries only the
//! casters whose footprint's screen rectangle holds its pixel. The edges to re-sample are found
//! once, after the first pass. What a ray needs of each primitive (rectangle, nearest distance,
//! the eye in its frame, shape) is gathered once per frame into one array, the casters that may
//! shadow a primitive are copied into one run, and the screen and light-view rectangle tests
//! compare all four sides in one vector comparison. Divisions sit on each ray's critical path,
//! so those that repeat are done once: the image-plane coordinates of every edge sample when the
//! field of view is first seen, and the light's direction (and its reciprocal) in each caster's
//! frame once per frame; an edge pixel's four extra rays are normalized together, one per vector
//! lane.
//! None of this changes an image: the benchmark's frame hashes and the golden renders check it.
pub(crate) mod texture;

use crate::embodiment::{CameraMount, ColorResponse};
use crate::shape::Shape;
use crate::task::Background;
use handoff_core::Frame;
use rapier3d::glamx::Vec4;
use rapier3d::math::{Mat3, Pose, Vec3};
use std::sync::Arc;
pub(crate) use texture::Texture;

/// Ambient light level.
const AMBIENT: f32 = 0.36;
/// Directional light level.
const DIFFUSE: f32 = 0.72;
/// Id of the table in the id buffer.
const TABLE_ID: u16 = 0;
/// Id bit marking a shadowed sample.
const SHADOW_BIT: u16 = 0x8000;
/// Offsets (in pixels) of the four extra samples at edges (rotated grid).
const EDGE_SAMPLES: [[f32; 2]; 4] = [
    [-0.125, -0.375],
    [0.375, -0.125],
    [0.125, 0.375],
    [-0.375, 0.125],
];

/// One primitive of a scene.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Prim {
    shape: Shape,
    center: Vec3,
    world_from_local: Mat3,
    local_from_world: Mat3,
    color: Vec3,
    bound_radius: f32,
    /// Part of the embodiment: never shadowed, casts no shadow.
    hand: bool,
    /// Whether the primitive casts shadows.
    casts_shadow: bool,
    /// Whether its colour comes from the scene's [`Scene::plate_look`], where the scene has
    /// one, instead of `color`.
    textured: bool,
}

impl Prim {
    /// A primitive of `shape` at `world_from_local` with display colour `color`; `hand` parts
    /// neither cast nor receive shadows.
    pub fn new(shape: Shape, world_from_local: &Pose, color: Vec3, hand: bool) -> Prim {
        let rotation = Mat3::from_quat(world_from_local.rotation);
        Prim {
            shape,
            center: world_from_local.translation,
            world_from_local: rotation,
            local_from_world: rotation.transpose(),
            color: texture::srgb_to_linear(color),
            bound_radius: shape.bounding_radius_m(),
            hand,
            casts_shadow: !hand,
            textured: false,
        }
    }

    /// The same primitive, coloured by the scene's [`Scene::plate_look`] (when the scene has
    /// one) where it is hit.
    pub fn textured(self) -> Prim {
        Prim {
            textured: true,
            ..self
        }
    }

    /// The same primitive, casting no shadow (for flat fixtures such as plates).
    pub fn without_shadow(self) -> Prim {
        Prim {
            casts_shadow: false,
            ..self
        }
    }

    /// The eight corners of the primitive's oriented bounding box, in world coordinates.
    fn corners(&self) -> [Vec3; 8] {
        let half = self.half_box();
        std::array::from_fn(|corner| {
            let sign = |bit: usize| if corner & bit == 0 { -1.0 } else { 1.0 };
            self.center
                + self.world_from_local
                    * Vec3::new(sign(1) * half.x, sign(2) * half.y, sign(4) * half.z)
        })
    }

    /// The table rectangle [x0, x1, y0, y1] that the primitive's shadow can fall on.
    fn shadow_footprint(&self, light: Vec3) -> [f32; 4] {
        let mut r = [
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ];
        for p in self.corners() {
            let on_table = p - light * (p.z.max(0.0) / light.z);
            r = [
                r[0].min(on_table.x),
                r[1].max(on_table.x),
                r[2].min(on_table.y),
                r[3].max(on_table.y),
            ];
        }
        r
    }

    /// The rectangle its bounding box covers seen along the light, and how far towards the
    /// light it reaches: a shadow ray from a point outside these bounds cannot meet it.
    fn light_bounds(&self) -> LightBounds {
        self.light_bounds_with_margin(1e-4)
    }

    /// [`Prim::light_bounds`] widened by `margin` on every side.
    fn light_bounds_with_margin(&self, margin: f32) -> LightBounds {
        let mut b = LightBounds::EMPTY;
        for p in self.corners() {
            let (u, v, l) = light_coordinates(p);
            b.u = [b.u[0].min(u), b.u[1].max(u)];
            b.v = [b.v[0].min(v), b.v[1].max(v)];
            b.towards_light = b.towards_light.max(l);
            b.away_from_light = b.away_from_light.min(l);
        }
        b.u = [b.u[0] - margin, b.u[1] + margin];
        b.v = [b.v[0] - margin, b.v[1] + margin];
        b.towards_light += margin;
        b.away_from_light -= margin;
        b
    }

    /// Half extents of the primitive's oriented bounding box.
    fn half_box(&self) -> Vec3 {
        self.shape.half_extents()
    }

    /// True when the ray from `origin` along `dir` may come within the bounding sphere.
    #[inline]
    fn may_block(&self, origin: Vec3, dir: Vec3) -> bool {
        let to_center = self.center - origin;
        let along = to_center.dot(dir);
        if along < -self.bound_radius {
            return false;
        }
        to_center.length_squared() - along * along.max(0.0) <= self.bound_radius * self.bound_radius
    }

    /// Distance along the (unit) ray to the first hit in front of `origin`, with the world normal
    /// (the tests' reference; the renderer's rays use what [`Candidate`] and [`Caster`] gather).
    #[cfg(test)]
    fn intersect(&self, origin: Vec3, dir: Vec3) -> Option<(f32, Vec3)> {
        let (t, n) = self.intersect_local(self.local_point(origin), dir)?;
        Some((t, self.world_from_local * n))
    }

    /// A world point in the primitive's frame.
    #[inline(always)]
    fn local_point(&self, p: Vec3) -> Vec3 {
        self.local_from_world * (p - self.center)
    }

    /// [`Prim::intersect`] from an origin already in the primitive's frame; the normal stays in it.
    #[cfg(test)]
    fn intersect_local(&self, o: Vec3, dir: Vec3) -> Option<(f32, Vec3)> {
        intersect_shape(self.shape, o, self.local_from_world * dir)
    }
}

/// Distance along the ray from `o` along `d` (both in the shape's frame) to its first hit on
/// `shape` in front of `o`, with the normal in that frame.
#[inline(always)]
fn intersect_shape(shape: Shape, o: Vec3, d: Vec3) -> Option<(f32, Vec3)> {
    match shape {
        Shape::Box { half_extents_m } => intersect_box(o, d, Vec3::from(half_extents_m)),
        Shape::Sphere { radius_m } => intersect_sphere(o, d, radius_m),
        Shape::Cylinder {
            radius_m,
            half_height_m,
        } => intersect_cylinder(o, d, radius_m, half_height_m),
    }
}

/// [`intersect_shape`] along a direction whose reciprocal `inv` (`d.recip()`) is known, as it
/// is for a shadow ray, whose direction is the same for every point.
#[inline(always)]
fn intersect_shape_towards(shape: Shape, o: Vec3, d: Vec3, inv: Vec3) -> Option<(f32, Vec3)> {
    match shape {
        Shape::Box { half_extents_m } => intersect_box_with(o, d, inv, Vec3::from(half_extents_m)),
        _ => intersect_shape(shape, o, d),
    }
}

#[inline(always)]
fn intersect_box(o: Vec3, d: Vec3, h: Vec3) -> Option<(f32, Vec3)> {
    intersect_box_with(o, d, d.recip(), h)
}

/// [`intersect_box`] given `inv`, the reciprocal of `d`.
#[inline(always)]
fn intersect_box_with(o: Vec3, d: Vec3, inv: Vec3, h: Vec3) -> Option<(f32, Vec3)> {
    let t0 = (-h - o) * inv;
    let t1 = (h - o) * inv;
    let near = t0.min(t1);
    let far = t0.max(t1);
    let t_near = near.max_element();
    let t_far = far.min_element();
    if !(t_near <= t_far && t_near > 1e-5) {
        return None;
    }
    let normal = if t_near == near.x {
        Vec3::new(-d.x.signum(), 0.0, 0.0)
    } else if t_near == near.y {
        Vec3::new(0.0, -d.y.signum(), 0.0)
    } else {
        Vec3::new(0.0, 0.0, -d.z.signum())
    };
    Some((t_near, normal))
}

fn intersect_sphere(o: Vec3, d: Vec3, r: f32) -> Option<(f32, Vec3)> {
    let b = o.dot(d);
    let c = o.length_squared() - r * r;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let t = -b - disc.sqrt();
    (t > 1e-5).then(|| (t, (o + d * t) / r))
}

fn intersect_cylinder(o: Vec3, d: Vec3, r: f32, hh: f32) -> Option<(f32, Vec3)> {
    // A ray from outside that enters through a cap meets nothing earlier: try the cap first.
    if d.z.abs() > 1e-12 {
        let cap = -d.z.signum() * hh;
        let t = (cap - o.z) / d.z;
        let (x, y) = (o.x + d.x * t, o.y + d.y * t);
        if t > 1e-5 && x * x + y * y <= r * r {
            return Some((t, Vec3::new(0.0, 0.0, cap.signum())));
        }
    }
    let a = d.x * d.x + d.y * d.y;
    if a <= 1e-12 {
        return None;
    }
    let b = o.x * d.x + o.y * d.y;
    let c = o.x * o.x + o.y * o.y - r * r;
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / a;
    let z = o.z + t * d.z;
    (t > 1e-5 && z.abs() <= hh).then(|| {
        let p = o + d * t;
        (t, Vec3::new(p.x / r, p.y / r, 0.0))
    })
}

/// What the table top looks like.
#[derive(Clone, Debug)]
pub(crate) enum TableLook {
    /// One linear colour.
    Plain(Vec3),
    /// A baked texture.
    Textured(Arc<Texture>),
}

impl TableLook {
    /// A plain table of display colour `color`.
    pub fn plain(color: Vec3) -> TableLook {
        TableLook::Plain(texture::srgb_to_linear(color))
    }
}

/// Patterns of the mottling of a table and of a plate on it (so that they differ).
const TABLE_SALT: u32 = 0x7ab1;
const PLATE_SALT: u32 = 0x91a7;

/// A plain surface of display colour `color`: uniform, or mottled by `grain`.
fn plain_look(color: [f32; 3], grain: f32, salt: u32) -> TableLook {
    if grain > 0.0 {
        TableLook::Textured(texture::mottled(color, grain, salt))
    } else {
        TableLook::plain(Vec3::from(color))
    }
}

impl Background {
    /// How the renderer draws the table top of this background (a plate is a primitive of its
    /// own, on a plain table).
    pub(crate) fn table_look(&self) -> TableLook {
        match self {
            Background::Plain { color, grain } => plain_look(*color, *grain, TABLE_SALT),
            Background::Floral { palette } => TableLook::Textured(texture::floral(*palette)),
            Background::Plate {
                table_color, grain, ..
            } => plain_look(*table_color, *grain, TABLE_SALT),
        }
    }

    /// How the renderer draws this background's plate, when it has a mottled one (a uniform
    /// plate takes its primitive's colour).
    pub(crate) fn plate_look(&self) -> Option<Arc<Texture>> {
        let plate = self.plate().filter(|p| p.grain > 0.0)?;
        Some(texture::mottled(plate.color, plate.grain, PLATE_SALT))
    }
}

/// A pinhole camera.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Camera {
    eye: Vec3,
    right: Vec3,
    up: Vec3,
    forward: Vec3,
    tan_half_fov: f32,
    /// Angle subtended by one pixel of a 100-pixel image, radians.
    pixel_angle: f32,
}

impl Camera {
    /// The camera of `mount` on a wrist at `world_from_wrist` (x forward, y left, z up in the
    /// wrist frame).
    pub fn on_wrist(world_from_wrist: &Pose, mount: &CameraMount) -> Camera {
        let pitch = mount.pitch_deg.to_radians();
        let forward_local = Vec3::new(pitch.sin(), 0.0, -pitch.cos());
        let up_local = Vec3::new(pitch.cos(), 0.0, pitch.sin());
        let forward = world_from_wrist.rotation * forward_local;
        let up = world_from_wrist.rotation * up_local;
        Camera {
            eye: world_from_wrist.transform_point(mount.center_in_wrist),
            right: forward.cross(up),
            up,
            forward,
            tan_half_fov: (0.5 * mount.fov_deg.to_radians()).tan(),
            pixel_angle: mount.fov_deg.to_radians() / handoff_core::IMAGE_SIZE as f32,
        }
    }

    /// The unit ray direction through image point (px, py), in pixels from the top-left corner.
    #[cfg(test)]
    fn ray(&self, px: f32, py: f32, size: f32) -> Vec3 {
        self.ray_through(self.plane_u(px, size), self.plane_v(py, size))
    }

    /// The image-plane coordinate across (right) of image column `px` of an image `size` wide.
    #[inline]
    fn plane_u(&self, px: f32, size: f32) -> f32 {
        (2.0 * px / size - 1.0) * self.tan_half_fov
    }

    /// The image-plane coordinate up of image row `py` of an image `size` high.
    #[inline]
    fn plane_v(&self, py: f32, size: f32) -> f32 {
        (1.0 - 2.0 * py / size) * self.tan_half_fov
    }

    /// The unit ray direction through image-plane point (u, v).
    #[cfg(test)]
    fn ray_through(&self, u: f32, v: f32) -> Vec3 {
        (self.forward + self.right * u + self.up * v).normalize()
    }

    /// [`Camera::ray_through`] of four image-plane points at once, one per vector lane: the same
    /// operations in the same order on each lane, so the same bits, with the four square roots
    /// and divisions issued together instead of one after another.
    #[inline(always)]
    fn rays_through(&self, u: [f32; 4], v: [f32; 4]) -> [Vec3; 4] {
        let (u, v) = (Vec4::from_array(u), Vec4::from_array(v));
        let axis =
            |f: f32, r: f32, up: f32| Vec4::splat(f) + Vec4::splat(r) * u + Vec4::splat(up) * v;
        let x = axis(self.forward.x, self.right.x, self.up.x);
        let y = axis(self.forward.y, self.right.y, self.up.y);
        let z = axis(self.forward.z, self.right.z, self.up.z);
        let recip = Vec4::ONE / (x * x + y * y + z * z).sqrt();
        let (x, y, z) = (x * recip, y * recip, z * recip);
        std::array::from_fn(|k| Vec3::new(x[k], y[k], z[k]))
    }

    /// A conservative pixel rectangle [x0, x1, y0, y1] covering `prim`: the projection of its
    /// oriented bounding box, clipped where it reaches behind the camera (empty when all of it does).
    fn bounds(&self, prim: &Prim, size: f32) -> [f32; 4] {
        self.bounds_of(&prim.corners(), size)
    }

    /// [`Camera::bounds`] of the box with these corners (corner k's neighbours are k ^ 1, k ^ 2
    /// and k ^ 4; a flat box may repeat its corners).
    fn bounds_of(&self, corners: &[Vec3; 8], size: f32) -> [f32; 4] {
        // Any hit lies at least 1e-5 along a ray whose forward component is cos(fov / 2) or more:
        // clipping at a smaller depth keeps every visible point.
        const NEAR: f32 = 1e-6;
        let camera_coords = corners.map(|p| {
            let rel = p - self.eye;
            Vec3::new(rel.dot(self.right), rel.dot(self.up), rel.dot(self.forward))
        });
        let (mut x0, mut x1, mut y0, mut y1) = (
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::INFINITY,
            f32::NEG_INFINITY,
        );
        let mut cover = |c: Vec3| {
            let (u, v) = (c.x / c.z, c.y / c.z);
            x0 = x0.min(u);
            x1 = x1.max(u);
            y0 = y0.min(v);
            y1 = y1.max(v);
        };
        for (corner, &c) in camera_coords.iter().enumerate() {
            if c.z >= NEAR {
                cover(c);
                continue;
            }
            // Where each edge from this corner crosses the near plane.
            for bit in [1, 2, 4] {
                let other = camera_coords[corner ^ bit];
                if other.z >= NEAR {
                    let f = (NEAR - c.z) / (other.z - c.z);
                    cover(c + (other - c) * f);
                }
            }
        }
        if x0 > x1 {
            return [1.0, 0.0, 1.0, 0.0];
        }
        let to_px = |t: f32| (t / self.tan_half_fov + 1.0) * 0.5 * size;
        let to_py = |t: f32| (1.0 - t / self.tan_half_fov) * 0.5 * size;
        let margin = 1.0;
        [
            to_px(x0) - margin,
            to_px(x1) + margin,
            to_py(y1) - margin,
            to_py(y0) + margin,
        ]
    }
}

/// A camera's colour response baked into per-channel lookup tables.
#[derive(Clone, Debug)]
pub(crate) struct ResponseLut {
    tables: Box<[[u8; LUT_SIZE]; 3]>,
}

/// Entries of each response table (input 0..=1 after white balance).
const LUT_SIZE: usize = 1024;

impl ResponseLut {
    /// Bakes `response`.
    pub fn new(response: &ColorResponse) -> ResponseLut {
        let gains = response.gain_rgb.to_array();
        let table = |gain: f32| {
            std::array::from_fn(|i| {
                let linear = i as f32 / (LUT_SIZE - 1) as f32;
                let display = (linear * gain).clamp(0.0, 1.0).powf(1.0 / response.gamma);
                let contrasted = response.contrast * (display - 0.5) + 0.5;
                (contrasted.clamp(0.0, 1.0) * 255.0).round() as u8
            })
        };
        ResponseLut {
            tables: Box::new(gains.map(table)),
        }
    }

    /// Maps linear RGB values (three per pixel) to display bytes.
    fn map_into(&self, linear: &[f32], out: &mut [u8]) {
        const TOP: f32 = (LUT_SIZE - 1) as f32;
        for (rgb, bytes) in linear.chunks_exact(3).zip(out.chunks_exact_mut(3)) {
            for ((&v, byte), table) in rgb.iter().zip(bytes).zip(self.tables.iter()) {
                // Rounded, clamped into 0..=TOP (a NaN converts to 0) and truncated.
                let index = (v * TOP + 0.5).clamp(0.0, TOP) as u32 as usize;
                *byte = table[index & (LUT_SIZE - 1)];
            }
        }
    }
}

/// The primitives, table and light of one frame.
#[derive(Clone, Debug)]
pub(crate) struct Scene {
    /// The primitives (objects, plate, hand parts).
    pub prims: Vec<Prim>,
    /// The table top (the plane z = 0).
    pub table: TableLook,
    /// The colour over the table of the primitives marked [`Prim::textured`] (a mottled plate).
    pub plate_look: Option<Arc<Texture>>,
}

/// Unit vector towards the light (above, slightly to the front-left): (0.32, 0.22, 1) normalized.
const LIGHT: Vec3 = Vec3::new(0.298_299, 0.205_081, 0.932_185);

/// Two unit vectors perpendicular to the light and to each other: the axes of the light's view.
const LIGHT_U: Vec3 = Vec3::new(0.954_472, -0.064_093, -0.291_333);
const LIGHT_V: Vec3 = Vec3::new(0.0, 0.976_649, -0.214_863);

/// A point's coordinates across the light (u, v) and along it (towards the light).
#[inline]
fn light_coordinates(p: Vec3) -> (f32, f32, f32) {
    (p.dot(LIGHT_U), p.dot(LIGHT_V), p.dot(LIGHT))
}

/// What a shadow caster covers in the light's view (see [`Prim::light_bounds`]).
#[derive(Clone, Copy, Debug)]
struct LightBounds {
    u: [f32; 2],
    v: [f32; 2],
    towards_light: f32,
    /// How far from the light it reaches (the least light coordinate).
    away_from_light: f32,
}

impl LightBounds {
    /// Bounds that hold no point.
    const EMPTY: LightBounds = LightBounds {
        u: [f32::INFINITY, f32::NEG_INFINITY],
        v: [f32::INFINITY, f32::NEG_INFINITY],
        towards_light: f32::NEG_INFINITY,
        away_from_light: f32::INFINITY,
    };

    /// Whether a shadow ray from the point at light coordinates `(u, v, l)` may meet the caster
    /// (the reference for [`Caster::may_block`], which the renderer uses).
    #[cfg(test)]
    fn may_block(&self, (u, v, l): (f32, f32, f32)) -> bool {
        u >= self.u[0]
            && u <= self.u[1]
            && v >= self.v[0]
            && v <= self.v[1]
            && l <= self.towards_light
    }
}

fn light_dir() -> Vec3 {
    LIGHT
}

/// A renderer with reusable buffers for `size`×`size` images.
#[derive(Clone, Debug)]
pub(crate) struct Renderer {
    size: usize,
    /// Linear colour per pixel (row-major), as arrays so the colour response reads one flat run.
    linear: Vec<[f32; 3]>,
    ids: Vec<u16>,
    /// What limits the primitives and casters each ray tries, rebuilt per frame.
    cull: Culling,
    /// Positions in [`Culling::candidates`] of the primitives whose screen rectangle meets the
    /// current row (band), nearest first.
    row_prims: Vec<u16>,
    /// Casters whose footprint's screen rectangle meets the current row (band).
    row_casters: Vec<u16>,
    /// Of `row_prims` and `row_casters`, those that meet the current block of columns.
    block_prims: Vec<u16>,
    block_casters: Vec<u16>,
    /// Per pixel of the last primary pass, whether it is an edge to re-sample.
    edges: Vec<bool>,
    /// Unit pixel-centre ray directions in camera coordinates (right, up, forward), for `rays_fov`.
    rays: Vec<Vec3>,
    /// The image-plane coordinates across, per column, and up, per row, of the four
    /// [`EDGE_SAMPLES`] of each pixel, for `rays_fov` (they hold two divisions a sample).
    edge_u: Vec<[f32; 4]>,
    edge_v: Vec<[f32; 4]>,
    rays_fov: f32,
}

/// Per frame, what each ray needs to try only the primitives and casters that can matter.
#[derive(Clone, Debug, Default)]
struct Culling {
    /// What a ray tries of each primitive, nearest first (ties in index order).
    candidates: Vec<Candidate>,
    casters: Vec<Caster>,
    /// Per primitive, the range of `receiver_casters` holding the casters that may shadow it.
    receiver_ranges: Vec<[u32; 2]>,
    /// The casters, grouped per receiving primitive: copies, so that a shadow ray's test reads
    /// one contiguous run.
    receiver_casters: Vec<Caster>,
    /// Per caster, the screen rectangle of its table footprint.
    footprint_rects: Vec<[f32; 4]>,
}

/// What a ray needs of a primitive it may hit, gathered once per frame so that its test reads
/// one place.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    /// Index of the primitive in the scene.
    prim: u16,
    /// A lower bound on the distance from the eye to any of its points.
    nearest: f32,
    /// Its screen rectangle [x0, x1, y0, y1].
    rect: [f32; 4],
    /// The same as (x0, −x1, y0, −y1), for [`Candidate::holds`]' one comparison.
    quad: Vec4,
    /// The eye in its frame.
    eye: Vec3,
    local_from_world: Mat3,
    shape: Shape,
}

impl Candidate {
    /// Primitive `index`, `prim`, as seen from `camera` in an image `size` pixels wide.
    fn new(index: u16, prim: &Prim, camera: &Camera, size: f32) -> Candidate {
        let rect = camera.bounds(prim, size);
        let eye = prim.local_point(camera.eye);
        // The larger of two lower bounds on the distance: to the bounding sphere and to the
        // bounding box. A margin far above rounding error keeps it below any hit.
        let to_sphere = (prim.center - camera.eye).length() - prim.bound_radius;
        let half = prim.half_box();
        let to_box = (eye - eye.clamp(-half, half)).length();
        let nearest = to_sphere.max(to_box) - 1e-4;
        let [x0, x1, y0, y1] = rect;
        Candidate {
            prim: index,
            nearest,
            rect,
            quad: Vec4::new(x0, -x1, y0, -y1),
            eye,
            local_from_world: prim.local_from_world,
            shape: prim.shape,
        }
    }

    /// [`holds`] of its screen rectangle, for an image point given as (px, −px, py, −py).
    #[inline(always)]
    fn holds(&self, at: Vec4) -> bool {
        at.cmpge(self.quad).all()
    }
}

/// A shadow-casting primitive and what it covers in the light's view.
#[derive(Clone, Copy, Debug)]
struct Caster {
    prim: u16,
    footprint: [f32; 4],
    bounds: LightBounds,
    /// `bounds`' rectangle as (u0, −u1, v0, −v1), for [`Caster::may_block`]'s one comparison.
    rect: Vec4,
    /// The direction towards the light in the primitive's frame, and its reciprocal: the same
    /// for every shadow ray.
    light: Vec3,
    light_recip: Vec3,
}

impl Caster {
    /// Primitive `index`, `prim`, as a caster of shadows from [`LIGHT`].
    fn new(index: u16, prim: &Prim) -> Caster {
        let bounds = prim.light_bounds();
        let rect = Vec4::new(bounds.u[0], -bounds.u[1], bounds.v[0], -bounds.v[1]);
        let light = prim.local_from_world * LIGHT;
        Caster {
            prim: index,
            footprint: prim.shadow_footprint(LIGHT),
            bounds,
            rect,
            light,
            light_recip: light.recip(),
        }
    }

    /// Whether `prim` (the caster's primitive) blocks the light from `point`: what
    /// `prim.intersect(point, LIGHT).is_some()` says, with the light's direction in its frame
    /// computed once.
    #[inline(always)]
    fn blocks(&self, prim: &Prim, point: Vec3) -> bool {
        intersect_shape_towards(
            prim.shape,
            prim.local_point(point),
            self.light,
            self.light_recip,
        )
        .is_some()
    }

    /// [`LightBounds::may_block`] of its bounds, for a point whose light coordinates are
    /// `(u, −u, v, −v)` in `at` and `l`: all four sides at once.
    #[inline]
    fn may_block(&self, at: Vec4, l: f32) -> bool {
        at.cmpge(self.rect).all() && l <= self.bounds.towards_light
    }
}

/// One sample's result: linear colour and hit id (primitive index + 1, table 0, shadow bit).
struct Sample {
    color: Vec3,
    id: u16,
}

impl Renderer {
    /// A renderer for square images of `size` pixels.
    pub fn new(size: usize) -> Renderer {
        Renderer {
            size,
            linear: vec![[0.0; 3]; size * size],
            ids: vec![0; size * size],
            cull: Culling::default(),
            row_prims: Vec::new(),
            row_casters: Vec::new(),
            block_prims: Vec::new(),
            block_casters: Vec::new(),
            edges: Vec::new(),
            rays: Vec::new(),
            edge_u: Vec::new(),
            edge_v: Vec::new(),
            rays_fov: f32::NAN,
        }
    }

    /// Renders `scene` from `camera` and maps it through `lut`.
    pub fn render(
        &mut self,
        scene: &Scene,
        camera: &Camera,
        lut: &ResponseLut,
    ) -> handoff_core::Result<Frame> {
        let size_f = self.size as f32;
        let candidates = &mut self.cull.candidates;
        candidates.clear();
        candidates.extend(
            (0u16..)
                .zip(&scene.prims)
                .map(|(i, p)| Candidate::new(i, p, camera, size_f)),
        );
        // A stable sort: equally near primitives stay in index order.
        candidates.sort_by(|a, b| a.nearest.total_cmp(&b.nearest));
        self.cull.casters.clear();
        for (i, p) in scene
            .prims
            .iter()
            .enumerate()
            .filter(|(_, p)| p.casts_shadow)
        {
            self.cull.casters.push(Caster::new(i as u16, p));
        }
        self.prepare_shadows(scene, camera);
        self.primary_pass(scene, camera);
        self.edge_pass(scene, camera);
        let mut pixels = vec![0u8; self.size * self.size * 3];
        lut.map_into(self.linear.as_flattened(), &mut pixels);
        let side = self.size as u32;
        Frame::new(side, side, pixels)
    }

    /// Which casters may shadow each primitive (their light-view rectangles overlap and the
    /// caster reaches nearer the light than the receiver's far side), and where each caster's
    /// table footprint falls on the screen.
    fn prepare_shadows(&mut self, scene: &Scene, camera: &Camera) {
        self.cull.receiver_ranges.clear();
        self.cull.receiver_casters.clear();
        for (i, prim) in scene.prims.iter().enumerate() {
            let start = self.cull.receiver_casters.len() as u32;
            if !prim.hand {
                // Shadow rays start 1e-4 off the surface: a wider margin keeps every start inside.
                let r = prim.light_bounds_with_margin(1e-3);
                let [u0, u1] = r.u;
                let [v0, v1] = r.v;
                let far_side = r.away_from_light;
                self.cull.receiver_casters.extend(
                    self.cull
                        .casters
                        .iter()
                        .filter(|c| {
                            let b = &c.bounds;
                            c.prim as usize != i
                                && b.u[0] <= u1
                                && b.u[1] >= u0
                                && b.v[0] <= v1
                                && b.v[1] >= v0
                                && b.towards_light >= far_side
                        })
                        .copied(),
                );
            }
            let end = self.cull.receiver_casters.len() as u32;
            self.cull.receiver_ranges.push([start, end]);
        }
        let size = self.size as f32;
        self.cull.footprint_rects.clear();
        self.cull
            .footprint_rects
            .extend(self.cull.casters.iter().map(|c| {
                let [x0, x1, y0, y1] = c.footprint;
                let corners = std::array::from_fn(|corner| {
                    let x = if corner & 1 == 0 { x0 } else { x1 };
                    let y = if corner & 2 == 0 { y0 } else { y1 };
                    Vec3::new(x, y, 0.0)
                });
                camera.bounds_of(&corners, size)
            }));
    }

    /// Whether each pixel of the last render shows the embodiment (row-major).
    pub fn hand_mask(&self, scene: &Scene) -> Vec<bool> {
        self.mask_where(|i| scene.prims.get(i).is_some_and(|p| p.hand))
    }

    /// Whether each pixel of the last render shows one of the primitives `prims`, lit or in
    /// shadow (row-major).
    pub fn prims_mask(&self, prims: std::ops::Range<usize>) -> Vec<bool> {
        self.mask_where(|i| prims.contains(&i))
    }

    /// Per pixel of the last render, whether it shows a primitive (lit or in shadow) whose index
    /// `shows` accepts; the table and the background show none.
    fn mask_where(&self, shows: impl Fn(usize) -> bool) -> Vec<bool> {
        self.ids
            .iter()
            .map(|&id| {
                let index = (id & !SHADOW_BIT) as usize;
                index > 0 && shows(index - 1)
            })
            .collect()
    }

    fn prepare_rays(&mut self, camera: &Camera) {
        if self.rays_fov == camera.tan_half_fov {
            return;
        }
        let size = self.size as f32;
        let t = camera.tan_half_fov;
        self.rays = (0..self.size * self.size)
            .map(|i| {
                let (px, py) = ((i % self.size) as f32 + 0.5, (i / self.size) as f32 + 0.5);
                Vec3::new(camera.plane_u(px, size), camera.plane_v(py, size), 1.0).normalize()
            })
            .collect();
        let offsets = |axis: usize| EDGE_SAMPLES.map(|sample| sample[axis]);
        let (dx, dy) = (offsets(0), offsets(1));
        self.edge_u = (0..self.size)
            .map(|col| dx.map(|d| camera.plane_u(col as f32 + 0.5 + d, size)))
            .collect();
        self.edge_v = (0..self.size)
            .map(|row| dy.map(|d| camera.plane_v(row as f32 + 0.5 + d, size)))
            .collect();
        self.rays_fov = t;
    }

    fn primary_pass(&mut self, scene: &Scene, camera: &Camera) {
        self.prepare_rays(camera);
        let n = self.size;
        for row in 0..n {
            let py = row as f32 + 0.5;
            self.narrow_to_rows([py, py]);
            for block in column_blocks(n) {
                let cols = [block.start as f32 + 0.5, block.end as f32 - 0.5];
                self.narrow_to_columns(cols);
                let view = View {
                    scene,
                    camera,
                    cull: &self.cull,
                    table_casters: &self.block_casters,
                };
                for col in block {
                    let px = col as f32 + 0.5;
                    let d = self.rays[row * n + col];
                    let dir = camera.right * d.x + camera.up * d.y + camera.forward * d.z;
                    let sample = view.trace(&self.block_prims, px, py, dir);
                    self.linear[row * n + col] = sample.color.to_array();
                    self.ids[row * n + col] = sample.id;
                }
            }
        }
    }

    /// Into `row_prims` and `row_casters`, the primitives (nearest first) and the casters whose
    /// screen rectangle (of the primitive; of its shadow's footprint) meets the image rows from
    /// `top` to `bottom`.
    fn narrow_to_rows(&mut self, rows: [f32; 2]) {
        let meets = |r: [f32; 4]| meets_rows(r, rows);
        let candidates = &self.cull.candidates;
        let prims = 0..candidates.len() as u16;
        let rect = |k: u16| candidates[k as usize].rect;
        keep_meeting(prims, rect, meets, &mut self.row_prims);
        let casters = 0..self.cull.footprint_rects.len() as u16;
        let footprint = |k: u16| self.cull.footprint_rects[k as usize];
        keep_meeting(casters, footprint, meets, &mut self.row_casters);
    }

    /// Into `block_prims` and `block_casters`, those of `row_prims` and `row_casters` whose
    /// screen rectangle meets the image columns from `left` to `right`: a ray of those columns
    /// meets no other (the order, nearest first, is kept).
    fn narrow_to_columns(&mut self, cols: [f32; 2]) {
        let meets = |r: [f32; 4]| meets_columns(r, cols);
        let candidates = &self.cull.candidates;
        let rect = |k: u16| candidates[k as usize].rect;
        keep_meeting(
            self.row_prims.iter().copied(),
            rect,
            meets,
            &mut self.block_prims,
        );
        let footprint = |k: u16| self.cull.footprint_rects[k as usize];
        keep_meeting(
            self.row_casters.iter().copied(),
            footprint,
            meets,
            &mut self.block_casters,
        );
    }

    fn edge_pass(&mut self, scene: &Scene, camera: &Camera) {
        let n = self.size;
        self.find_edges();
        // The primitives whose rectangle meets this row's band of the image (every edge sample
        // of the row lies within it), nearest first, and the casters whose footprint may fall
        // there; built only for rows with an edge, then narrowed to each block of columns with one.
        for row in 0..n {
            let edges = &self.edges[row * n..(row + 1) * n];
            if !edges.contains(&true) {
                continue;
            }
            self.narrow_to_rows([row as f32, row as f32 + 1.0]);
            for block in column_blocks(n) {
                if !self.edges[row * n + block.start..row * n + block.end].contains(&true) {
                    continue;
                }
                self.narrow_to_columns([block.start as f32, block.end as f32]);
                let view = View {
                    scene,
                    camera,
                    cull: &self.cull,
                    table_casters: &self.block_casters,
                };
                for col in block.filter(|&col| self.edges[row * n + col]) {
                    let mut sum = Vec3::from(self.linear[row * n + col]);
                    let dirs = camera.rays_through(self.edge_u[col], self.edge_v[row]);
                    for ([dx, dy], dir) in EDGE_SAMPLES.into_iter().zip(dirs) {
                        let (px, py) = (col as f32 + 0.5 + dx, row as f32 + 0.5 + dy);
                        sum += view.trace(&self.block_prims, px, py, dir).color;
                    }
                    self.linear[row * n + col] = (sum / (1 + EDGE_SAMPLES.len()) as f32).to_array();
                }
            }
        }
    }

    /// Marks in `edges` each pixel whose hit id differs from a neighbour's (row-major).
    fn find_edges(&mut self) {
        let n = self.size;
        self.edges.clear();
        self.edges.resize(n * n, false);
        if n < 2 {
            return;
        }
        let ids = &self.ids;
        let row_of = |r: usize| &ids[r * n..(r + 1) * n];
        for (row, out) in self.edges.chunks_exact_mut(n).enumerate() {
            // The rows above and below (a border row is its own neighbour: no difference there).
            let (here, up, down) = (
                row_of(row),
                row_of(row.saturating_sub(1)),
                row_of((row + 1).min(n - 1)),
            );
            for (((e, &id), &u), &d) in out.iter_mut().zip(here).zip(up).zip(down) {
                *e = (u ^ id) | (d ^ id) != 0;
            }
            // Left and right neighbours: the inner columns in one pass, then the two borders.
            let inner = out[1..n - 1]
                .iter_mut()
                .zip(&here[..n - 2])
                .zip(&here[1..n - 1])
                .zip(&here[2..]);
            for (((e, &l), &id), &r) in inner {
                *e |= (l ^ id) | (r ^ id) != 0;
            }
            out[0] |= here[0] != here[1];
            out[n - 1] |= here[n - 1] != here[n - 2];
        }
    }
}

/// Into `kept`, those of `indices` whose rectangle (`rect_of` the index) `meets` accepts, in
/// their order.
fn keep_meeting(
    indices: impl IntoIterator<Item = u16>,
    rect_of: impl Fn(u16) -> [f32; 4],
    meets: impl Fn([f32; 4]) -> bool,
    kept: &mut Vec<u16>,
) {
    kept.clear();
    kept.extend(indices.into_iter().filter(|&i| meets(rect_of(i))));
}

/// Whether the pixel rectangle `r` ([x0, x1, y0, y1]) holds the image point (px, py).
#[inline]
fn holds(r: [f32; 4], px: f32, py: f32) -> bool {
    !(px < r[0] || px > r[1] || py < r[2] || py > r[3])
}

/// Pixels per block of columns that share one narrowed candidate list.
const COLUMN_BLOCK: usize = 10;

/// The blocks of [`COLUMN_BLOCK`] columns of an image `n` pixels wide.
fn column_blocks(n: usize) -> impl Iterator<Item = std::ops::Range<usize>> {
    (0..n)
        .step_by(COLUMN_BLOCK)
        .map(move |start| start..(start + COLUMN_BLOCK).min(n))
}

/// Whether the pixel rectangle `r` meets the image columns from `left` to `right`.
#[inline]
fn meets_columns(r: [f32; 4], [left, right]: [f32; 2]) -> bool {
    r[0] <= right && r[1] >= left
}

/// Whether the pixel rectangle `r` meets the image rows from `top` to `bottom`.
#[inline]
fn meets_rows(r: [f32; 4], [top, bottom]: [f32; 2]) -> bool {
    r[2] <= bottom && r[3] >= top
}

/// What one frame's rays are cast against.
struct View<'a> {
    scene: &'a Scene,
    camera: &'a Camera,
    cull: &'a Culling,
    /// The casters whose footprint may hold the table points of the rows being traced.
    table_casters: &'a [u16],
}

impl View<'_> {
    /// Traces one primary ray through image point (px, py) among the `candidates` whose rectangle holds it.
    #[inline(always)]
    fn trace(&self, candidates: &[u16], px: f32, py: f32, dir: Vec3) -> Sample {
        let camera = self.camera;
        let mut best_t = if dir.z < -1e-6 {
            -camera.eye.z / dir.z
        } else {
            f32::INFINITY
        };
        let mut best: Option<(usize, Vec3)> = None;
        let at = Vec4::new(px, -px, py, -py);
        // Candidates come nearest first: once one cannot come closer than the best hit, none can.
        // Ties go to the lower index, as if every candidate were tried in index order.
        for &k in candidates {
            let c = &self.cull.candidates[k as usize];
            if c.nearest > best_t {
                break;
            }
            if !c.holds(at) {
                continue;
            }
            if let Some((t, n)) = intersect_shape(c.shape, c.eye, c.local_from_world * dir) {
                let i = c.prim as usize;
                if t < best_t || (t == best_t && best.is_some_and(|(b, _)| i < b)) {
                    best_t = t;
                    best = Some((i, n));
                }
            }
        }
        if !best_t.is_finite() {
            return Sample {
                color: Vec3::splat(0.02),
                id: u16::MAX,
            };
        }
        let point = camera.eye + dir * best_t;
        // The pixel's footprint on a surface facing up: distance × pixel angle, stretched by the slant.
        let footprint = || best_t * camera.pixel_angle / (-dir.z).max(0.05).sqrt();
        match best {
            Some((i, normal)) => {
                let prim = &self.scene.prims[i];
                let normal = prim.world_from_local * normal;
                let albedo = match (&self.scene.plate_look, prim.textured) {
                    (Some(look), true) => look.sample(point.x, point.y, footprint()),
                    _ => prim.color,
                };
                self.shade_prim(i, point, normal, albedo)
            }
            None => {
                let albedo = match &self.scene.table {
                    TableLook::Plain(c) => *c,
                    TableLook::Textured(t) => t.sample(point.x, point.y, footprint()),
                };
                self.shade_table(px, py, point, albedo)
            }
        }
    }

    #[inline(always)]
    fn shade_prim(&self, i: usize, point: Vec3, normal: Vec3, albedo: Vec3) -> Sample {
        let prim = &self.scene.prims[i];
        let light = light_dir();
        let lambert = normal.dot(light).max(0.0);
        let lit = prim.hand || lambert <= 0.0 || !self.shadowed(point + normal * 1e-4, light, i);
        let id = i as u16 + 1;
        let (shade, id) = if lit {
            (AMBIENT + DIFFUSE * lambert, id)
        } else {
            (AMBIENT, id | SHADOW_BIT)
        };
        Sample {
            color: albedo * shade,
            id,
        }
    }

    fn shade_table(&self, px: f32, py: f32, point: Vec3, albedo: Vec3) -> Sample {
        let light = light_dir();
        let blocked = self.table_casters.iter().any(|&k| {
            let r = self.cull.footprint_rects[k as usize];
            if !holds(r, px, py) {
                return false;
            }
            let c = &self.cull.casters[k as usize];
            let f = c.footprint;
            point.x >= f[0]
                && point.x <= f[1]
                && point.y >= f[2]
                && point.y <= f[3]
                && c.blocks(
                    &self.scene.prims[c.prim as usize],
                    Vec3::new(point.x, point.y, 1e-4),
                )
        });
        if blocked {
            Sample {
                color: albedo * AMBIENT,
                id: TABLE_ID | SHADOW_BIT,
            }
        } else {
            Sample {
                color: albedo * (AMBIENT + DIFFUSE * light.z),
                id: TABLE_ID,
            }
        }
    }

    /// True when a shadow caster that may shadow primitive `receiver` (itself excluded) blocks
    /// the light from `point`, which lies on (just off) the receiver.
    #[inline]
    fn shadowed(&self, point: Vec3, light: Vec3, receiver: usize) -> bool {
        let (u, v, l) = light_coordinates(point);
        let at = Vec4::new(u, -u, v, -v);
        let [start, end] = self.cull.receiver_ranges[receiver];
        self.cull.receiver_casters[start as usize..end as usize]
            .iter()
            .any(|c| {
                c.may_block(at, l) && {
                    let p = &self.scene.prims[c.prim as usize];
                    p.may_block(point, light) && c.blocks(p, point)
                }
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rapier3d::math::Rotation;

    fn looking_down(height: f32) -> Camera {
        Camera {
            eye: Vec3::new(0.0, 0.0, height),
            right: Vec3::new(0.0, -1.0, 0.0),
            up: Vec3::X,
            forward: Vec3::new(0.0, 0.0, -1.0),
            tan_half_fov: 0.5,
            pixel_angle: 0.01,
        }
    }

    fn lut() -> ResponseLut {
        ResponseLut::new(&ColorResponse {
            gain_rgb: Vec3::ONE,
            gamma: 2.2,
            contrast: 1.0,
        })
    }

    #[test]
    fn box_hit_has_outward_normal() {
        let (t, n) = intersect_box(
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(0.0, 0.0, -1.0),
            Vec3::splat(0.1),
        )
        .unwrap();
        assert!((t - 0.9).abs() < 1e-5);
        assert_eq!(n, Vec3::Z);
        assert!(intersect_box(
            Vec3::new(0.5, 0.0, 1.0),
            Vec3::new(0.0, 0.0, -1.0),
            Vec3::splat(0.1)
        )
        .is_none());
    }

    #[test]
    fn cylinder_cap_and_side_hits() {
        let (t, n) = intersect_cylinder(
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(0.0, 0.0, -1.0),
            0.2,
            0.01,
        )
        .unwrap();
        assert!((t - 0.99).abs() < 1e-5 && n == Vec3::Z);
        let (t, n) = intersect_cylinder(
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(-1.0, 0.0, 0.0),
            0.2,
            0.01,
        )
        .unwrap();
        assert!((t - 0.8).abs() < 1e-5 && (n - Vec3::X).length() < 1e-5);
    }

    #[test]
    fn cube_is_centred_and_casts_a_shadow() {
        let pose = Pose::from_parts(Vec3::new(0.0, 0.0, 0.1), Rotation::IDENTITY);
        let cube = Prim::new(
            Shape::Box {
                half_extents_m: [0.025; 3],
            },
            &pose,
            Vec3::new(0.8, 0.1, 0.1),
            false,
        );
        let scene = Scene {
            prims: vec![cube],
            table: TableLook::plain(Vec3::splat(0.9)),
            plate_look: None,
        };
        let mut renderer = Renderer::new(100);
        let frame = renderer.render(&scene, &looking_down(0.4), &lut()).unwrap();
        let centre = frame.get(50, 50);
        assert!(centre[0] > 150 && centre[1] < 80, "{centre:?}");
        // The light comes from +x, +y: the shadow falls towards −x (image bottom), −y (image right).
        let mut darkest = (255u8, 0u32, 0u32);
        for y in 50..100 {
            for x in 50..100 {
                let p = frame.get(x, y);
                if p[1] < darkest.0 && p[0] < 200 {
                    darkest = (p[1], x, y);
                }
            }
        }
        assert!(darkest.0 < 170, "no shadow: {darkest:?}");
        let lit = frame.get(5, 5);
        assert!(lit[1] > 210, "table is not lit: {lit:?}");
    }

    #[test]
    fn grain_mottles_a_plain_table_and_plate_within_its_amplitude() {
        let render = |table: TableLook, plate: Option<Arc<Texture>>| {
            let plate_prim = Prim::new(
                Shape::Cylinder {
                    radius_m: 0.05,
                    half_height_m: 0.005,
                },
                &Pose::from_translation(Vec3::new(0.0, 0.0, 0.005)),
                Vec3::new(0.2, 0.6, 0.25),
                false,
            )
            .without_shadow()
            .textured();
            let scene = Scene {
                prims: vec![plate_prim],
                table,
                plate_look: plate,
            };
            let frame = Renderer::new(100)
                .render(&scene, &looking_down(0.3), &lut())
                .unwrap();
            // Green channel of a table pixel (a corner) and a plate pixel (the centre) region.
            let values = |x0: u32, y0: u32| -> Vec<i32> {
                (0..100)
                    .map(|k| frame.get(x0 + k % 10, y0 + k / 10)[1] as i32)
                    .collect()
            };
            (values(0, 0), values(45, 45))
        };
        let spread = |v: &[i32]| v.iter().max().unwrap() - v.iter().min().unwrap();
        let mean = |v: &[i32]| v.iter().sum::<i32>() as f32 / v.len() as f32;
        let plate = |grain: f32| Background::Plate {
            table_color: [0.9, 0.9, 0.88],
            color: [0.2, 0.6, 0.25],
            grain,
            radius_m: 0.05,
            thickness_m: 0.01,
            center_m: [0.0, 0.0],
        };
        let (uniform, mottled) = (plate(0.0), plate(0.08));
        let (table, plate) = render(uniform.table_look(), uniform.plate_look());
        assert!(uniform.plate_look().is_none());
        assert_eq!((spread(&table), spread(&plate)), (0, 0));
        let (g_table, g_plate) = render(mottled.table_look(), mottled.plate_look());
        for (g, u) in [(&g_table, &table), (&g_plate, &plate)] {
            assert!(spread(g) >= 3, "{g:?}");
            // ±8 % of the display colour, through the camera's response: a few tens of levels.
            let worst = g.iter().map(|v| (v - u[0]).abs()).max().unwrap();
            assert!(worst <= 30, "{worst} off {}", u[0]);
            assert!(
                (mean(g) - u[0] as f32).abs() < 6.0,
                "{} vs {}",
                mean(g),
                u[0]
            );
        }
    }

    #[test]
    fn four_lane_edge_rays_are_the_plain_rays_bit_for_bit() {
        let turns = [
            (Vec3::X, 0.3),
            (Vec3::new(1.0, 2.0, -0.5).normalize(), 2.1),
            (Vec3::Z, -1.2),
        ];
        for (axis, angle) in turns {
            let rotation = Rotation::from_axis_angle(axis, angle);
            let base = looking_down(0.3);
            let camera = Camera {
                right: rotation * base.right,
                up: rotation * base.up,
                forward: rotation * base.forward,
                tan_half_fov: 0.27,
                ..base
            };
            for col in [0usize, 17, 50, 99] {
                for row in [0usize, 33, 64, 99] {
                    let px = EDGE_SAMPLES.map(|[dx, _]| col as f32 + 0.5 + dx);
                    let py = EDGE_SAMPLES.map(|[_, dy]| row as f32 + 0.5 + dy);
                    let u = px.map(|p| camera.plane_u(p, 100.0));
                    let v = py.map(|p| camera.plane_v(p, 100.0));
                    for (k, lane) in camera.rays_through(u, v).into_iter().enumerate() {
                        let plain = camera.ray(px[k], py[k], 100.0);
                        assert_eq!(
                            lane.to_array().map(f32::to_bits),
                            plain.to_array().map(f32::to_bits),
                            "sample {k} of pixel ({col}, {row}) at turn {angle}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn edges_are_anti_aliased() {
        let pose = Pose::from_parts(Vec3::new(0.0, 0.0, 0.1), Rotation::from_rotation_z(0.3));
        let cube = Prim::new(
            Shape::Box {
                half_extents_m: [0.04; 3],
            },
            &pose,
            Vec3::new(0.0, 0.0, 0.0),
            false,
        );
        let scene = Scene {
            prims: vec![cube],
            table: TableLook::plain(Vec3::splat(1.0)),
            plate_look: None,
        };
        let frame = Renderer::new(100)
            .render(&scene, &looking_down(0.4), &lut())
            .unwrap();
        let intermediate = frame
            .pixels()
            .chunks(3)
            .filter(|p| p[0] > 30 && p[0] < 150)
            .count();
        assert!(intermediate > 20, "only {intermediate} blended edge pixels");
    }

    /// A box reaching behind the camera, seen from beside it.
    fn straddling_box() -> (Prim, Camera) {
        let pose = Pose::from_parts(Vec3::new(0.03, 0.06, 0.38), Rotation::from_rotation_z(0.4));
        let prim = Prim::new(
            Shape::Box {
                half_extents_m: [0.2, 0.02, 0.05],
            },
            &pose,
            Vec3::ONE,
            false,
        );
        (prim, looking_down(0.4))
    }

    #[test]
    fn clipped_bounds_cover_every_hit_and_skip_what_is_behind() {
        let (prim, camera) = straddling_box();
        let r = camera.bounds(&prim, 100.0);
        let candidate = Candidate::new(0, &prim, &camera, 100.0);
        assert_eq!(candidate.rect, r);
        assert!(
            r[1] - r[0] < 1e8,
            "a box behind the camera plane was not clipped: {r:?}"
        );
        let mut hits = 0;
        for row in 0..100 {
            for col in 0..100 {
                let (px, py) = (col as f32 + 0.5, row as f32 + 0.5);
                let packed = candidate.holds(Vec4::new(px, -px, py, -py));
                assert_eq!(packed, holds(r, px, py), "the packed test at ({px}, {py})");
                if prim
                    .intersect(camera.eye, camera.ray(px, py, 100.0))
                    .is_some()
                {
                    hits += 1;
                    assert!(holds(r, px, py), "({px}, {py}) outside {r:?}");
                }
            }
        }
        assert!(hits > 100, "the box covers only {hits} pixels");
        let behind = Prim::new(
            Shape::Sphere { radius_m: 0.05 },
            &Pose::from_translation(Vec3::new(0.0, 0.0, 0.6)),
            Vec3::ONE,
            false,
        );
        let r = camera.bounds(&behind, 100.0);
        assert!(r[0] > r[1], "a primitive behind the camera gets {r:?}");
    }

    #[test]
    fn footprint_rectangles_hold_every_pixel_whose_table_point_is_in_the_footprint() {
        let (prim, _) = straddling_box();
        // A camera low and slanted, so part of the footprint lies behind the camera plane.
        let camera = Camera {
            eye: Vec3::new(-0.3, 0.0, 0.12),
            right: Vec3::new(0.0, -1.0, 0.0),
            up: Vec3::new(0.5, 0.0, 0.866_025_4),
            forward: Vec3::new(0.866_025_4, 0.0, -0.5),
            tan_half_fov: 0.5,
            pixel_angle: 0.01,
        };
        let scene = Scene {
            prims: vec![prim],
            table: TableLook::plain(Vec3::ONE),
            plate_look: None,
        };
        let mut renderer = Renderer::new(100);
        renderer.render(&scene, &camera, &lut()).unwrap();
        let footprint = prim.shadow_footprint(LIGHT);
        let r = renderer.cull.footprint_rects[0];
        let mut inside = 0;
        for row in 0..100 {
            for col in 0..100 {
                let (px, py) = (col as f32 + 0.5, row as f32 + 0.5);
                let dir = camera.ray(px, py, 100.0);
                if dir.z >= 0.0 {
                    continue;
                }
                let p = camera.eye + dir * (-camera.eye.z / dir.z);
                let [x0, x1, y0, y1] = footprint;
                if p.x >= x0 && p.x <= x1 && p.y >= y0 && p.y <= y1 {
                    inside += 1;
                    assert!(holds(r, px, py), "({px}, {py}) outside {r:?}");
                }
            }
        }
        assert!(inside > 100, "only {inside} pixels see the footprint");
    }

    #[test]
    fn shadow_receivers_list_every_caster_that_shades_them() {
        // A tall box beside a low one, towards the light: the tall one shades the low one.
        let white_at = |shape: Shape, center: Vec3| {
            Prim::new(shape, &Pose::from_translation(center), Vec3::ONE, false)
        };
        let low = white_at(
            Shape::Box {
                half_extents_m: [0.03, 0.03, 0.01],
            },
            Vec3::new(0.0, 0.0, 0.01),
        );
        let tall = white_at(
            Shape::Box {
                half_extents_m: [0.01, 0.01, 0.08],
            },
            Vec3::new(0.04, 0.03, 0.08),
        );
        let far = white_at(
            Shape::Sphere { radius_m: 0.02 },
            Vec3::new(-0.3, -0.3, 0.02),
        );
        let scene = Scene {
            prims: vec![low, tall, far],
            table: TableLook::plain(Vec3::ONE),
            plate_look: None,
        };
        let mut renderer = Renderer::new(100);
        renderer.render(&scene, &looking_down(0.5), &lut()).unwrap();
        let [start, end] = renderer.cull.receiver_ranges[0];
        let listed: Vec<u16> = renderer.cull.receiver_casters[start as usize..end as usize]
            .iter()
            .map(|c| c.prim)
            .collect();
        assert_eq!(listed, vec![1], "the low box's casters");
        let mut shaded = 0;
        for i in 0..=60 {
            for j in 0..=60 {
                let point = Vec3::new(-0.03 + 0.001 * i as f32, -0.03 + 0.001 * j as f32, 0.0201);
                if tall.intersect(point, LIGHT).is_some() {
                    shaded += 1;
                }
            }
        }
        assert!(
            shaded > 10,
            "the tall box shades {shaded} points of the low one's top"
        );
    }

    #[test]
    fn light_bounds_hold_every_shadow_ray_that_meets_the_caster() {
        let (prim, _) = straddling_box();
        let bounds = prim.light_bounds();
        let caster = Caster::new(0, &prim);
        let (mut blocked, mut rejected) = (0, 0);
        for i in 0..60 {
            for j in 0..60 {
                for z in [0.0, 0.1, 0.3] {
                    let point = Vec3::new(-0.6 + 0.02 * i as f32, -0.6 + 0.02 * j as f32, z);
                    let (u, v, l) = light_coordinates(point);
                    let may = bounds.may_block((u, v, l));
                    assert_eq!(
                        caster.may_block(Vec4::new(u, -u, v, -v), l),
                        may,
                        "the packed test disagrees at {point:?}"
                    );
                    let hit = prim.intersect(point, LIGHT);
                    assert_eq!(
                        caster.blocks(&prim, point),
                        hit.is_some(),
                        "the caster's precomputed light direction disagrees at {point:?}"
                    );
                    if hit.is_some() {
                        blocked += 1;
                        assert!(may, "{point:?} is shadowed but outside the bounds");
                    } else if !may {
                        rejected += 1;
                    }
                }
            }
        }
        assert!(
            blocked > 50 && rejected > 5000,
            "{blocked} blocked, {rejected} rejected"
        );
    }
}
