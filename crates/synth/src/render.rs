//! Ray casting: per pixel the surface's Stokes vector (specular and diffuse parts, or a
//! transparent object's reflection and the light transmitted through it, added incoherently),
//! the four polarizer images, the id image, camera-frame normals, and the structured-light
//! scanner's organized cloud.
//!
//! Rows are rendered in parallel (rayon); every random number is a hash of the seed, the pixel
//! and its purpose, so a seed gives the same bytes on any number of threads.
//!
//! Simplifications, stated: the azimuth is taken from the normal's camera-frame `(n_x, n_y)`
//! (exact on the optical axis); light transmitted through a transparent object is given the
//! diffuse-transmission DoLP at the entry surface and the background's own polarization is
//! dropped (paper 1's model, eqs. 7-10); transparent objects cast no shadows and the scanner
//! reads nothing on them.

use std::f64::consts::FRAC_PI_2;

use nalgebra::{Isometry3, Vector3};
use rayon::prelude::*;

use crate::bvh::{Hit, Ray};
use crate::physics::{Stokes, diffuse_dolp, reflectance, specular_dolp};
use crate::rng::{hash_normal, hash_unit, key};
use crate::scene::{Camera, Instance, MaterialKind, Role, Scene};

/// The structured-light scanner's imperfections.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScannerModel {
    /// Range noise at the camera, metres (1 sigma, along the ray).
    pub sigma0: f32,
    /// Range noise growth: `sigma = sigma0 + sigma2 z^2` (metres at 1 m).
    pub sigma2: f32,
    /// Below this cosine (to the camera or the projector) the scanner sees nothing.
    pub grazing_lo: f32,
    /// Above this cosine it always sees; in between the dropout chance falls linearly.
    pub grazing_hi: f32,
    /// Fraction of valid points thrown by up to `outlier_range` along the ray.
    pub outliers: f32,
    /// How far outliers are thrown, metres.
    pub outlier_range: f32,
}

impl Default for ScannerModel {
    fn default() -> Self {
        ScannerModel {
            sigma0: 0.0002,
            sigma2: 0.0004,
            grazing_lo: 0.12,
            grazing_hi: 0.3,
            outliers: 0.002,
            outlier_range: 0.05,
        }
    }
}

/// How a frame is rendered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Seed of the per-pixel noise.
    pub seed: u64,
    /// Sensor noise on the polarizer images (shot and read noise, grey levels).
    pub image_noise: bool,
    /// Noise, dropouts and outliers in the cloud (off: exact ranges, projector shadows only).
    pub scanner_noise: bool,
    /// The scanner's parameters.
    pub scanner: ScannerModel,
    /// Grey level of the intensity `s0 / 2` for a radiance of 1.
    pub gain: f32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            seed: 0,
            image_noise: true,
            scanner_noise: true,
            scanner: ScannerModel::default(),
            gain: 140.0,
        }
    }
}

/// A rendered frame, row-major, `width x height` everywhere.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Noise-free Stokes vectors `(s0, s1, s2)`, grey levels (`intensity = s0 / 2`).
    pub stokes: Vec<[f32; 3]>,
    /// `I0, I45, I90, I135`, grey levels, with sensor noise if asked, not clamped.
    pub channels: [Vec<f32>; 4],
    /// Object id per pixel (1-based `Role::Object` ids; 0 elsewhere).
    pub ids: Vec<u16>,
    /// The scanner's points, camera frame, metres; NaN where it saw nothing.
    pub points: Vec<[f32; 3]>,
    /// Camera-frame unit normals of the first surface, facing the camera; NaN where none.
    pub normals: Vec<[f32; 3]>,
    /// The first surface's range along the ray (metres), infinite where none.
    pub range: Vec<f32>,
    /// Linear RGB, grey levels on the intensity's scale (a white surface's three equal the
    /// intensity), with sensor noise if asked, not clamped: the vertex colours and tints,
    /// under white light (see [`crate::scene::Instance::tint`]).
    pub rgb: Vec<[f32; 3]>,
}

