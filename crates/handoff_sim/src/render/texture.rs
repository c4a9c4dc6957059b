//! Procedural table cloths baked once into prefiltered textures: floral prints, and the faint
//! mottling of plain surfaces.
//!
//! A print is two layers of flowers on jittered grids; each flower is a petal-shaped radial
//! function `r < R (0.35 + 0.65 |cos(n θ / 2)|)` around a small centre disc. Every texel averages
//! a 3×3 grid of samples so the texture is already anti-aliased at the camera's pixel footprint.
use crate::task::FloralPalette;
use rapier3d::math::Vec3;
use std::sync::{Arc, OnceLock};

/// Half the side of the square area the texture covers, metres (beyond it the edge texels repeat).
const HALF_EXTENT_M: f32 = 0.85;
/// Texel size, metres.
const TEXEL_M: f32 = 0.003;
/// Grid cell of the large flowers, metres.
const CELL_M: f32 = 0.065;

/// One mip level: a square of texels, stored as the square root of linear colour in bytes
/// (4 a texel, so the cloth stays small in cache and dark colours keep their precision).
#[derive(Debug)]
struct Level {
    side: usize,
    texels_per_m: f32,
    texels: Vec<[u8; 4]>,
}

/// A baked RGB texture over the table with a few mip levels (each half the resolution of the
/// previous one), so distant table points read a prefiltered, cache-friendly level.
#[derive(Debug)]
pub(crate) struct Texture {
    levels: Vec<Level>,
}

/// `a + (b − a)·w/256` for each byte of two packed RGBA texels, `w` in 0..=256.
#[inline]
fn lerp_packed(a: u32, b: u32, w: u32) -> u32 {
    const EVEN: u32 = 0x00ff_00ff;
    let mix = |a: u32, b: u32| ((a * (256 - w) + b * w) >> 8) & EVEN;
    mix(a & EVEN, b & EVEN) | (mix((a >> 8) & EVEN, (b >> 8) & EVEN) << 8)
}

/// Number of mip levels.
const LEVELS: usize = 4;

fn encode(c: Vec3) -> [u8; 4] {
    let q = |v: f32| (v.max(0.0).sqrt() * 255.0).round().min(255.0) as u8;
    [q(c.x), q(c.y), q(c.z), 0]
}

#[inline]
fn decode(t: [u8; 4]) -> Vec3 {
    Vec3::new(t[0] as f32, t[1] as f32, t[2] as f32)
}

impl Texture {
    /// The colour at table point (x, y) seen with a pixel footprint of `footprint_m` metres.
    #[inline]
    pub fn sample(&self, x: f32, y: f32, footprint_m: f32) -> Vec3 {
        let mut level = 0;
        let mut texel = TEXEL_M * 1.5;
        while level + 1 < self.levels.len() && footprint_m > texel {
            level += 1;
            texel *= 2.0;
        }
        self.levels[level].sample(x, y)
    }
}

impl Level {
    /// Bilinear sample in fixed point: two channels at a time in one `u32` (red and blue in the
    /// even bytes, green in an odd byte), 8-bit weights.
    #[inline]
    fn sample(&self, x: f32, y: f32) -> Vec3 {
        let max = (self.side - 1) as f32;
        let u = ((x + HALF_EXTENT_M) * self.texels_per_m - 0.5).clamp(0.0, max);
        let v = ((y + HALF_EXTENT_M) * self.texels_per_m - 0.5).clamp(0.0, max);
        let (i, j) = (u as u32 as usize, v as u32 as usize);
        let fu = ((u - i as f32) * 256.0) as u32;
        let fv = ((v - j as f32) * 256.0) as u32;
        let i1 = (i + 1).min(self.side - 1);
        let j1 = (j + 1).min(self.side - 1);
        // Rows run along x and each row along y, the direction in which neighbouring pixels of
        // an image row move across the table, so consecutive pixels read neighbouring texels.
        let (row0, row1) = (i * self.side, i1 * self.side);
        let texel = |k: usize| u32::from_le_bytes(self.texels[k]);
        let near = lerp_packed(texel(row0 + j), texel(row0 + j1), fv);
        let far = lerp_packed(texel(row1 + j), texel(row1 + j1), fv);
        let [r, g, b, _] = lerp_packed(near, far, fu).to_le_bytes();
        let root = Vec3::new(r as f32, g as f32, b as f32) * (1.0 / 255.0);
        root * root
    }

