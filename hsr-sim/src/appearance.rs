//! Colours of the rendered views: table textures, DLO shading, the transparent tube.
//!
//! A small, deterministic shading model evaluated once per pixel on the renderer's first hits
//! ([`PixelHit`]); no allocation per pixel, single-threaded. Everything is computed in linear
//! RGB and encoded to 8-bit sRGB at the end. All numbers below are the model's.
//!
//! # Light
//! - One fixed ceiling light, a directional source towards `(−0.2, 0.3, 1)` (from above, a little
//!   behind the robot and to its left), irradiance 0.72, angular size ≈ 0.04 rad (penumbra);
//! - a hemispherical ambient term 0.32 (sky), on the DLO weighted by `0.6 + 0.4·n_z`, plus light
//!   bounced off the table onto its lower half (`0.5·(0.5 − 0.5·n_z)` × the table's radiance);
//! - an environment for reflections: dim walls and a brighter ceiling above the horizon
//!   (`0.06 + 0.3·r_z²`), the table's mean radiance below it.
//!
//! The table top and the floor are Lambertian: `albedo · (0.72·l_z·(1 − shadow) + 0.32·(1 − ao))`.
//! The shadows of the DLO and its attachments on the table and their ambient occlusion are
//! rasterised once per call into a 1-mm map over the table (8-mm segments of the centreline
//! projected along the light; opacity 1 for the cable, 0.9 for the roller clamps, 0.15 for the
//! clear tube and 0.2 for the drip chamber, most of whose light passes; occlusion
//! `0.55·(r/d)²·max(opacity, 0.3)` out to 4 radii). The table top shadows the floor.
//!
//! # Textures (functions of the point on the table top, m; value noise written here)
//! - **Black cotton**: albedo ≈ sRGB 27 (linear 0.0105), ±9 % and ±5 % mottling at 9 and 3 cm,
//!   fibre noise (±22 %, 1.6 mm) and warp threads (±12 %, 1.2 mm across), a faint sheen towards
//!   grazing views (up to +60 %).
//! - **Wood-grain laminate**: grain along the table's x axis; growth bands ≈ 7.7 mm apart across
//!   the grain, their spacing varied and their lines waved by noise, each band with its own
//!   contrast and tone, darkening gradually into a sharp late-wood edge; long thin pore streaks;
//!   mean ≈ sRGB (188, 148, 105).
//! - **Patterned tablecloth**: 2.6-cm cells, the pattern rotated by up to ±6° and shifted by the
//!   seed; a cream, white or pale-grey ground per cell, one five-petal flower per cell (red,
//!   orange, yellow, blue, pink, purple, teal or white, 0.27–0.44 of the cell in radius, with a
//!   grey outline and a yellow or brown heart), green leaves at most cell corners and small dots
//!   of several colours (black, red, blue, grey) on a lattice three times finer: dense and
//!   saturated, with white and grey elements.
//! - **Floor**: mid grey (linear 0.16 ≈ sRGB 110) with mild mottling (±10 % at 11 cm).
//!
//! Detail finer than about two pixels' footprint on the surface is faded out (a cheap band
//! limit, so that the weave does not alias, evaluated only where it shows). The noise is value
//! noise on a fixed 512 × 512 lattice of hashed bytes, shifted per octave and seed.
//!
//! # DLOs
//! The strands' and attachments' axis at a hit (from the centreline samples) gives the impact
//! parameter `b` of the pixel's ray in the cross-section (0 on the axis, 1 at the silhouette).
//! - **Cable**: matte grey-white PVC, albedo (0.78, 0.78, 0.76), Lambert + a soft lobe
//!   (σ = 0.3 rad, k_s = 0.15).
//! - **Roller clamps**: white opaque plastic, albedo (0.72, 0.74, 0.72), lobe σ = 0.2, k_s = 0.25
//!   (real ones are often clear or white; white makes them the visible part, as in photographs).
//! - **Clear tube and drip chamber** (hollow, n = 1.5): the colour of what lies behind, traced on
//!   from the hit to the table (or floor) with the ray bent towards the axis by `k·n_t` (`n_t` the
//!   normal's component across the ray; k = 0.3 ≈ 1 − 1/n through the hollow core, 0.45 through
//!   the wall), times a transmission `(1 − F)·t` (t = 0.96 through the core, 0.65 through the wall
//!   only — the outer `1 − r_in/r_out` of the radius, r_in/r_out = 0.6 for the tube, 0.89 for the
//!   chamber — which gives the dark refraction rims) and a faint tint (tube (0.96, 0.98, 0.97),
//!   drip chamber bluish (0.84, 0.91, 1.0)); plus Schlick-Fresnel reflection of the environment
//!   (F₀ = 0.05; +0.15 in the wall zone, the inner wall's reflection) and a sharp highlight of the
//!   ceiling light (σ = 0.1 rad, k_s = 2.5) along the top. On black cloth the tube shows mainly
//!   as highlights and thin bright rims, on wood as faint lines, on the patterned cloth it nearly
//!   vanishes.
//!
//! Specular lobes are Gaussian in the angles between the normal and the half vector, along the
//! axis and across it; across, the lobe is widened by the normal's change over one pixel
//! (variance `Δθ²/12`, peak scaled to keep its energy), so that a highlight narrower than a
//! pixel is not lost between pixel centres. Pixels whose centre is within half a pixel of a
//! DLO's silhouette are blended with the background by their coverage `0.5 + distance`.
//!
//! # Camera
//! Vignetting `1 − 0.3·sin²θ` (θ the ray's angle to the optical axis), sRGB encoding, and
//! sensor noise: triangular, ±2.5 levels, a hash of the pixel and the scene seed.
//!
//! Not modelled: strands seen through a clear tube (the trace goes on to the table), shadows of
//! strands on strands, the table's edge band and legs.

use std::sync::OnceLock;

use dlo_core::grid::Grid;
use dlo_core::pose::{CameraOptical, Pose, World};
use nalgebra::{Matrix3, Point3, Vector3};

use crate::layout::{AttachmentKind, Scene, Texture};
use crate::render::{PixelHit, Renderer, Surface};
use crate::scene::STEP_M;

type V3 = Vector3<f32>;

