//! A bounding-volume hierarchy over one mesh's triangles (binned SAH), and the ray queries the
//! renderer needs: the nearest hit and "is anything in the way".
//!
//! Built once per model and shared by every instance of it; instances are tested by moving the
//! ray into the model's frame (see [`crate::render`]).

use nalgebra::Vector3;

/// A ray `o + t d`, `t` in `[0, t_max)`; `d` need not be unit length.
#[derive(Debug, Clone, Copy)]
pub struct Ray {
    /// Origin.
    pub o: Vector3<f32>,
    /// Direction.
    pub d: Vector3<f32>,
}

/// The nearest hit of a ray on a mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Ray parameter.
    pub t: f32,
    /// Triangle index (into the mesh's faces).
    pub tri: u32,
    /// Barycentric coordinates of vertices 1 and 2.
    pub u: f32,
    /// See `u`.
    pub v: f32,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    min: [f32; 3],
    max: [f32; 3],
    /// Leaf: first primitive; inner: index of the left child (the right one follows it).
    first: u32,
    /// Primitives in a leaf; 0 for an inner node.
    count: u32,
}

#[derive(Debug, Clone, Copy)]
struct Tri {
    v0: Vector3<f32>,
    e1: Vector3<f32>,
    e2: Vector3<f32>,
}

/// A triangle BVH.
#[derive(Debug, Clone)]
pub struct Bvh {
    nodes: Vec<Node>,
    /// Triangles in leaf order.
    tris: Vec<Tri>,
    /// Original face index of each triangle in leaf order.
    ids: Vec<u32>,
}

const BINS: usize = 12;
const LEAF: usize = 4;

#[derive(Clone, Copy)]
struct Aabb {
    min: Vector3<f32>,
    max: Vector3<f32>,
}

impl Aabb {
    fn empty() -> Aabb {
        Aabb {
            min: Vector3::repeat(f32::INFINITY),
            max: Vector3::repeat(f32::NEG_INFINITY),
        }
    }
    fn grow(&mut self, p: &Vector3<f32>) {
        self.min = self.min.inf(p);
        self.max = self.max.sup(p);
    }
    fn merge(&mut self, b: &Aabb) {
        self.min = self.min.inf(&b.min);
        self.max = self.max.sup(&b.max);
    }
    fn area(&self) -> f32 {
        let e = self.max - self.min;
        if e.x < 0.0 {
            return 0.0;
        }
        e.x * e.y + e.y * e.z + e.z * e.x
    }
}