    /// The next coarser level: each texel averages a 2×2 block (in linear colour).
    fn halved(&self) -> Level {
        let side = self.side / 2;
        let mut texels = Vec::with_capacity(side * side);
        for j in 0..side {
            for i in 0..side {
                let at = |di: usize, dj: usize| {
                    let root = decode(self.texels[(2 * j + dj) * self.side + 2 * i + di]) / 255.0;
                    root * root
                };
                texels.push(encode((at(0, 0) + at(1, 0) + at(0, 1) + at(1, 1)) * 0.25));
            }
        }
        Level {
            side,
            texels_per_m: self.texels_per_m * 0.5,
            texels,
        }
    }
}

/// The floral texture of `palette` (baked on first use, then shared).
pub(crate) fn floral(palette: FloralPalette) -> Arc<Texture> {
    static CACHE: [OnceLock<Arc<Texture>>; 3] = [OnceLock::new(), OnceLock::new(), OnceLock::new()];
    CACHE[palette.cache_slot()]
        .get_or_init(|| Arc::new(bake(|x, y| print_color(palette, x, y))))
        .clone()
}

/// A plain surface of display colour `color` whose brightness varies by up to `grain` (a
/// fraction) in a static mottling ([`mottle`]); `salt` picks the pattern. Baked on first use of
/// each (colour, grain, salt), then shared.
pub(crate) fn mottled(color: [f32; 3], grain: f32, salt: u32) -> Arc<Texture> {
    type Key = ([u32; 3], u32, u32);
    static CACHE: std::sync::Mutex<Vec<(Key, Arc<Texture>)>> = std::sync::Mutex::new(Vec::new());
    let key = (color.map(f32::to_bits), grain.to_bits(), salt);
    // A poisoned cache only means another thread panicked while baking: its entries are whole.
    let mut cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, texture)) = cache.iter().find(|(k, _)| *k == key) {
        return texture.clone();
    }
    let base = Vec3::from(color);
    let texture = Arc::new(bake(|x, y| base * (1.0 + grain * mottle(x, y, salt))));
    cache.push((key, texture.clone()));
    texture
}

/// A smooth pseudo-random field in [-1, 1] over the table: value noise at two scales (4 cm and
/// 1.3 cm cells, weighted 0.65 / 0.35).
pub(crate) fn mottle(x: f32, y: f32, salt: u32) -> f32 {
    0.65 * value_noise(x / 0.04, y / 0.04, salt)
        + 0.35 * value_noise(x / 0.013, y / 0.013, salt ^ 0x6d2b)
}

/// Value noise: pseudo-random values in [-1, 1] at integer lattice points, blended with a
/// smoothstep between them.
fn value_noise(x: f32, y: f32, salt: u32) -> f32 {
    let (fx, fy) = (x.floor(), y.floor());
    let (i, j) = (fx as i32, fy as i32);
    let smooth = |t: f32| t * t * (3.0 - 2.0 * t);
    let (u, v) = (smooth(x - fx), smooth(y - fy));
    let at = |di: i32, dj: i32| 2.0 * unit(hash(i + di, j + dj, salt), 0) - 1.0;
    let near = at(0, 0) + (at(1, 0) - at(0, 0)) * u;
    let far = at(0, 1) + (at(1, 1) - at(0, 1)) * u;
    near + (far - near) * v
}