/// Direction towards the ceiling light (normalised on use).
const LIGHT_TOWARDS: [f32; 3] = [-0.2, 0.3, 1.0];
/// Irradiance of the ceiling light on a surface facing it.
const KEY: f32 = 0.72;
/// Ambient (sky) irradiance on an upward surface.
const AMBIENT: f32 = 0.32;
/// Angular size of the light, rad (shadow penumbra per metre of height).
const LIGHT_SIZE_RAD: f32 = 0.04;
/// Fresnel reflectance at normal incidence of the clear plastic.
const F0_CLEAR: f32 = 0.05;
/// Vignetting strength.
const VIGNETTE: f32 = 0.3;
/// Sensor noise amplitude, 8-bit levels.
const NOISE_LEVELS: f32 = 2.5;
/// Shadow map cell, m.
const SHADOW_CELL_M: f32 = 0.001;
/// Maximum ambient occlusion next to a DLO resting on the table.
const AO_MAX: f32 = 0.55;

/// Shades every pixel's first hit into an RGB image.
pub fn shade(
    renderer: &Renderer,
    world_from_camera: &Pose<World, CameraOptical>,
    scene: &Scene,
    hits: &Grid<PixelHit>,
) -> Grid<[u8; 3]> {
    let shader = Shader::new(renderer, world_from_camera, scene);
    let (w, h) = (hits.width(), hits.height());
    let mut out = Vec::with_capacity(w * h);
    for v in 0..h {
        for u in 0..w {
            out.push(shader.pixel(u, v, hits.at(u, v)));
        }
    }
    Grid::from_vec(w, h, out).unwrap_or_else(|| Grid::filled(w, h, [0; 3]))
}

/// How a DLO part looks.
#[derive(Clone, Copy)]
enum Look {
    /// Opaque plastic: Lambert plus a soft lobe.
    Opaque { albedo: V3, ks: f32, sigma: f32 },
    /// Clear hollow plastic; `core` is r_in / r_out.
    Clear { tint: V3, core: f32 },
}

/// Everything one call needs, computed once.
struct Shader<'a> {
    renderer: &'a Renderer,
    scene: &'a Scene,
    rot: Matrix3<f32>,
    origin: V3,
    inv_fx: f32,
    light: V3,
    table_z: f32,
    table_c: (f32, f32),
    table_half: f32,
    texture: Texture,
    seed: u32,
    /// Seed of the sensor noise.
    noise_seed: u64,
    /// Seeded shift of the texture pattern, m.
    shift: (f32, f32),
    /// Rotation of the tablecloth's pattern (cos, sin).
    cloth_rot: (f32, f32),
    /// Tablecloth colours, linear.
    palette: [V3; 8],
    leaf: [V3; 2],
    dots: [V3; 4],
    cream: V3,
    pale: V3,
    white: V3,
    seam: V3,
    brown: V3,
    /// Mean radiance of the table top (what reflections below the horizon see).
    below: V3,
    shadow: ShadowMap,
    /// The value-noise lattice.
    noise: &'static [u8],
    /// Linear [0, 1] in 4096 steps → sRGB 0..255.
    lut: Vec<f32>,
}

impl<'a> Shader<'a> {
    fn new(
        renderer: &'a Renderer,
        world_from_camera: &Pose<World, CameraOptical>,
        scene: &'a Scene,
    ) -> Self {
        let rot = world_from_camera
            .rotation()
            .to_rotation_matrix()
            .into_inner()
            .cast::<f32>();
        let origin = world_from_camera.translation().cast::<f32>();
        let light = V3::from(LIGHT_TOWARDS).normalize();
        let seed = hash(
            scene.spec.seed as i32,
            (scene.spec.seed >> 32) as i32,
            0x51ed_270b,
        );
        let shift = (unit(hash(1, 2, seed)) * 0.5, unit(hash(3, 4, seed)) * 0.5);
        let angle = (unit(hash(5, 6, seed)) - 0.5) * 0.2;
        let table = &scene.table;
        let texture = scene.spec.texture;
        let below_albedo = match texture {
            Texture::Black => V3::repeat(0.011),
            Texture::Wood => V3::new(0.50, 0.30, 0.14),
            Texture::Tablecloth => V3::new(0.45, 0.38, 0.30),
        };
        let table_z = table.height_m as f32;
        let lut = (0..4096)
            .map(|i| {
                let x = i as f32 / 4095.0;
                let s = if x <= 0.003_130_8 {
                    12.92 * x
                } else {
                    1.055 * x.powf(1.0 / 2.4) - 0.055
                };
                s * 255.0
            })
            .collect();
        Self {
            renderer,
            scene,
            rot,
            origin,
            inv_fx: (1.0 / renderer.camera().fx()) as f32,
            light,
            table_z,
            table_c: (table.centre.x as f32, table.centre.y as f32),
            table_half: (table.side_m / 2.0) as f32,
            texture,
            seed,
            noise_seed: mix64(scene.spec.seed ^ 0x5eed_0f5e_4503),
            shift,
            cloth_rot: (angle.cos(), angle.sin()),
            palette: [
                srgb(200, 30, 40),   // red
                srgb(240, 120, 20),  // orange
                srgb(245, 200, 30),  // yellow
                srgb(30, 70, 170),   // blue
                srgb(235, 110, 160), // pink
                srgb(110, 40, 130),  // purple
                srgb(20, 140, 140),  // teal
                srgb(245, 245, 240), // white
            ],
            leaf: [srgb(40, 130, 50), srgb(110, 160, 40)],
            dots: [
                srgb(30, 30, 35),
                srgb(200, 40, 60),
                srgb(40, 90, 190),
                srgb(150, 150, 150),
            ],
            cream: srgb(238, 230, 212),
            pale: srgb(196, 199, 202),
            white: srgb(247, 247, 244),
            seam: srgb(120, 120, 125),
            brown: srgb(100, 60, 30),
            below: below_albedo * (KEY * light.z + AMBIENT),
            shadow: ShadowMap::new(scene, light),
            noise: noise_table(),
            lut,
        }
    }