struct Prep<'a> {
    inst: &'a Instance,
    to_model: Isometry3<f32>,
    to_cam: Isometry3<f32>,
    lo: Vector3<f32>,
    hi: Vector3<f32>,
}

/// First-hit facts for the outputs.
#[derive(Clone, Copy)]
struct Primary {
    id: u16,
    t: f32,
    n: Vector3<f32>,
    point: Option<Vector3<f32>>,
}

const EPS: f32 = 2e-5;

struct Tracer<'a> {
    scene: &'a Scene,
    opts: &'a RenderOptions,
    prep: Vec<Prep<'a>>,
    light: Vector3<f32>,
}

fn slab(
    lo: &Vector3<f32>,
    hi: &Vector3<f32>,
    o: &Vector3<f32>,
    d: &Vector3<f32>,
    t_max: f32,
) -> bool {
    let (mut t0, mut t1) = (0.0f32, t_max);
    for a in 0..3 {
        let inv = 1.0 / d[a];
        let (ta, tb) = ((lo[a] - o[a]) * inv, (hi[a] - o[a]) * inv);
        let (l, h) = if ta <= tb { (ta, tb) } else { (tb, ta) };
        if l > t0 {
            t0 = l;
        }
        if h < t1 {
            t1 = h;
        }
    }
    t0 <= t1
}

fn refract(d: &Vector3<f32>, n: &Vector3<f32>, eta: f32) -> Option<Vector3<f32>> {
    // d unit, n unit facing against d.
    let c = -n.dot(d);
    let k = 1.0 - eta * eta * (1.0 - c * c);
    (k >= 0.0).then(|| (d * eta + n * (eta * c - k.sqrt())).normalize())
}

