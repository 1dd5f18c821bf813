//! Polarization physics (paper 1, eqs. 1-10): the degree of linear polarization of specular and
//! diffuse reflection from a dielectric of refractive index `n`, Fresnel reflectance, and Stokes
//! vectors that add incoherently.
//!
//! Angles: the zenith angle `θ` is between the surface normal and the direction to the camera;
//! the azimuth is the angle of the normal's image-plane projection `(n_x, n_y)` (camera frame:
//! x right, y down), measured from +x towards +y, which is also how AoLP is measured
//! (`binpick_image::augment`'s convention). Specular reflection is polarized perpendicular to the
//! plane of incidence (AoLP = azimuth + π/2); diffuse and transmitted light parallel to it
//! (AoLP = azimuth).

use std::f64::consts::PI;

/// DoLP of diffuse reflection (Atkinson and Hancock; paper 1 eq. 2), `θ` in radians.
pub fn diffuse_dolp(theta: f64, n: f64) -> f64 {
    let (s, c) = theta.sin_cos();
    let s2 = s * s;
    let num = (n - 1.0 / n).powi(2) * s2;
    let den =
        2.0 + 2.0 * n * n - (n + 1.0 / n).powi(2) * s2 + 4.0 * c * (n * n - s2).max(0.0).sqrt();
    if den <= 0.0 {
        0.0
    } else {
        (num / den).clamp(0.0, 1.0)
    }
}

/// DoLP of specular reflection (paper 1 eq. 4), `θ` in radians; 1 at Brewster's angle.
pub fn specular_dolp(theta: f64, n: f64) -> f64 {
    let (s, c) = theta.sin_cos();
    let s2 = s * s;
    let num = 2.0 * s2 * c * (n * n - s2).max(0.0).sqrt();
    let den = n * n - s2 - n * n * s2 + 2.0 * s2 * s2;
    if den.abs() < 1e-300 {
        1.0
    } else {
        (num / den).abs().clamp(0.0, 1.0)
    }
}

/// Brewster's angle `atan(n)`, radians.
pub fn brewster(n: f64) -> f64 {
    n.atan()
}

/// Fresnel reflectances `(R_s, R_p)` for light from air onto a dielectric of index `n` at
/// incidence `θ` (radians).
pub fn fresnel(theta: f64, n: f64) -> (f64, f64) {
    let (si, ci) = theta.sin_cos();
    let st = si / n;
    let ct = (1.0 - st * st).max(0.0).sqrt();
    let rs = (ci - n * ct) / (ci + n * ct);
    let rp = (n * ci - ct) / (n * ci + ct);
    (rs * rs, rp * rp)
}

/// Unpolarized Fresnel reflectance `(R_s + R_p) / 2`.
pub fn reflectance(theta: f64, n: f64) -> f64 {
    let (rs, rp) = fresnel(theta, n);
    0.5 * (rs + rp)
}

/// A linear Stokes vector `(s0, s1, s2)`; circular polarization is not modelled.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stokes {
    /// Total radiance.
    pub s0: f64,
    /// `s0 ρ cos 2φ`.
    pub s1: f64,
    /// `s0 ρ sin 2φ`.
    pub s2: f64,
}

impl Stokes {
    /// Light of radiance `l`, DoLP `rho` and AoLP `phi` (radians).
    pub fn new(l: f64, rho: f64, phi: f64) -> Stokes {
        let (s, c) = (2.0 * phi).sin_cos();
        Stokes {
            s0: l,
            s1: l * rho * c,
            s2: l * rho * s,
        }
    }

    /// Scaled by `k`.
    pub fn scale(self, k: f64) -> Stokes {
        Stokes {
            s0: self.s0 * k,
            s1: self.s1 * k,
            s2: self.s2 * k,
        }
    }

    /// DoLP, 0 where `s0 = 0`.
    pub fn dolp(&self) -> f64 {
        if self.s0 > 0.0 {
            (self.s1.hypot(self.s2) / self.s0).min(1.0)
        } else {
            0.0
        }
    }

    /// AoLP in `[0, π)`.
    pub fn aolp(&self) -> f64 {
        (0.5 * self.s2.atan2(self.s1)).rem_euclid(PI)
    }

    /// What a pixel behind a linear polarizer at `angle` (radians) measures:
    /// `(s0 + s1 cos 2a + s2 sin 2a) / 2`.
    pub fn through_polarizer(&self, angle: f64) -> f64 {
        let (s, c) = (2.0 * angle).sin_cos();
        0.5 * (self.s0 + self.s1 * c + self.s2 * s)
    }
}

/// Incoherent sum (paper 1 eq. 8).
impl std::ops::Add for Stokes {
    type Output = Stokes;
    fn add(self, o: Stokes) -> Stokes {
        Stokes {
            s0: self.s0 + o.s0,
            s1: self.s1 + o.s1,
            s2: self.s2 + o.s2,
        }
    }
}

/// Circular distance between two AoLPs, mod π.
pub fn aolp_distance(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(PI);
    d.min(PI - d)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Eq. 4 is `(R_s - R_p) / (R_s + R_p)` from the Fresnel equations.
    #[test]
    fn specular_curve_equals_fresnel_ratio() {
        for n in [1.3, 1.5, 1.7] {
            for k in 1..89 {
                let th = (k as f64).to_radians();
                let (rs, rp) = fresnel(th, n);
                let want = (rs - rp) / (rs + rp);
                assert!((specular_dolp(th, n) - want).abs() < 1e-9, "n {n} θ {k}°");
            }
            assert!((specular_dolp(brewster(n), n) - 1.0).abs() < 1e-9);
        }
    }

    /// Eq. 2 is `(T_p - T_s) / (T_p + T_s)` for light leaving the medium at `θ` outside.
    #[test]
    fn diffuse_curve_equals_fresnel_transmission() {
        let n = 1.5;
        for k in 1..89 {
            let th = (k as f64).to_radians();
            // Inside angle by Snell, then transmission from the medium into air.
            let ti = (th.sin() / n).asin();
            let (ci, ct) = (ti.cos(), th.cos());
            let rs = ((n * ci - ct) / (n * ci + ct)).powi(2);
            let rp = ((ci - n * ct) / (ci + n * ct)).powi(2);
            let (ts, tp) = (1.0 - rs, 1.0 - rp);
            let want = (tp - ts) / (tp + ts);
            assert!((diffuse_dolp(th, n) - want).abs() < 1e-9, "θ {k}°");
        }
        assert_eq!(diffuse_dolp(0.0, n), 0.0);
    }

    #[test]
    fn stokes_round_trip_and_polarizer_identity() {
        let s = Stokes::new(2.0, 0.4, 2.5) + Stokes::new(1.0, 0.9, 0.3);
        let q = PI / 4.0;
        let (i0, i45, i90, i135) = (
            s.through_polarizer(0.0),
            s.through_polarizer(q),
            s.through_polarizer(2.0 * q),
            s.through_polarizer(3.0 * q),
        );
        assert!((i0 + i90 - i45 - i135).abs() < 1e-12);
        let one = Stokes::new(3.0, 0.25, 2.0);
        assert!((one.dolp() - 0.25).abs() < 1e-12);
        assert!(aolp_distance(one.aolp(), 2.0) < 1e-12);
        assert_eq!(Stokes::default().dolp(), 0.0);
    }
}