    /// The colour of pixel `(u, v)`.
    fn pixel(&self, u: usize, v: usize, hit: &PixelHit) -> [u8; 3] {
        let rc = self.renderer.ray(u, v).cast::<f32>();
        let d = self.rot * rc;
        let fp = hit.range_m * self.inv_fx;
        let lin = match hit.surface {
            Surface::Nothing => V3::new(0.12, 0.12, 0.13),
            Surface::Table | Surface::Floor => {
                let p = self.origin + d * hit.range_m;
                if hit.surface == Surface::Table {
                    self.table_radiance(p.x, p.y, fp, d.z)
                } else {
                    self.floor_radiance(p.x, p.y, fp, d.z)
                }
            }
            Surface::Strand(k) => self.strand(usize::from(k), hit, d, fp),
            Surface::Attachment(k) => self.attachment(usize::from(k), hit, d, fp),
        };
        let vig = 1.0 - VIGNETTE * (1.0 - rc.z * rc.z);
        self.encode(lin * vig, u, v)
    }

    /// Linear RGB → sRGB bytes with sensor noise.
    fn encode(&self, c: V3, u: usize, v: usize) -> [u8; 3] {
        // Six bytes of one hash: two uniforms per channel, summed (triangular noise).
        let h = mix64(((v as u64) << 32 | u as u64) ^ self.noise_seed);
        let mut out = [0u8; 3];
        for (k, o) in out.iter_mut().enumerate() {
            let i = round_small(c[k].clamp(0.0, 1.0) * 4095.0);
            let n = (((h >> (16 * k)) & 255) + ((h >> (16 * k + 8)) & 255)) as f32 / 255.0 - 1.0;
            *o = round_small((self.lut[i] + n * NOISE_LEVELS).clamp(0.0, 255.0)) as u8;
        }
        out
    }

    /// Radiance of the table top at world (x, y).
    fn table_radiance(&self, x: f32, y: f32, fp: f32, dz: f32) -> V3 {
        let (tx, ty) = (x - self.table_c.0, y - self.table_c.1);
        let albedo = match self.texture {
            Texture::Black => self.black_cloth(tx, ty, fp, dz),
            Texture::Wood => self.wood(tx, ty, fp),
            Texture::Tablecloth => self.tablecloth(tx, ty, fp, dz),
        };
        let (shadow, ao) = self.shadow.sample(x, y);
        albedo * (KEY * self.light.z * (1.0 - shadow) + AMBIENT * (1.0 - ao))
    }

    /// Radiance of the floor at world (x, y): shadowed by the table top, darker under it.
    fn floor_radiance(&self, x: f32, y: f32, fp: f32, dz: f32) -> V3 {
        let s = self.seed.wrapping_add(40);
        let fp = fp / dz.abs().max(0.1);
        let k = 1.0
            + 0.1 * self.noise(x * 9.0, y * 9.0, s)
            + self.detail(0.06 * fade(0.004, fp), x * 250.0, y * 250.0, s + 2);
        let albedo = V3::new(0.16, 0.16, 0.155) * k;
        let lift = self.table_z / self.light.z;
        let (lx, ly) = (x + self.light.x * lift, y + self.light.y * lift);
        let lit = if self.on_table(lx, ly) { 0.0 } else { 1.0 };
        let ao = if self.on_table(x, y) { 0.45 } else { 0.0 };
        albedo * (KEY * self.light.z * lit + AMBIENT * (1.0 - ao))
    }

    #[inline]
    fn noise(&self, x: f32, y: f32, seed: u32) -> f32 {
        vnoise(self.noise, x, y, seed)
    }

    /// `weight · noise(x, y)`, skipped where the weight is zero (detail faded out).
    #[inline]
    fn detail(&self, weight: f32, x: f32, y: f32, seed: u32) -> f32 {
        if weight > 0.0 {
            weight * self.noise(x, y, seed)
        } else {
            0.0
        }
    }

    fn on_table(&self, x: f32, y: f32) -> bool {
        (x - self.table_c.0).abs() <= self.table_half
            && (y - self.table_c.1).abs() <= self.table_half
    }

    /// What is seen from `p` along `dir` (downwards): the table top, else the floor.
    fn background(&self, p: V3, dir: V3, fp: f32) -> V3 {
        let dz = dir.z.min(-1e-3);
        let t = (self.table_z - p.z) / dz;
        if t >= 0.0 {
            let q = p + dir * t;
            if self.on_table(q.x, q.y) {
                return self.table_radiance(q.x, q.y, fp, dz);
            }
        }
        let t = (-p.z / dz).max(0.0);
        let q = p + dir * t;
        self.floor_radiance(q.x, q.y, fp * 1.5, dz)
    }

    /// The environment seen along a reflected direction.
    fn environment(&self, r: V3) -> V3 {
        if r.z >= 0.0 {
            V3::repeat(0.06 + 0.3 * r.z * r.z)
        } else {
            self.below * (0.6 + 0.4 * (-r.z))
        }
    }

    fn black_cloth(&self, x: f32, y: f32, fp: f32, dz: f32) -> V3 {
        let s = self.seed;
        let (x, y) = (x + self.shift.0, y + self.shift.1);
        let fp_iso = fp / dz.abs().max(0.1);
        let low =
            0.09 * self.noise(x * 11.0, y * 11.0, s) + 0.05 * self.noise(x * 37.0, y * 37.0, s + 1);
        let fibre = self.detail(0.22 * fade(0.0016, fp_iso), x * 620.0, y * 620.0, s + 2);
        let warp = self.detail(0.12 * fade(0.0012, fp), x * 180.0, y * 830.0, s + 3);
        let g = 1.0 - dz.abs();
        let sheen = 1.0 + 0.6 * g * g;
        V3::new(0.0105, 0.0105, 0.0118) * ((1.0 + low + fibre + warp) * sheen)
    }

    fn wood(&self, x: f32, y: f32, fp: f32) -> V3 {
        let s = self.seed.wrapping_add(10);
        let (gx, gy) = (x + self.shift.0, y + self.shift.1);
        // Across-grain coordinate, gently waved along the grain.
        let warp = 0.012 * self.noise(gx * 3.0, gy * 6.0, s)
            + 0.004 * self.noise(gx * 11.0, gy * 22.0, s + 1);
        let w = gy + warp;
        // Growth bands ≈ 7.7 mm apart on average, of varying width and contrast.
        let rings = w * 130.0 + 2.0 * self.noise(gx * 0.8, w * 10.0, s + 2);
        let (ring, t) = split(rings);
        let hr = cheap_hash(ring, 7, s + 5);
        let strength = 0.35 + 0.65 * unit(hr);
        // Each band's own tone.
        let tone = 1.0 + 0.1 * (unit(hr.rotate_left(12)) - 0.5);
        let late = ramp(t, 0.35, 1.0 / 0.57);
        let band = late * late * (1.0 - ramp(t, 0.92, 1.0 / 0.08)) * strength;
        let band = 0.12 + (band - 0.12) * fade(0.0077, fp);
        // Pore streaks: long along the grain, thin across.
        let streak = self.detail(fade(0.0015, fp), gx * 12.0, gy * 650.0, s + 3);
        let light = V3::new(0.578, 0.352, 0.171);
        let dark = V3::new(0.305, 0.141, 0.053);
        light.lerp(&dark, 0.65 * band + 0.1 * streak + 0.08) * tone
    }