impl<'a> Tracer<'a> {
    fn new(scene: &'a Scene, opts: &'a RenderOptions) -> Tracer<'a> {
        let prep = scene
            .instances
            .iter()
            .filter_map(|inst| {
                let to_cam: Isometry3<f32> = inst.pose.cast::<f32>();
                let (lo, hi) = inst.model.bvh.bounds()?;
                let mut a = Vector3::repeat(f32::INFINITY);
                let mut b = Vector3::repeat(f32::NEG_INFINITY);
                for k in 0..8 {
                    let c = Vector3::new(
                        if k & 1 == 0 { lo.x } else { hi.x },
                        if k & 2 == 0 { lo.y } else { hi.y },
                        if k & 4 == 0 { lo.z } else { hi.z },
                    );
                    let w = to_cam * nalgebra::Point3::from(c);
                    a = a.inf(&w.coords);
                    b = b.sup(&w.coords);
                }
                let pad = Vector3::repeat(1e-5);
                Some(Prep {
                    inst,
                    to_model: to_cam.inverse(),
                    to_cam,
                    lo: a - pad,
                    hi: b + pad,
                })
            })
            .collect();
        Tracer {
            scene,
            opts,
            prep,
            light: scene.light.cast::<f32>(),
        }
    }

    fn hit_one(&self, k: usize, o: &Vector3<f32>, d: &Vector3<f32>, t_max: f32) -> Option<Hit> {
        let p = &self.prep[k];
        if !slab(&p.lo, &p.hi, o, d, t_max) {
            return None;
        }
        let ray = Ray {
            o: (p.to_model * nalgebra::Point3::from(*o)).coords,
            d: p.to_model.rotation * d,
        };
        p.inst.model.intersect(&ray, t_max)
    }

    fn intersect(&self, o: &Vector3<f32>, d: &Vector3<f32>) -> Option<(usize, Hit)> {
        let mut best: Option<(usize, Hit)> = None;
        let mut t = f32::INFINITY;
        for k in 0..self.prep.len() {
            if let Some(h) = self.hit_one(k, o, d, t) {
                t = h.t;
                best = Some((k, h));
            }
        }
        best
    }

    fn occluded(&self, o: &Vector3<f32>, d: &Vector3<f32>, t_max: f32) -> bool {
        self.prep.iter().any(|p| {
            p.inst.material.is_opaque()
                && slab(&p.lo, &p.hi, o, d, t_max)
                && p.inst.model.occluded(
                    &Ray {
                        o: (p.to_model * nalgebra::Point3::from(*o)).coords,
                        d: p.to_model.rotation * d,
                    },
                    t_max,
                )
        })
    }

    /// Surface point, shading normal (facing against `d`), geometric normal (same side) and the
    /// model-frame point.
    fn surface(
        &self,
        k: usize,
        h: &Hit,
        o: &Vector3<f32>,
        d: &Vector3<f32>,
    ) -> (Vector3<f32>, Vector3<f32>, Vector3<f32>, Vector3<f32>) {
        let p = &self.prep[k];
        let x = o + d * h.t;
        let xm = (p.to_model * nalgebra::Point3::from(x)).coords;
        let mut n = p.to_cam.rotation * p.inst.model.normal_at(h, &xm);
        let mut ng = p.to_cam.rotation * p.inst.model.face_normal(h.tri);
        if ng.dot(d) > 0.0 {
            ng = -ng;
        }
        if n.dot(d) > 0.0 {
            n = -n;
        }
        (x, n, ng, xm)
    }

    /// Radiance Stokes vector (relative units) along a unit ray, its linear RGB radiance, and
    /// the first hit's facts.
    fn trace(
        &self,
        o: &Vector3<f32>,
        d: &Vector3<f32>,
        depth: u32,
    ) -> (Stokes, [f32; 3], Option<Primary>) {
        let Some((k, h)) = self.intersect(o, d) else {
            let l = self.scene.env.radiance(d);
            return (Stokes::new(l as f64, 0.0, 0.0), [l; 3], None);
        };
        let (x, n, ng, xm) = self.surface(k, &h, o, d);
        let inst = self.prep[k].inst;
        let m = &inst.material;
        let v = -d;
        let cos_v = n.dot(&v).clamp(0.0, 1.0);
        let theta = (cos_v as f64).acos();
        let az = (n.y as f64).atan2(n.x as f64);
        let ior = m.ior as f64;
        let to_l = self.light - x;
        let dist = to_l.norm();
        let l = to_l / dist;
        let cos_l = n.dot(&l);
        let lit = cos_l > 0.0 && ng.dot(&l) > 0.0 && !self.occluded(&(x + ng * EPS), &l, dist);
        let hv = (l + v).normalize();
        let highlight = if lit {
            m.ks * self.scene.light_power * hv.dot(&n).max(0.0).powf(m.shininess)
        } else {
            0.0
        };
        let r = d - n * (2.0 * d.dot(&n));
        let fres = reflectance(theta, ior) as f32;
        let f0 = reflectance(0.0, ior) as f32;
        let id = match inst.role {
            Role::Object(id) => id,
            _ => 0,
        };
        let stokes;
        let rgb: [f32; 3];
        let mut point = None;
        if m.kind == MaterialKind::Transparent {
            let refl = fres * (m.env * self.scene.env.radiance(&r) + highlight);
            let mut behind = 0.0f64;
            let mut behind_rgb = [0.0f32; 3];
            if depth < 4 {
                let eta = 1.0 / m.ior;
                let d1 = refract(d, &n, eta).unwrap_or(*d);
                let start = x - ng * EPS;
                let (o2, d2) = match self.hit_one(k, &start, &d1, f32::INFINITY) {
                    Some(h2) => {
                        let (x2, n2, ng2, _) = self.surface(k, &h2, &start, &d1);
                        // n2 faces against d1 (into the object): leaving, use it as is.
                        let out = refract(&d1, &n2, m.ior).unwrap_or(d1);
                        (x2 - ng2 * EPS, out)
                    }
                    None => (start, d1),
                };
                let (st, c, _) = self.trace(&o2, &d2, depth + 1);
                behind = st.s0;
                behind_rgb = c;
            }
            let tf = (1.0 - fres as f64).powi(2) * 0.92;
            let trans = tf * behind;
            rgb = behind_rgb.map(|b| refl + tf as f32 * b);
            stokes = Stokes::new(refl as f64, specular_dolp(theta, ior), az + FRAC_PI_2)
                + Stokes::new(trans, diffuse_dolp(theta, ior), az);
        } else {
            let color = inst.model.color_at(&h);
            // The grey images see a coloured mesh's luminance; a tint only colours `rgb`.
            let grey = if inst.model.colors.is_some() {
                crate::model::luminance(color)
            } else {
                1.0
            };
            let albedo = m.albedo * inst.texture.factor(&xm);
            let direct = if lit {
                self.scene.light_power * cos_l
            } else {
                0.0
            };
            let shade = self.scene.ambient + direct;
            let diffuse = albedo * grey * shade;
            let env_spec =
                m.env * (fres / f0.max(1e-6)).min(5.0) * 0.3 * self.scene.env.radiance(&r);
            let spec = highlight + env_spec;
            // The point light's colour tints its diffuse and highlight in `rgb` (white light
            // gives exactly the grey images' sums); ambience and reflections stay white.
            let lc = self.scene.light_color;
            rgb = [0, 1, 2].map(|c| {
                albedo * (self.scene.ambient + direct * lc[c]) * color[c] * inst.tint[c]
                    + (highlight * lc[c] + env_spec)
            });
            stokes = Stokes::new(diffuse as f64, diffuse_dolp(theta, ior), az)
                + Stokes::new(spec as f64, specular_dolp(theta, ior), az + FRAC_PI_2);
            if depth == 0 && lit {
                point = Some(x);
            }
        }
        (
            stokes,
            rgb,
            Some(Primary {
                id,
                t: h.t,
                n,
                point,
            }),
        )
    }
}

