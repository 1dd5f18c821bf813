//! Colour maps for previews people look at: AoLP in a cyclic map (hue around the colour wheel,
//! so 0 and π meet), DoLP in a perceptual one (viridis).

/// Viridis at 9 evenly spaced stops (matplotlib's values), interpolated linearly.
const VIRIDIS: [[f32; 3]; 9] = [
    [0.267, 0.005, 0.329],
    [0.283, 0.141, 0.458],
    [0.254, 0.265, 0.530],
    [0.207, 0.372, 0.553],
    [0.164, 0.471, 0.558],
    [0.128, 0.567, 0.551],
    [0.135, 0.659, 0.518],
    [0.267, 0.749, 0.441],
    [0.993, 0.906, 0.144],
];

/// Viridis at `t` in `[0, 1]` (clamped; NaN maps to 0) as 8-bit RGB.
pub fn viridis(t: f32) -> [u8; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) } * 8.0;
    let k = (t.floor() as usize).min(7);
    let f = t - k as f32;
    let (a, b) = (VIRIDIS[k], VIRIDIS[k + 1]);
    [0, 1, 2].map(|i| ((a[i] + (b[i] - a[i]) * f) * 255.0).round() as u8)
}

/// A fully saturated hue for angle `a` radians of a `period` (π for AoLP), as 8-bit RGB.
pub fn cyclic(a: f32, period: f32) -> [u8; 3] {
    let h = if a.is_finite() {
        (a / period).rem_euclid(1.0) * 6.0
    } else {
        0.0
    };
    let k = (h.floor() as i32).rem_euclid(6);
    let f = h - h.floor();
    let (q, t) = (1.0 - f, f);
    let (r, g, b) = match k {
        0 => (1.0, t, 0.0),
        1 => (q, 1.0, 0.0),
        2 => (0.0, 1.0, t),
        3 => (0.0, q, 1.0),
        4 => (t, 0.0, 1.0),
        _ => (1.0, 0.0, q),
    };
    [r, g, b].map(|v: f32| (v * 255.0).round() as u8)
}