    fn tablecloth(&self, x: f32, y: f32, fp: f32, dz: f32) -> V3 {
        const CELL: f32 = 0.026;
        let s = self.seed.wrapping_add(20);
        let (c, sn) = self.cloth_rot;
        let (x0, y0) = (x + self.shift.0, y + self.shift.1);
        let (qx, qy) = (c * x0 - sn * y0, sn * x0 + c * y0);
        let fp_iso = fp / dz.abs().max(0.2).sqrt();
        // Anti-aliasing half-width in cell units.
        let aa = (fp_iso / CELL * 0.7).max(0.01);
        let inv_aa = 0.5 / aa;
        let (gx, gy) = (qx / CELL, qy / CELL);
        let (ci, lx) = split(gx);
        let (cj, ly) = split(gy);
        let (lx, ly) = (lx - 0.5, ly - 0.5);
        let h = cheap_hash(ci, cj, s);
        // Cream, white or pale grey ground, per cell.
        let ground = h.rotate_left(5) % 20;
        let mut col = if ground < 11 {
            self.cream
        } else if ground < 16 {
            self.white
        } else {
            self.pale
        };
        // Leaves at the cell corners.
        let (kx, ky) = (
            if lx > 0.0 { 0.5 } else { -0.5 },
            if ly > 0.0 { 0.5 } else { -0.5 },
        );
        let hc = cheap_hash(
            ci * 2 + (kx > 0.0) as i32,
            cj * 2 + (ky > 0.0) as i32,
            s + 1,
        );
        let (ex, ey) = (lx - kx, ly - ky);
        let diag = if hc & 1 == 0 { 1.0 } else { -1.0 };
        let (a1, a2) = ((ex + diag * ey) * 0.707, (ex - diag * ey) * 0.707);
        let leaf_r = (a1 * a1 / 0.07 + a2 * a2 / 0.012).sqrt();
        let leaf =
            (1.0 - ramp(leaf_r, 1.0 - aa * 5.0, inv_aa * 0.2)) * ((hc >> 4) & 3 != 0) as u8 as f32;
        col = col.lerp(&self.leaf[(hc >> 1) as usize & 1], leaf);
        // Small dots on a finer lattice.
        let (dx, dy) = (gx * 3.0 + 0.5, gy * 3.0 + 0.5);
        let (di, ox) = split(dx);
        let (dj, oy) = split(dy);
        let hd = cheap_hash(di, dj, s + 2);
        let (ox, oy) = (ox - 0.5, oy - 0.5);
        let dr = (ox * ox + oy * oy).sqrt();
        let dot = (1.0 - ramp(dr, 0.15 - aa * 3.0, inv_aa * (1.0 / 3.0))) * (hd & 1) as f32;
        col = col.lerp(&self.dots[(hd >> 2) as usize & 3], dot);
        // The flower.
        let jx = (unit(h) - 0.5) * 0.2;
        let jy = (unit(h.rotate_left(11)) - 0.5) * 0.2;
        let radius = 0.27 + 0.17 * unit(h.rotate_left(22));
        let (fx, fy) = (lx - jx, ly - jy);
        let (rc, rs) = ROTATIONS[(h >> 3) as usize & 7];
        let (fx, fy) = (rc * fx - rs * fy, rs * fx + rc * fy);
        let r = (fx * fx + fy * fy).sqrt().max(1e-6);
        let cth = fx / r;
        let c2 = cth * cth;
        let cos5 = cth * (16.0 * c2 * c2 - 20.0 * c2 + 5.0);
        let edge = radius * (0.4 + 0.6 * (0.5 + 0.5 * cos5).sqrt());
        let petal = 1.0 - ramp(r, edge - aa, inv_aa);
        let outline = 1.0 - ramp(r, edge - 2.0 * aa - 0.03, inv_aa);
        let petal_col = self.palette[(h >> 6) as usize & 7];
        col = col.lerp(&self.seam, petal);
        col = col.lerp(&petal_col, outline);
        let heart = 1.0 - ramp(r, 0.28 * radius - aa, inv_aa);
        let heart_col = if h & (1 << 9) == 0 {
            self.palette[2]
        } else {
            self.brown
        };
        col = col.lerp(&heart_col, heart);
        // Fabric: folds and weave.
        let k = 1.0
            + 0.05 * self.noise(x0 * 9.0, y0 * 9.0, s + 3)
            + self.detail(0.06 * fade(0.0012, fp_iso), x0 * 800.0, y0 * 800.0, s + 4);
        col * k
    }

    fn strand(&self, k: usize, hit: &PixelHit, d: V3, fp: f32) -> V3 {
        let Some(strand) = self.scene.strands.get(k) else {
            return V3::zeros();
        };
        let c = &strand.centreline;
        if c.len() < 2 {
            return V3::zeros();
        }
        let i = ((f64::from(hit.arc_m) / STEP_M).round().max(0.0) as usize).min(c.len() - 1);
        let (i0, i1) = (i.saturating_sub(1), (i + 1).min(c.len() - 1));
        let axis = axis_of(&c[i0], &c[i1]);
        let look = if self.scene.spec.kind.transparent() {
            Look::Clear {
                tint: V3::new(0.96, 0.98, 0.97),
                core: 0.6,
            }
        } else {
            Look::Opaque {
                albedo: V3::new(0.78, 0.78, 0.76),
                ks: 0.15,
                sigma: 0.3,
            }
        };
        self.dlo(hit, d, fp, axis, strand.radius_m() as f32, look)
    }