/// Bakes the display-referred colour function `color(x, y)` of the table into a texture.
fn bake(color: impl Fn(f32, f32) -> Vec3) -> Texture {
    // An even side (a multiple of 2^LEVELS) so every level covers the same square.
    let side = ((2.0 * HALF_EXTENT_M / TEXEL_M) as usize).next_multiple_of(1 << LEVELS);
    let mut texels = Vec::with_capacity(side * side);
    for i in 0..side {
        for j in 0..side {
            texels.push(encode(texel(&color, i, j)));
        }
    }
    let mut levels = vec![Level {
        side,
        texels_per_m: side as f32 / (2.0 * HALF_EXTENT_M),
        texels,
    }];
    while levels.len() < LEVELS {
        let next = levels[levels.len() - 1].halved();
        levels.push(next);
    }
    Texture { levels }
}

fn texel(color: &impl Fn(f32, f32) -> Vec3, i: usize, j: usize) -> Vec3 {
    let mut sum = Vec3::ZERO;
    for sj in 0..3 {
        for si in 0..3 {
            let x = (i as f32 + (si as f32 + 0.5) / 3.0) * TEXEL_M - HALF_EXTENT_M;
            let y = (j as f32 + (sj as f32 + 0.5) / 3.0) * TEXEL_M - HALF_EXTENT_M;
            sum += srgb_to_linear(color(x, y));
        }
    }
    sum / 9.0
}

/// The printed colour (display-referred) at table point (x, y).
fn print_color(palette: FloralPalette, x: f32, y: f32) -> Vec3 {
    let big = flower_layer(palette, x, y, CELL_M, 0.019, 0.026, 0x51ed);
    if let Some(c) = big {
        return c;
    }
    let half = 0.5 * CELL_M;
    let small = flower_layer(palette, x + half, y + half, CELL_M, 0.007, 0.011, 0xbeef);
    small.unwrap_or_else(|| palette.base_color())
}

/// The colour of the flower covering (x, y) in a grid of `cell`-sized cells, if any.
fn flower_layer(
    palette: FloralPalette,
    x: f32,
    y: f32,
    cell: f32,
    r_min: f32,
    r_max: f32,
    salt: u32,
) -> Option<Vec3> {
    let (ci, cj) = ((x / cell).floor() as i32, (y / cell).floor() as i32);
    let h = hash(ci, cj, salt);
    let radius = r_min + (r_max - r_min) * unit(h, 0);
    let slack = (0.5 * cell - radius).max(0.0);
    let cx = (ci as f32 + 0.5) * cell + slack * (2.0 * unit(h, 1) - 1.0);
    let cy = (cj as f32 + 0.5) * cell + slack * (2.0 * unit(h, 2) - 1.0);
    let (dx, dy) = (x - cx, y - cy);
    let r = (dx * dx + dy * dy).sqrt();
    if r > radius {
        return None;
    }
    if r < 0.22 * radius {
        return Some(palette.center_color());
    }
    let petals = 5.0 + (unit(h, 3) * 2.0).floor();
    let theta = dy.atan2(dx) + unit(h, 4) * std::f32::consts::TAU;
    let edge = radius * (0.35 + 0.65 * (0.5 * petals * theta).cos().abs());
    (r < edge).then(|| palette.petal_color(unit(h, 5), r / radius))
}

/// The printed colours of each palette (display-referred RGB).
impl FloralPalette {
    /// Index of the palette's baked texture in the cache.
    fn cache_slot(self) -> usize {
        match self {
            FloralPalette::Rainbow => 0,
            FloralPalette::Green => 1,
            FloralPalette::Blue => 2,
        }
    }

    /// The cloth between the flowers.
    fn base_color(self) -> Vec3 {
        match self {
            FloralPalette::Rainbow => Vec3::new(0.94, 0.91, 0.82),
            FloralPalette::Green => Vec3::new(0.80, 0.89, 0.74),
            FloralPalette::Blue => Vec3::new(0.80, 0.86, 0.96),
        }
    }