/// Renders a scene.
pub fn render(scene: &Scene, opts: &RenderOptions) -> Rendered {
    let cam = &scene.camera;
    let (w, h) = (cam.width, cam.height);
    let tr = Tracer::new(scene, opts);
    let rows: Vec<Vec<Px>> = (0..h)
        .into_par_iter()
        .map(|y| (0..w).map(|x| tr.pixel(cam, x, y)).collect())
        .collect();
    let n = w * h;
    let mut out = Rendered {
        width: w,
        height: h,
        stokes: Vec::with_capacity(n),
        channels: std::array::from_fn(|_| Vec::with_capacity(n)),
        ids: Vec::with_capacity(n),
        points: Vec::with_capacity(n),
        normals: Vec::with_capacity(n),
        range: Vec::with_capacity(n),
        rgb: Vec::with_capacity(n),
    };
    for px in rows.into_iter().flatten() {
        out.rgb.push(px.rgb);
        out.stokes.push(px.stokes);
        for (c, v) in out.channels.iter_mut().zip(px.channels) {
            c.push(v);
        }
        out.ids.push(px.id);
        out.points.push(px.point);
        out.normals.push(px.normal);
        out.range.push(px.range);
    }
    out
}

struct Px {
    stokes: [f32; 3],
    channels: [f32; 4],
    id: u16,
    point: [f32; 3],
    normal: [f32; 3],
    range: f32,
    rgb: [f32; 3],
}

const NAN3: [f32; 3] = [f32::NAN; 3];