    fn attachment(&self, k: usize, hit: &PixelHit, d: V3, fp: f32) -> V3 {
        let Some(a) = self.scene.attachments.get(k) else {
            return V3::zeros();
        };
        let look = match a.kind {
            AttachmentKind::DripChamber => Look::Clear {
                tint: V3::new(0.84, 0.91, 1.0),
                core: 0.89,
            },
            AttachmentKind::RollerClamp => Look::Opaque {
                albedo: V3::new(0.72, 0.74, 0.72),
                ks: 0.25,
                sigma: 0.2,
            },
        };
        self.dlo(hit, d, fp, axis_of(&a.a, &a.b), a.radius_m as f32, look)
    }

    /// Shades a hit on a DLO part of radius `r` around `axis`.
    fn dlo(&self, hit: &PixelHit, d: V3, fp: f32, axis: V3, r: f32, look: Look) -> V3 {
        let n = V3::from(hit.normal);
        let p = self.origin + d * hit.range_m;
        let v = -d;
        let nv = n.dot(&v);
        let cos_v = nv.clamp(0.0, 1.0);
        // Impact parameter in the cross-section.
        let vp = v - axis * v.dot(&axis);
        let cos_p = (nv / vp.norm().max(1e-4)).clamp(0.0, 1.0);
        let b = (1.0 - cos_p * cos_p).max(0.0).sqrt();
        // The normal's change across one pixel, rad.
        let dtheta = (fp / r) / cos_p.max(0.15);
        let half = (self.light + v).normalize();
        let lit = n.dot(&self.light) > 0.0;
        let colour = match look {
            Look::Opaque { albedo, ks, sigma } => {
                let nl = n.dot(&self.light).max(0.0);
                // Sky from above, light bounced off the table onto the lower half.
                let sky = KEY * nl + AMBIENT * (0.6 + 0.4 * n.z);
                let bounce = self.below * (0.5 * (0.5 - 0.5 * n.z));
                let diffuse = albedo.component_mul(&(V3::repeat(sky) + bounce));
                let spec = if lit {
                    KEY * ks * lobe(n, half, axis, sigma, dtheta)
                } else {
                    0.0
                };
                diffuse + V3::repeat(spec)
            }
            Look::Clear { tint, core } => {
                let f = F0_CLEAR + (1.0 - F0_CLEAR) * (1.0 - cos_v).powi(5);
                let (bend, trans, f) = if b > core {
                    (0.45, 0.65, (f + 0.15).min(1.0))
                } else {
                    (0.3, 0.96, f)
                };
                let nt = n - d * n.dot(&d);
                let bent = (d - nt * bend).normalize();
                let behind = self.background(p, bent, fp);
                let refl = d - n * (2.0 * d.dot(&n));
                let spec = if lit {
                    KEY * 2.5 * lobe(n, half, axis, 0.1, dtheta)
                } else {
                    0.0
                };
                behind.component_mul(&tint) * ((1.0 - f) * trans)
                    + self.environment(refl) * f
                    + V3::repeat(spec)
            }
        };
        // Coverage of pixels on the silhouette.
        let edge_px = (1.0 - b) * r / fp;
        if edge_px < 0.5 {
            let cov = 0.5 + edge_px;
            let bg = self.background(p, d, fp);
            colour * cov + bg * (1.0 - cov)
        } else {
            colour
        }
    }
}

/// The shadows and ambient occlusion of the DLO on the table top.
struct ShadowMap {
    x0: f32,
    y0: f32,
    n: usize,
    /// (shadow, occlusion) per cell node, row-major.
    cells: Vec<[f32; 2]>,
    /// Tiles of `TILE` × `TILE` cells that any stamp touched; the rest are zero.
    tiles: Vec<bool>,
    tiles_n: usize,
}

/// Side of a shadow-map tile, cells.
const TILE: usize = 16;

impl ShadowMap {
    fn new(scene: &Scene, light: V3) -> Self {
        let half = (scene.table.side_m / 2.0) as f32 + 0.02;
        let n = (2.0 * half / SHADOW_CELL_M).ceil() as usize + 1;
        let tiles_n = n.div_ceil(TILE);
        let mut map = Self {
            x0: scene.table.centre.x as f32 - half,
            y0: scene.table.centre.y as f32 - half,
            n,
            cells: vec![[0.0; 2]; n * n],
            tiles: vec![false; tiles_n * tiles_n],
            tiles_n,
        };
        let table_z = scene.table.height_m as f32;
        let opacity = if scene.spec.kind.transparent() {
            0.15
        } else {
            1.0
        };
        for strand in &scene.strands {
            let c = &strand.centreline;
            let r = strand.radius_m() as f32;
            let mut i = 0;
            while i + 1 < c.len() {
                let j = (i + 8).min(c.len() - 1);
                map.stamp(&c[i], &c[j], r, opacity, table_z, light);
                i = j;
            }
        }
        for a in &scene.attachments {
            let opacity = match a.kind {
                AttachmentKind::DripChamber => 0.2,
                AttachmentKind::RollerClamp => 0.9,
            };
            map.stamp(&a.a, &a.b, a.radius_m as f32, opacity, table_z, light);
        }
        map
    }