    /// The disc at a flower's centre.
    fn center_color(self) -> Vec3 {
        match self {
            FloralPalette::Rainbow => Vec3::new(0.98, 0.85, 0.20),
            FloralPalette::Green => Vec3::new(0.93, 0.90, 0.45),
            FloralPalette::Blue => Vec3::new(0.95, 0.95, 0.98),
        }
    }

    /// A petal colour: `pick` in [0, 1) chooses from the palette, `radial` in [0, 1] darkens
    /// the tips.
    fn petal_color(self, pick: f32, radial: f32) -> Vec3 {
        let color = match self {
            FloralPalette::Rainbow => hue(pick),
            FloralPalette::Green => choose(
                pick,
                &[
                    [0.13, 0.52, 0.20],
                    [0.42, 0.68, 0.14],
                    [0.08, 0.38, 0.26],
                    [0.62, 0.76, 0.28],
                ],
            ),
            FloralPalette::Blue => choose(
                pick,
                &[
                    [0.10, 0.20, 0.68],
                    [0.30, 0.42, 0.86],
                    [0.42, 0.28, 0.74],
                    [0.12, 0.50, 0.80],
                ],
            ),
        };
        color * (1.0 - 0.18 * radial)
    }
}

fn choose(pick: f32, colors: &[[f32; 3]]) -> Vec3 {
    let i = ((pick * colors.len() as f32) as usize).min(colors.len() - 1);
    Vec3::from(colors[i])
}

/// A saturated colour of hue `h` in [0, 1).
fn hue(h: f32) -> Vec3 {
    let f = |n: f32| {
        let k = (n + h * 6.0) % 6.0;
        0.9 - 0.75 * (k.min(4.0 - k).clamp(0.0, 1.0))
    };
    Vec3::new(f(5.0), f(3.0), f(1.0))
}

/// Display colour to linear reflectance (gamma 2.2).
pub(crate) fn srgb_to_linear(c: Vec3) -> Vec3 {
    Vec3::new(c.x.powf(2.2), c.y.powf(2.2), c.z.powf(2.2))
}

fn hash(i: i32, j: i32, salt: u32) -> u32 {
    let mut h = (i as u32).wrapping_mul(0x8da6_b343)
        ^ (j as u32).wrapping_mul(0xd816_3841)
        ^ salt.wrapping_mul(0xcb1a_b31f);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^ (h >> 15)
}

/// The `k`-th pseudo-random number in [0, 1) drawn from hash `h`.
fn unit(h: u32, k: u32) -> f32 {
    let mut x = h ^ k.wrapping_mul(0x9e37_79b9);
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    (x >> 8) as f32 / (1u32 << 24) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn palettes_differ_and_have_flowers() {
        let mut means = Vec::new();
        for palette in [
            FloralPalette::Rainbow,
            FloralPalette::Green,
            FloralPalette::Blue,
        ] {
            let mut flowered = 0;
            let mut mean = Vec3::ZERO;
            for k in 0..2000 {
                let (x, y) = ((k % 50) as f32 * 0.0071, (k / 50) as f32 * 0.0067);
                let c = print_color(palette, x, y);
                flowered += usize::from((c - palette.base_color()).length() > 0.05);
                mean += c / 2000.0;
            }
            assert!(
                (300..1700).contains(&flowered),
                "{palette:?}: {flowered} flower samples"
            );
            means.push(mean);
        }
        assert!((means[1] - means[2]).length() > 0.1);
    }

    #[test]
    fn sample_is_continuous() {
        let t = floral(FloralPalette::Green);
        let a = t.sample(0.1, 0.1, 0.002);
        let b = t.sample(0.1001, 0.1, 0.002);
        assert!((a - b).length() < 0.2);
        // Coarse levels average to about the same colour as the fine one.
        let mean = |footprint: f32| {
            (0..400)
                .map(|k| t.sample((k % 20) as f32 * 0.01, (k / 20) as f32 * 0.01, footprint))
                .sum::<Vec3>()
                / 400.0
        };
        assert!((mean(0.002) - mean(0.05)).length() < 0.05);
    }
}