impl Tracer<'_> {
    fn pixel(&self, cam: &Camera, x: usize, y: usize) -> Px {
        let d = cam.ray_dir(x, y).cast::<f32>().normalize();
        let o = Vector3::zeros();
        let (s, rgb, prim) = self.trace(&o, &d, 0);
        let g = 2.0 * self.opts.gain as f64;
        let s = s.scale(g);
        let pix = (y * cam.width + x) as u64;
        let seed = self.opts.seed;
        let mut channels = [0.0f32; 4];
        for (k, c) in channels.iter_mut().enumerate() {
            let mut v = s.through_polarizer(k as f64 * std::f64::consts::FRAC_PI_4);
            if self.opts.image_noise {
                let sigma = (0.6 + 0.02 * v.max(0.0)).sqrt();
                v += sigma * hash_normal(key(&[seed, pix, 10 + k as u64]));
            }
            *c = v as f32;
        }
        // On the intensity's scale (s0 / 2 times the gain), each channel with its own noise.
        let mut rgb = rgb.map(|v| v * self.opts.gain);
        if self.opts.image_noise {
            for (k, c) in rgb.iter_mut().enumerate() {
                let sigma = (0.6 + 0.02 * c.max(0.0)).sqrt();
                *c += sigma * hash_normal(key(&[seed, pix, 20 + k as u64])) as f32;
            }
        }
        let (id, point, normal, range) = match prim {
            None => (0, NAN3, NAN3, f32::INFINITY),
            Some(p) => {
                let point = p
                    .point
                    .and_then(|x| self.scan(&x, &p.n, &d, p.t, pix))
                    .map_or(NAN3, |v| [v.x, v.y, v.z]);
                (p.id, point, [p.n.x, p.n.y, p.n.z], p.t)
            }
        };
        Px {
            stokes: [s.s0 as f32, s.s1 as f32, s.s2 as f32],
            channels,
            id,
            point,
            normal,
            range,
            rgb,
        }
    }

    /// The scanner's reading of a lit opaque point (the projector is the light, so shadows are
    /// already excluded), or `None` for a dropout.
    fn scan(
        &self,
        x: &Vector3<f32>,
        n: &Vector3<f32>,
        d: &Vector3<f32>,
        t: f32,
        pix: u64,
    ) -> Option<Vector3<f32>> {
        let sc = &self.opts.scanner;
        let cos_v = -n.dot(d);
        let cos_p = n.dot(&(self.light - x).normalize());
        let g = cos_v.min(cos_p);
        if g <= sc.grazing_lo {
            return None;
        }
        if !self.opts.scanner_noise {
            return Some(*x);
        }
        let seed = self.opts.seed;
        if g < sc.grazing_hi {
            let keep = (g - sc.grazing_lo) / (sc.grazing_hi - sc.grazing_lo);
            if hash_unit(key(&[seed, pix, 1])) as f32 > keep {
                return None;
            }
        }
        let z = x.z;
        let sigma = sc.sigma0 + sc.sigma2 * z * z;
        let mut r = t + sigma * hash_normal(key(&[seed, pix, 2])) as f32;
        if (hash_unit(key(&[seed, pix, 3])) as f32) < sc.outliers {
            r += sc.outlier_range * (2.0 * hash_unit(key(&[seed, pix, 4])) as f32 - 1.0);
        }
        Some(d * r)
    }
}

/// For each instance, the pixels it would cover if nothing else were in the scene (the
/// denominator of the visible fraction). Only the instance's projected box is cast.
pub fn unoccluded_pixels(scene: &Scene) -> Vec<u64> {
    let opts = RenderOptions::default();
    let tr = Tracer::new(scene, &opts);
    let cam = &scene.camera;
    (0..tr.prep.len())
        .into_par_iter()
        .map(|k| {
            let p = &tr.prep[k];
            let mut x0 = f64::INFINITY;
            let mut y0 = f64::INFINITY;
            let (mut x1, mut y1) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
            for c in 0..8 {
                let v = Vector3::new(
                    if c & 1 == 0 { p.lo.x } else { p.hi.x },
                    if c & 2 == 0 { p.lo.y } else { p.hi.y },
                    if c & 4 == 0 { p.lo.z } else { p.hi.z },
                )
                .cast::<f64>();
                match cam.project(&v) {
                    Some((u, w)) => {
                        x0 = x0.min(u);
                        x1 = x1.max(u);
                        y0 = y0.min(w);
                        y1 = y1.max(w);
                    }
                    None => return 0, // straddles the camera: not an object of a bin
                }
            }
            let xa = x0.floor().max(0.0) as usize;
            let ya = y0.floor().max(0.0) as usize;
            let xb = (x1.ceil().max(0.0) as usize).min(cam.width);
            let yb = (y1.ceil().max(0.0) as usize).min(cam.height);
            let o = Vector3::zeros();
            let mut count = 0u64;
            for y in ya..yb {
                for x in xa..xb {
                    let d = cam.ray_dir(x, y).cast::<f32>().normalize();
                    if tr.hit_one(k, &o, &d, f32::INFINITY).is_some() {
                        count += 1;
                    }
                }
            }
            count
        })
        .collect()
}