    /// Adds the shadow and occlusion of the capsule `a`–`b` of radius `r`.
    fn stamp(
        &mut self,
        a: &Point3<f64>,
        b: &Point3<f64>,
        r: f32,
        opacity: f32,
        table_z: f32,
        light: V3,
    ) {
        let (a, b) = (a.cast::<f32>(), b.cast::<f32>());
        let k = (light.x / light.z, light.y / light.z);
        let sa = (a.x - k.0 * (a.z - table_z), a.y - k.1 * (a.z - table_z));
        let sb = (b.x - k.0 * (b.z - table_z), b.y - k.1 * (b.z - table_z));
        let height = ((a.z + b.z) / 2.0 - table_z).max(r);
        let pen = 0.0004 + LIGHT_SIZE_RAD * height;
        let reach = (r + pen).max(4.0 * r);
        let lo_x = a.x.min(b.x).min(sa.0).min(sb.0) - reach;
        let hi_x = a.x.max(b.x).max(sa.0).max(sb.0) + reach;
        let lo_y = a.y.min(b.y).min(sa.1).min(sb.1) - reach;
        let hi_y = a.y.max(b.y).max(sa.1).max(sb.1) + reach;
        let n = self.n;
        let to_i = |x: f32, x0: f32| (((x - x0) / SHADOW_CELL_M).max(0.0) as usize).min(n - 1);
        let (i0, i1) = (to_i(lo_x, self.x0), to_i(hi_x, self.x0) + 1);
        let (j0, j1) = (to_i(lo_y, self.y0), to_i(hi_y, self.y0) + 1);
        let (i1, j1) = (i1.min(n), j1.min(n));
        for tj in j0 / TILE..=(j1 - 1) / TILE {
            for ti in i0 / TILE..=(i1 - 1) / TILE {
                self.tiles[tj * self.tiles_n + ti] = true;
            }
        }
        // Clear parts occlude the sky less.
        let (inv_pen, inv_taper) = (0.5 / pen, 1.0 / (1.5 * r));
        let ao_scale = AO_MAX * (r / height).min(1.0) * opacity.max(0.3);
        for j in j0..j1 {
            let y = self.y0 + j as f32 * SHADOW_CELL_M;
            for i in i0..i1 {
                let x = self.x0 + i as f32 * SHADOW_CELL_M;
                let cell = &mut self.cells[j * n + i];
                let ds = segment_distance((x, y), sa, sb);
                if ds < r + pen {
                    let sh = opacity * (1.0 - ramp(ds, r - pen, inv_pen));
                    cell[0] = cell[0].max(sh);
                }
                let dao = segment_distance((x, y), (a.x, a.y), (b.x, b.y));
                if dao < 4.0 * r {
                    let q = r / dao.max(r);
                    let o = ao_scale * q * q * (1.0 - ramp(dao, 2.5 * r, inv_taper));
                    cell[1] = cell[1].max(o);
                }
            }
        }
    }

    /// (shadow, ambient occlusion) at world (x, y), bilinear; none outside the map or where no
    /// stamp reached (the values at a stamp's border are zero, so skipping its tile is exact).
    fn sample(&self, x: f32, y: f32) -> (f32, f32) {
        let fx = (x - self.x0) / SHADOW_CELL_M;
        let fy = (y - self.y0) / SHADOW_CELL_M;
        if fx < 0.0 || fy < 0.0 {
            return (0.0, 0.0);
        }
        let (i, j) = (fx as usize, fy as usize);
        if i + 1 >= self.n || j + 1 >= self.n || !self.tiles[(j / TILE) * self.tiles_n + i / TILE] {
            return (0.0, 0.0);
        }
        let (tx, ty) = (fx - i as f32, fy - j as f32);
        let idx = j * self.n + i;
        let c = &self.cells;
        let (a, b, p, q) = (c[idx], c[idx + 1], c[idx + self.n], c[idx + self.n + 1]);
        let bil = |k: usize| {
            let top = a[k] + (b[k] - a[k]) * tx;
            let bottom = p[k] + (q[k] - p[k]) * tx;
            top + (bottom - top) * ty
        };
        (bil(0), bil(1))
    }
}

/// Eight rotations of the flowers, (cos, sin).
const ROTATIONS: [(f32, f32); 8] = [
    (1.0, 0.0),
    (0.978, 0.208),
    (0.914, 0.407),
    (0.809, 0.588),
    (0.669, 0.743),
    (0.5, 0.866),
    (0.309, 0.951),
    (0.105, 0.995),
];

/// A Gaussian specular lobe around the best-aligned normal: `exp(−α²/2σ²)` along the axis and
/// across it with the variance widened by a pixel's normal change `Δθ` (peak scaled to keep
/// the energy).
fn lobe(n: V3, half: V3, axis: V3, sigma: f32, dtheta: f32) -> f32 {
    let ha = half.dot(&axis);
    let hp = half - axis * ha;
    let hpn = hp.norm();
    if hpn < 1e-4 {
        return 0.0;
    }
    let along = ha.atan2(hpn);
    let across = (n.dot(&hp) / hpn).clamp(-1.0, 1.0).acos();
    let s2 = sigma * sigma;
    let s2a = s2 + dtheta * dtheta / 12.0;
    (-(along * along) / (2.0 * s2) - (across * across) / (2.0 * s2a)).exp() * (s2 / s2a).sqrt()
}

/// Unit axis from `a` to `b` (x if they coincide).
fn axis_of(a: &Point3<f64>, b: &Point3<f64>) -> V3 {
    let t = (b - a).cast::<f32>();
    let n = t.norm();
    if n > 1e-9 {
        t / n
    } else {
        V3::x()
    }
}

