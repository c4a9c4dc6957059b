//! [`Shape`]: the geometry of every solid the simulator knows, from the task file (objects) and
//! the embodiments (finger and palm parts) to the physics colliders and the renderer's primitives.
//!
//! A shape is centred on the origin of its own frame (x forward, y left, z up when the body
//! stands upright); what hangs off it for one use (a pose, a colour, a density) stays with that
//! use: [`crate::ObjectSpec`], the physics' body description, the renderer's primitive.
use rapier3d::math::Vec3;

/// The geometry of a solid, in its own frame, in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// A box (`shape = "box"` in task files, with `size_m` its full size).
    Box {
        /// Half of the size along x, y and z, metres.
        half_extents_m: [f32; 3],
    },
    /// A sphere (finger tips; task files have no spelling for it).
    Sphere {
        /// Radius, metres.
        radius_m: f32,
    },
    /// An upright cylinder along z (`shape = "cylinder"` in task files, with `size_m` =
    /// (diameter, diameter, height)).
    Cylinder {
        /// Radius, metres.
        radius_m: f32,
        /// Half the height, metres.
        half_height_m: f32,
    },
}

impl Shape {
    /// Full size (x, y, z) of the shape's bounding box, metres: what task files call `size_m`.
    pub fn size_m(&self) -> [f32; 3] {
        (self.half_extents() * 2.0).to_array()
    }

    /// Half extents of the shape's bounding box in its own frame.
    pub(crate) fn half_extents(&self) -> Vec3 {
        match *self {
            Shape::Box { half_extents_m } => Vec3::from(half_extents_m),
            Shape::Sphere { radius_m } => Vec3::splat(radius_m),
            Shape::Cylinder {
                radius_m,
                half_height_m,
            } => Vec3::new(radius_m, radius_m, half_height_m),
        }
    }

    /// Half the height of the shape: its centre's height when it rests upright.
    pub(crate) fn half_height_m(&self) -> f32 {
        match *self {
            Shape::Box { half_extents_m } => half_extents_m[2],
            Shape::Sphere { radius_m } => radius_m,
            Shape::Cylinder { half_height_m, .. } => half_height_m,
        }
    }

    /// Whether a point (in the shape's frame) lies over its top face, seen from above.
    pub(crate) fn covers_xy(&self, point_in_shape: Vec3) -> bool {
        match *self {
            Shape::Box { half_extents_m } => {
                point_in_shape.x.abs() <= half_extents_m[0]
                    && point_in_shape.y.abs() <= half_extents_m[1]
            }
            Shape::Sphere { radius_m } | Shape::Cylinder { radius_m, .. } => {
                point_in_shape.x.hypot(point_in_shape.y) <= radius_m
            }
        }
    }

    /// Radius of the circle that bounds the shape's footprint on the table.
    pub(crate) fn footprint_radius_m(&self) -> f32 {
        match *self {
            Shape::Box {
                half_extents_m: [x, y, _],
            } => (x * x + y * y).sqrt(),
            Shape::Sphere { radius_m } | Shape::Cylinder { radius_m, .. } => radius_m,
        }
    }

    /// Radius of the sphere around the shape's centre that bounds it.
    pub(crate) fn bounding_radius_m(&self) -> f32 {
        match *self {
            Shape::Box { half_extents_m } => Vec3::from(half_extents_m).length(),
            Shape::Sphere { radius_m } => radius_m,
            Shape::Cylinder {
                radius_m,
                half_height_m,
            } => (radius_m * radius_m + half_height_m * half_height_m).sqrt(),
        }
    }

    /// Volume, cubic metres.
    pub(crate) fn volume_m3(&self) -> f32 {
        match *self {
            Shape::Box {
                half_extents_m: [x, y, z],
            } => 8.0 * x * y * z,
            Shape::Sphere { radius_m: r } => 4.0 / 3.0 * std::f32::consts::PI * r * r * r,
            Shape::Cylinder {
                radius_m: r,
                half_height_m,
            } => std::f32::consts::PI * r * r * 2.0 * half_height_m,
        }
    }

    /// Distance from `point_in_shape` (in the shape's frame) to the shape's surface (0 inside).
    pub(crate) fn distance_to_surface_m(&self, point_in_shape: Vec3) -> f32 {
        match *self {
            Shape::Box { half_extents_m } => (point_in_shape.abs() - Vec3::from(half_extents_m))
                .max(Vec3::ZERO)
                .length(),
            Shape::Sphere { radius_m } => (point_in_shape.length() - radius_m).max(0.0),
            Shape::Cylinder {
                radius_m,
                half_height_m,
            } => {
                let radial = (point_in_shape.x.hypot(point_in_shape.y) - radius_m).max(0.0);
                let axial = (point_in_shape.z.abs() - half_height_m).max(0.0);
                radial.hypot(axial)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounding_box_and_heights_of_each_shape() {
        let cube = Shape::Box {
            half_extents_m: [0.03, 0.02, 0.025],
        };
        assert_eq!(cube.size_m(), [0.06, 0.04, 0.05]);
        assert_eq!(cube.half_height_m(), 0.025);
        let can = Shape::Cylinder {
            radius_m: 0.02,
            half_height_m: 0.05,
        };
        assert_eq!(can.half_extents(), Vec3::new(0.02, 0.02, 0.05));
        assert_eq!(can.footprint_radius_m(), 0.02);
        let ball = Shape::Sphere { radius_m: 0.01 };
        assert_eq!(ball.size_m(), [0.02; 3]);
        assert_eq!(ball.half_height_m(), 0.01);
        assert!((cube.footprint_radius_m() - 0.036_055_5).abs() < 1e-6);
        assert!((cube.bounding_radius_m() - 0.043_874_8).abs() < 1e-6);
    }

    #[test]
    fn volumes_follow_the_textbook_formulas() {
        let cube = Shape::Box {
            half_extents_m: [0.5; 3],
        };
        assert!((cube.volume_m3() - 1.0).abs() < 1e-6);
        let ball = Shape::Sphere { radius_m: 1.0 };
        assert!((ball.volume_m3() - 4.188_79).abs() < 1e-4);
        let can = Shape::Cylinder {
            radius_m: 1.0,
            half_height_m: 0.5,
        };
        assert!((can.volume_m3() - std::f32::consts::PI).abs() < 1e-5);
    }

    #[test]
    fn surface_distance_is_zero_inside_and_euclidean_outside() {
        let cube = Shape::Box {
            half_extents_m: [0.1; 3],
        };
        assert_eq!(cube.distance_to_surface_m(Vec3::new(0.05, 0.0, 0.0)), 0.0);
        assert!((cube.distance_to_surface_m(Vec3::new(0.4, 0.5, 0.0)) - 0.5).abs() < 1e-6);
        let can = Shape::Cylinder {
            radius_m: 0.1,
            half_height_m: 0.2,
        };
        assert!((can.distance_to_surface_m(Vec3::new(0.0, 0.3, 0.0)) - 0.2).abs() < 1e-6);
        assert!((can.distance_to_surface_m(Vec3::new(0.0, 0.0, 0.5)) - 0.3).abs() < 1e-6);
        let ball = Shape::Sphere { radius_m: 0.1 };
        assert!((ball.distance_to_surface_m(Vec3::new(0.0, 0.0, 0.4)) - 0.3).abs() < 1e-6);
    }
}