impl Bvh {
    /// Builds the tree over triangles given by their corners. Degenerate triangles are kept (a ray
    /// never hits them).
    // Long on purpose: binned SAH over an explicit stack of ranges; the bins, the centroid
    // bounds and the node array are one state that every split step updates.
    pub fn build(corners: &[[Vector3<f32>; 3]]) -> Bvh {
        let n = corners.len();
        let boxes: Vec<Aabb> = corners
            .iter()
            .map(|c| {
                let mut b = Aabb::empty();
                c.iter().for_each(|p| b.grow(p));
                b
            })
            .collect();
        let cents: Vec<Vector3<f32>> = boxes.iter().map(|b| (b.min + b.max) * 0.5).collect();
        let mut idx: Vec<u32> = (0..n as u32).collect();
        let mut nodes = vec![Node {
            min: [0.0; 3],
            max: [0.0; 3],
            first: 0,
            count: n as u32,
        }];
        // (node, start, end) work list.
        let mut work = vec![(0usize, 0usize, n)];
        while let Some((ni, s, e)) = work.pop() {
            let mut bb = Aabb::empty();
            let mut cb = Aabb::empty();
            for &i in &idx[s..e] {
                bb.merge(&boxes[i as usize]);
                cb.grow(&cents[i as usize]);
            }
            nodes[ni].min = bb.min.into();
            nodes[ni].max = bb.max.into();
            nodes[ni].first = s as u32;
            nodes[ni].count = (e - s) as u32;
            if e - s <= LEAF {
                continue;
            }
            // Binned SAH over the widest centroid axis.
            let ext = cb.max - cb.min;
            let axis = if ext.x >= ext.y && ext.x >= ext.z {
                0
            } else if ext.y >= ext.z {
                1
            } else {
                2
            };
            if ext[axis] <= 0.0 {
                continue; // all centroids coincide: a leaf
            }
            let scale = BINS as f32 / ext[axis];
            let bin_of = |i: u32| -> usize {
                (((cents[i as usize][axis] - cb.min[axis]) * scale) as usize).min(BINS - 1)
            };
            let mut bins = [(Aabb::empty(), 0usize); BINS];
            for &i in &idx[s..e] {
                let b = &mut bins[bin_of(i)];
                b.0.merge(&boxes[i as usize]);
                b.1 += 1;
            }
            let mut best = (f32::INFINITY, 0usize);
            let mut left = [(0.0f32, 0usize); BINS];
            let (mut acc, mut cnt) = (Aabb::empty(), 0);
            for k in 0..BINS - 1 {
                acc.merge(&bins[k].0);
                cnt += bins[k].1;
                left[k] = (acc.area(), cnt);
            }
            let (mut acc, mut cnt) = (Aabb::empty(), 0);
            for k in (1..BINS).rev() {
                acc.merge(&bins[k].0);
                cnt += bins[k].1;
                let (la, lc) = left[k - 1];
                let cost = la * lc as f32 + acc.area() * cnt as f32;
                if lc > 0 && cnt > 0 && cost < best.0 {
                    best = (cost, k);
                }
            }
            if !best.0.is_finite() || best.0 >= bb.area() * (e - s) as f32 {
                continue; // splitting does not pay
            }
            // Partition by bin.
            let (mut i, mut j) = (s, e);
            while i < j {
                if bin_of(idx[i]) < best.1 {
                    i += 1;
                } else {
                    j -= 1;
                    idx.swap(i, j);
                }
            }
            if i == s || i == e {
                continue;
            }
            let l = nodes.len();
            nodes[ni].first = l as u32;
            nodes[ni].count = 0;
            let blank = Node {
                min: [0.0; 3],
                max: [0.0; 3],
                first: 0,
                count: 0,
            };
            nodes.push(blank);
            nodes.push(blank);
            work.push((l, s, i));
            work.push((l + 1, i, e));
        }
        let tris = idx
            .iter()
            .map(|&i| {
                let c = &corners[i as usize];
                Tri {
                    v0: c[0],
                    e1: c[1] - c[0],
                    e2: c[2] - c[0],
                }
            })
            .collect();
        Bvh {
            nodes,
            tris,
            ids: idx,
        }
    }

    /// The bounds of everything, `None` for an empty tree.
    pub fn bounds(&self) -> Option<(Vector3<f32>, Vector3<f32>)> {
        if self.tris.is_empty() {
            return None;
        }
        let n = &self.nodes[0];
        Some((n.min.into(), n.max.into()))
    }

    /// The nearest hit with `t < t_max`.
    pub fn intersect(&self, ray: &Ray, t_max: f32) -> Option<Hit> {
        self.traverse(ray, t_max, false)
    }

    /// Whether any triangle is hit with `t < t_max`.
    pub fn occluded(&self, ray: &Ray, t_max: f32) -> bool {
        self.traverse(ray, t_max, true).is_some()
    }