fn segment_distance(p: (f32, f32), a: (f32, f32), b: (f32, f32)) -> f32 {
    let (abx, aby) = (b.0 - a.0, b.1 - a.1);
    let (apx, apy) = (p.0 - a.0, p.1 - a.1);
    let len2 = abx * abx + aby * aby;
    let t = if len2 > 0.0 {
        ((apx * abx + apy * aby) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (dx, dy) = (apx - abx * t, apy - aby * t);
    (dx * dx + dy * dy).sqrt()
}

/// 0 for a pattern of wavelength `lambda` (m) at or below one pixel footprint `fp`, 1 from three.
#[inline]
fn fade(lambda: f32, fp: f32) -> f32 {
    ((lambda / fp.max(1e-6) - 1.0) * 0.5).clamp(0.0, 1.0)
}

/// Smoothstep from `e0` over a width `1 / inv_width`: 0 below, 1 above.
#[inline]
fn ramp(x: f32, e0: f32, inv_width: f32) -> f32 {
    let t = ((x - e0) * inv_width).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// An integer hash of a lattice point and a seed.
#[inline]
fn hash(ix: i32, iy: i32, seed: u32) -> u32 {
    let mut h = (ix as u32).wrapping_mul(0x8da6_b343)
        ^ (iy as u32).wrapping_mul(0xd816_3841)
        ^ seed.wrapping_mul(0xcb1a_b31f);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^= h >> 15;
    h
}

/// The SplitMix64 finaliser.
#[inline]
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A cheaper hash of a lattice point, for pattern cells.
#[inline]
fn cheap_hash(ix: i32, iy: i32, seed: u32) -> u32 {
    let mut h = (ix as u32).wrapping_mul(0x27d4_eb2d)
        ^ (iy as u32).wrapping_mul(0x1656_67b1)
        ^ seed.wrapping_mul(0x9e37_79b9);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^ (h >> 15)
}

/// A hash as a uniform number in [0, 1).
#[inline]
fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// `⌊x⌋` as an integer and the fraction `x − ⌊x⌋`, for |x| < 2²² — without a libm call or a
/// float-to-int conversion (adding 1.5·2²³ rounds `x` into the mantissa).
#[inline]
fn split(x: f32) -> (i32, f32) {
    const MAGIC: f32 = 12_582_912.0;
    let m = x + MAGIC;
    let r = m - MAGIC;
    let below = r > x;
    let i = (m.to_bits() as i32 - 0x4b40_0000) - i32::from(below);
    (i, x - r + if below { 1.0 } else { 0.0 })
}

/// `x` rounded to the nearest integer, for 0 ≤ x < 2²² (the mantissa of `x + 1.5·2²³`).
#[inline]
fn round_small(x: f32) -> usize {
    ((x + 12_582_912.0).to_bits() & 0x003f_ffff) as usize
}

/// Side of the value-noise lattice table (it repeats every this many lattice units).
const NOISE_SIDE: usize = 512;

/// The value-noise lattice: `NOISE_SIDE²` hashed bytes, made once per process.
fn noise_table() -> &'static [u8] {
    static TABLE: OnceLock<Vec<u8>> = OnceLock::new();
    TABLE.get_or_init(|| {
        (0..NOISE_SIDE * NOISE_SIDE)
            .map(|i| (hash(i as i32, 0x7a11, 0x5eed_1234) >> 24) as u8)
            .collect()
    })
}

/// Value noise in [−1, 1] with unit lattice spacing, smoothstep-interpolated; `seed` shifts
/// the lattice.
#[inline]
fn vnoise(table: &[u8], x: f32, y: f32, seed: u32) -> f32 {
    const M: u32 = NOISE_SIDE as u32 - 1;
    let o = seed.wrapping_mul(0x9e37_79b9);
    let (ix, fx) = split(x);
    let (iy, fy) = split(y);
    let sx = fx * fx * (3.0 - 2.0 * fx);
    let sy = fy * fy * (3.0 - 2.0 * fy);
    let x0 = (ix as u32).wrapping_add(o) & M;
    let x1 = x0.wrapping_add(1) & M;
    let y0 = ((iy as u32).wrapping_add(o >> 16) & M) as usize * NOISE_SIDE;
    let y1 = ((iy as u32).wrapping_add(o >> 16).wrapping_add(1) & M) as usize * NOISE_SIDE;
    let at = |i: usize| f32::from(table[i]);
    let (a, b) = (at(y0 + x0 as usize), at(y0 + x1 as usize));
    let (c, d) = (at(y1 + x0 as usize), at(y1 + x1 as usize));
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    (top + (bottom - top) * sy) * (2.0 / 255.0) - 1.0
}

/// An sRGB colour as linear RGB.
fn srgb(r: u8, g: u8, b: u8) -> V3 {
    let f = |c: u8| {
        let c = f32::from(c) / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    };
    V3::new(f(r), f(g), f(b))
}

#[cfg(test)]
mod tests {
    use std::sync::OnceLock;

    use nalgebra::Point3;

    use super::*;
    use crate::layout::{DloKind, Layout, SceneSpec};
    use crate::render::SceneView;
    use crate::rig::{hand_camera, Rig};

    fn renderer() -> &'static Renderer {
        static R: OnceLock<Renderer> = OnceLock::new();
        R.get_or_init(|| Renderer::new(&hand_camera()))
    }

    fn pose() -> Pose<World, CameraOptical> {
        let rig = Rig::default();
        rig.camera(&rig.initial_palm(Point3::new(0.6, 0.0, 0.45)))
    }

    fn scene(kind: DloKind, texture: Texture, layout: Layout, seed: u64) -> Scene {
        Scene::generate(SceneSpec {
            kind,
            texture,
            layout,
            seed,
        })
    }

    /// The view of a scene, and the same view's image with the DLO and attachments removed.
    fn shoot(kind: DloKind, texture: Texture, layout: Layout) -> (SceneView, Grid<[u8; 3]>) {
        let scene = scene(kind, texture, layout, 1);
        let view = renderer().render_scene(&pose(), &scene);
        let mut bare = scene.clone();
        bare.strands.clear();
        bare.attachments.clear();
        let bare = renderer().render_scene(&pose(), &bare).rgb.unwrap();
        (view, bare)
    }

    fn luma(c: &[u8; 3]) -> f64 {
        0.299 * f64::from(c[0]) + 0.587 * f64::from(c[1]) + 0.114 * f64::from(c[2])
    }

    fn median(mut v: Vec<f64>) -> f64 {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }

    /// The pixels whose first hit is a strand.
    fn strand_pixels(view: &SceneView) -> Vec<usize> {
        view.hits
            .data()
            .iter()
            .enumerate()
            .filter(|(_, h)| matches!(h.surface, Surface::Strand(_)))
            .map(|(i, _)| i)
            .collect()
    }

    #[test]
    fn the_same_scene_and_pose_give_the_same_image() {
        let s = scene(DloKind::Tube, Texture::Tablecloth, Layout::Coil, 2);
        let a = renderer().render_scene(&pose(), &s).rgb.unwrap();
        let b = renderer().render_scene(&pose(), &s).rgb.unwrap();
        assert_eq!(a, b);
        assert_eq!(
            shade(
                renderer(),
                &pose(),
                &s,
                &renderer().render_scene(&pose(), &s).hits
            ),
            a
        );
        let other = scene(DloKind::Tube, Texture::Tablecloth, Layout::Coil, 3);
        assert_ne!(renderer().render_scene(&pose(), &other).rgb.unwrap(), a);
        // Without shading the geometry is the same.
        let traced = renderer().trace_scene(&pose(), &s);
        assert!(traced.rgb.is_none());
        assert_eq!(traced.hits, renderer().render_scene(&pose(), &s).hits);
    }

    #[test]
    fn textures_differ_as_the_thesis_describes() {
        let mut stats = Vec::new();
        for texture in Texture::ALL {
            let (view, bare) = shoot(DloKind::Cable, texture, Layout::Arc);
            let table: Vec<[f64; 3]> = view
                .hits
                .data()
                .iter()
                .zip(bare.data())
                .filter(|(h, _)| h.surface == Surface::Table)
                .map(|(_, c)| c.map(f64::from))
                .collect();
            assert!(table.len() > 50_000, "{}", table.len());
            let n = table.len() as f64;
            let mut mean = [0.0; 3];
            for c in &table {
                for k in 0..3 {
                    mean[k] += c[k] / n;
                }
            }
            // Colour variance: mean squared distance from the mean colour.
            let var = table
                .iter()
                .map(|c| (0..3).map(|k| (c[k] - mean[k]).powi(2)).sum::<f64>())
                .sum::<f64>()
                / n;
            // Hues: the shares of distinctly red, green and blue pixels.
            let share =
                |f: &dyn Fn(&[f64; 3]) -> bool| table.iter().filter(|c| f(c)).count() as f64 / n;
            let hues = [
                share(&|c| c[0] > c[1] + 80.0 && c[0] > c[2] + 60.0),
                share(&|c| c[1] > c[0] + 20.0 && c[1] > c[2] + 20.0),
                share(&|c| c[2] > c[0] + 40.0 && c[2] > c[1] + 20.0),
            ];
            eprintln!("{texture:?}: mean {mean:.1?} variance {var:.1} hues {hues:.3?}");
            stats.push((mean, var, hues));
        }
        let [(black, black_var, _), (wood, wood_var, wood_hues), (cloth, cloth_var, cloth_hues)] =
            stats[..]
        else {
            unreachable!()
        };
        // Black cotton: very dark, nearly neutral.
        assert!(
            black.iter().all(|&c| (15.0..40.0).contains(&c)),
            "{black:?}"
        );
        assert!(black_var < 30.0, "{black_var}");
        // Light-brown wood, ≈ sRGB (190, 150, 105).
        for (c, target) in wood.iter().zip([190.0, 150.0, 105.0]) {
            assert!((c - target).abs() < 20.0, "{wood:?}");
        }
        // The patterned cloth is bright on average but varies strongly in colour.
        assert!(cloth.iter().sum::<f64>() > black.iter().sum::<f64>() * 4.0);
        assert!(cloth_var > 4.0 * wood_var, "{cloth_var} vs wood {wood_var}");
        assert!(cloth_hues.iter().all(|&h| h > 0.01), "{cloth_hues:?}");
        assert!(wood_hues[1] + wood_hues[2] < 0.001, "{wood_hues:?}");
    }

    #[test]
    fn the_cable_is_brighter_than_the_black_cloth() {
        let (view, bare) = shoot(DloKind::Cable, Texture::Black, Layout::SCurve);
        let px = strand_pixels(&view);
        assert!(px.len() > 500, "{}", px.len());
        let cable = median(
            px.iter()
                .map(|&i| luma(&view.rgb.as_ref().unwrap().data()[i]))
                .collect(),
        );
        let cloth = median(px.iter().map(|&i| luma(&bare.data()[i])).collect());
        eprintln!("cable {cable:.1} cloth {cloth:.1}");
        assert!(cable > cloth + 120.0, "cable {cable} cloth {cloth}");
    }

    #[test]
    fn the_tube_on_black_cloth_is_dark_with_highlights() {
        let (view, bare) = shoot(DloKind::Tube, Texture::Black, Layout::Coil);
        let px = strand_pixels(&view);
        assert!(px.len() > 300, "{}", px.len());
        let tube: Vec<f64> = px
            .iter()
            .map(|&i| luma(&view.rgb.as_ref().unwrap().data()[i]))
            .collect();
        let cloth: Vec<f64> = px.iter().map(|&i| luma(&bare.data()[i])).collect();
        let highlights = tube
            .iter()
            .zip(&cloth)
            .filter(|(t, c)| **t > **c + 60.0)
            .count();
        let (mt, mc) = (median(tube), median(cloth));
        eprintln!(
            "tube median {mt:.1}, cloth {mc:.1}, {highlights} highlights of {}",
            px.len()
        );
        assert!((mt - mc).abs() < 20.0, "tube {mt} cloth {mc}");
        assert!(highlights >= 10, "{highlights}");
        assert!(highlights * 5 < px.len(), "{highlights}");
    }

    /// Linear luminance of an sRGB pixel.
    fn linear_luma(c: &[u8; 3]) -> f64 {
        let lin = |x: u8| {
            let x = f64::from(x) / 255.0;
            if x <= 0.04045 {
                x / 12.92
            } else {
                ((x + 0.055) / 1.055).powf(2.4)
            }
        };
        0.2126 * lin(c[0]) + 0.7152 * lin(c[1]) + 0.0722 * lin(c[2])
    }

    #[test]
    fn the_tube_is_harder_to_see_on_the_tablecloth_than_on_black() {
        // Over the tube's pixels, against the same view without the DLO: the mean absolute
        // change (8-bit levels), the Weber contrast |L − L₀| / L₀ of linear luminance, and the
        // change relative to the background's own clutter (its mean change over 4 px).
        let contrast = |texture| {
            let (view, bare) = shoot(DloKind::Tube, texture, Layout::Coil);
            let px = strand_pixels(&view);
            let (img, bg) = (view.rgb.as_ref().unwrap().data(), bare.data());
            let w = view.rgb.as_ref().unwrap().width();
            let diff = |a: &[u8; 3], b: &[u8; 3]| {
                (0..3).map(|k| f64::from(a[k].abs_diff(b[k]))).sum::<f64>() / 3.0
            };
            let n = px.len() as f64;
            let change = px.iter().map(|&i| diff(&img[i], &bg[i])).sum::<f64>() / n;
            let weber = px
                .iter()
                .map(|&i| {
                    let (l, l0) = (linear_luma(&img[i]), linear_luma(&bg[i]));
                    (l - l0).abs() / (l0 + 0.002)
                })
                .sum::<f64>()
                / n;
            let clutter = px
                .iter()
                .filter(|&&i| i % w + 4 < w)
                .map(|&i| diff(&bg[i], &bg[i + 4]))
                .sum::<f64>()
                / n;
            eprintln!(
                "{texture:?}: change {change:.1} levels, Weber {weber:.3}, clutter {clutter:.1}"
            );
            (weber, change / (clutter + 1.0))
        };
        let (black_weber, black_salience) = contrast(Texture::Black);
        let (cloth_weber, cloth_salience) = contrast(Texture::Tablecloth);
        assert!(
            cloth_weber < 0.5 * black_weber,
            "Weber contrast on the cloth {cloth_weber}, on black {black_weber}"
        );
        assert!(
            cloth_salience < 0.5 * black_salience,
            "change over clutter on the cloth {cloth_salience}, on black {black_salience}"
        );
    }
}