    fn traverse(&self, ray: &Ray, t_max: f32, any: bool) -> Option<Hit> {
        if self.tris.is_empty() {
            return None;
        }
        let inv = Vector3::new(1.0 / ray.d.x, 1.0 / ray.d.y, 1.0 / ray.d.z);
        let mut best: Option<Hit> = None;
        let mut t_best = t_max;
        let mut stack = [0u32; 64];
        let mut sp = 0usize;
        let mut node = 0usize;
        slab(&self.nodes[0], ray, &inv, t_best)?;
        loop {
            let nd = &self.nodes[node];
            if nd.count > 0 {
                let f = nd.first as usize;
                for k in f..f + nd.count as usize {
                    if let Some((t, u, v)) = tri_hit(&self.tris[k], ray, t_best) {
                        t_best = t;
                        best = Some(Hit {
                            t,
                            tri: self.ids[k],
                            u,
                            v,
                        });
                        if any {
                            return best;
                        }
                    }
                }
            } else {
                let l = nd.first as usize;
                let tl = slab(&self.nodes[l], ray, &inv, t_best);
                let tr = slab(&self.nodes[l + 1], ray, &inv, t_best);
                match (tl, tr) {
                    (Some(a), Some(b)) => {
                        let (near, far) = if a <= b { (l, l + 1) } else { (l + 1, l) };
                        if sp < stack.len() {
                            stack[sp] = far as u32;
                            sp += 1;
                        }
                        node = near;
                        continue;
                    }
                    (Some(_), None) => {
                        node = l;
                        continue;
                    }
                    (None, Some(_)) => {
                        node = l + 1;
                        continue;
                    }
                    (None, None) => {}
                }
            }
            if sp == 0 {
                break;
            }
            sp -= 1;
            node = stack[sp] as usize;
        }
        best
    }
}

#[inline]
fn slab(n: &Node, ray: &Ray, inv: &Vector3<f32>, t_max: f32) -> Option<f32> {
    let mut t0 = 0.0f32;
    let mut t1 = t_max;
    for a in 0..3 {
        let ta = (n.min[a] - ray.o[a]) * inv[a];
        let tb = (n.max[a] - ray.o[a]) * inv[a];
        let (lo, hi) = if ta <= tb { (ta, tb) } else { (tb, ta) };
        // NaN (0 * inf on a slab face) leaves the bounds as they are.
        if lo > t0 {
            t0 = lo;
        }
        if hi < t1 {
            t1 = hi;
        }
    }
    (t0 <= t1).then_some(t0)
}

/// Möller-Trumbore, both faces; `t` in `(1e-6, t_max)`.
#[inline]
fn tri_hit(tr: &Tri, ray: &Ray, t_max: f32) -> Option<(f32, f32, f32)> {
    let p = ray.d.cross(&tr.e2);
    let det = tr.e1.dot(&p);
    if det.abs() < 1e-12 {
        return None;
    }
    let inv = 1.0 / det;
    let s = ray.o - tr.v0;
    let u = s.dot(&p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(&tr.e1);
    let v = ray.d.dot(&q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = tr.e2.dot(&q) * inv;
    (t > 1e-6 && t < t_max).then_some((t, u, v))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rng(state: &mut u64) -> f32 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 40) as f32) / (1u64 << 24) as f32
    }

    /// The tree's nearest hit equals testing every triangle.
    #[test]
    fn nearest_hit_equals_brute_force() {
        let mut s = 7u64;
        let tris: Vec<[Vector3<f32>; 3]> = (0..500)
            .map(|_| {
                let c = Vector3::new(rng(&mut s), rng(&mut s), rng(&mut s)) * 2.0;
                let mut v = [c; 3];
                for p in v.iter_mut().skip(1) {
                    *p = c + Vector3::new(rng(&mut s), rng(&mut s), rng(&mut s)) * 0.3;
                }
                v
            })
            .collect();
        let bvh = Bvh::build(&tris);
        let mut hits = 0;
        for _ in 0..2000 {
            let o = Vector3::new(rng(&mut s), rng(&mut s), -1.0);
            let d = Vector3::new(rng(&mut s) - 0.5, rng(&mut s) - 0.5, 1.0);
            let ray = Ray { o, d };
            let brute = tris
                .iter()
                .enumerate()
                .filter_map(|(i, c)| {
                    let t = Tri {
                        v0: c[0],
                        e1: c[1] - c[0],
                        e2: c[2] - c[0],
                    };
                    tri_hit(&t, &ray, f32::INFINITY).map(|h| (h.0, i as u32))
                })
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let got = bvh.intersect(&ray, f32::INFINITY).map(|h| (h.t, h.tri));
            assert_eq!(got, brute);
            assert_eq!(
                bvh.occluded(&ray, f32::INFINITY),
                brute.is_some(),
                "occlusion disagrees"
            );
            hits += usize::from(brute.is_some());
        }
        assert!(hits > 200, "the test rays should hit often ({hits})");
    }
}
