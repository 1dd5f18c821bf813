//! Piles that rest in contact, as a real bin's do: objects are dropped into the bin from a grid
//! of non-overlapping starting poses and simulated with rapier3d until they sleep (seeded; the
//! same seed gives the same pile). Objects collide as their convex hulls (balls and boxes
//! exactly), so meshes never interpenetrate more than the hulls do.
//!
//! The only place rapier's glam types appear: poses go in and come out as nalgebra.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::{
    ColliderBuilder, IntegrationParameters, PhysicsWorld, Pose, RigidBodyBuilder, RigidBodyHandle,
    Rotation, Vector,
};

use crate::error::{Result, SynthError};
use crate::model::{Collider, Model};
use crate::rng::Rng;

/// The bin the pile is dropped into: inner size and wall thickness, bin frame (origin at the
/// centre of the inner floor, z up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BinShape {
    /// Inner length (x), width (y), height (z), metres.
    pub inner: [f32; 3],
    /// Walls and floor, metres.
    pub wall: f32,
}

/// A flat static obstacle lying in the bin (a print-out spoof): box half extents and pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Half extents.
    pub half: [f32; 3],
    /// Pose in the bin frame.
    pub pose: Isometry3<f64>,
}

/// A finished pile.
#[derive(Debug, Clone, PartialEq)]
pub struct Pile {
    /// For each object that stayed in the bin: its index in the request and its pose (model to
    /// bin frame).
    pub objects: Vec<(usize, Isometry3<f64>)>,
    /// Simulation steps run.
    pub steps: usize,
    /// Largest penetration depth between two colliders at rest, metres.
    pub max_penetration: f32,
}

/// Simulation settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PileParams {
    /// Time step, seconds.
    pub dt: f32,
    /// Most steps (stops earlier when everything sleeps).
    pub max_steps: usize,
    /// Friction coefficient.
    pub friction: f32,
    /// Restitution.
    pub restitution: f32,
}

impl Default for PileParams {
    fn default() -> Self {
        PileParams {
            dt: 1.0 / 120.0,
            max_steps: 900,
            friction: 0.6,
            restitution: 0.05,
        }
    }
}

fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let q = iso.rotation.quaternion();
    let t = iso.translation.vector;
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

fn from_pose(p: &Pose) -> Isometry3<f64> {
    let (t, r) = (p.translation, p.rotation);
    Isometry3::from_parts(
        Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        UnitQuaternion::from_quaternion(Quaternion::new(
            r.w as f64, r.x as f64, r.y as f64, r.z as f64,
        )),
    )
}

/// Drops `which.len()` objects (`which[k]` indexes `models`) into the bin. Starting poses are
/// random (seeded) on a grid of cells one diameter wide above the rim, layer by layer, each
/// layer's grid shifted at random within the floor's spare room.
pub fn drop_pile(
    models: &[&Model],
    which: &[usize],
    bin: &BinShape,
    obstacles: &[Obstacle],
    params: &PileParams,
    seed: u64,
) -> Result<Pile> {
    if !(bin.inner.iter().all(|v| v.is_finite() && *v > 0.0) && bin.wall > 0.0) {
        return Err(SynthError::param(
            "bin",
            format!(
                "inner size {:?} and wall {} must be positive",
                bin.inner, bin.wall
            ),
        ));
    }
    check_request(models, which, params)?;
    let [lx, ly, lz] = bin.inner;
    // Thick static walls so nothing tunnels; the renderer draws the thin ones.
    let th = 0.1f32;
    let wall = |hx: f32, hy: f32, hz: f32, x: f32, y: f32, z: f32| {
        ColliderBuilder::cuboid(hx, hy, hz)
            .translation(Vector::new(x, y, z))
            .friction(params.friction)
            .restitution(params.restitution)
    };
    let mut statics = vec![
        wall(lx / 2.0 + th, ly / 2.0 + th, th, 0.0, 0.0, -th),
        wall(th / 2.0, ly / 2.0 + th, lz, lx / 2.0 + th / 2.0, 0.0, lz),
        wall(th / 2.0, ly / 2.0 + th, lz, -lx / 2.0 - th / 2.0, 0.0, lz),
        wall(lx / 2.0 + th, th / 2.0, lz, 0.0, ly / 2.0 + th / 2.0, lz),
        wall(lx / 2.0 + th, th / 2.0, lz, 0.0, -ly / 2.0 - th / 2.0, lz),
    ];
    for o in obstacles {
        statics.push(
            ColliderBuilder::cuboid(o.half[0], o.half[1], o.half[2])
                .position(to_pose(&o.pose))
                .friction(params.friction),
        );
    }
    let cell = which
        .iter()
        .map(|&k| models[k].diameter)
        .fold(0.0f32, f32::max)
        * 1.1;
    let (nx, ny) = ((lx / cell) as usize, (ly / cell) as usize);
    if which.is_empty() {
        return Ok(Pile {
            objects: vec![],
            steps: 0,
            max_penetration: 0.0,
        });
    }
    if nx == 0 || ny == 0 {
        return Err(SynthError::param(
            "objects",
            format!(
                "an object {cell:.3} m across does not fit the bin's {lx} x {ly} m floor \
                 (check --mesh-scale)"
            ),
        ));
    }
    let mut rng = Rng::new(seed);
    // Each layer's grid is shifted by its own random offset within the floor's spare room
    // (what the cells leave of the bin's length and width), as parts poured from above land
    // all over the floor. Unshifted, every layer dropped onto the same spots: a part wider
    // than half the bin (one cell a layer) fell onto the one below it, and flat parts stacked
    // into a tower far above the rim (16 boxes of 17 x 9 x 4 cm: 0.78 m). The offsets come from
    // a stream of their own, so the orientations and the jitter are drawn as before.
    let mut spread = Rng::new(seed ^ 0x5350_5245_4144_0001);
    let (room_x, room_y) = (lx - nx as f32 * cell, ly - ny as f32 * cell);
    let mut offset = (0.0f32, 0.0f32);
    let mut starts = Vec::with_capacity(which.len());
    for k in 0..which.len() {
        let (layer, slot) = (k / (nx * ny), k % (nx * ny));
        if slot == 0 {
            offset = (
                spread.range(0.0, room_x as f64) as f32,
                spread.range(0.0, room_y as f64) as f32,
            );
        }
        let (i, j) = (slot % nx, slot / nx);
        // Bounding spheres (radius diameter / 2) never overlap at the start.
        let slack = cell / 1.1 * 0.1;
        let x =
            -lx / 2.0 + offset.0 + cell * (i as f32 + 0.5) + rng.range(-0.5, 0.5) as f32 * slack;
        let y =
            -ly / 2.0 + offset.1 + cell * (j as f32 + 0.5) + rng.range(-0.5, 0.5) as f32 * slack;
        let z = lz + cell * (layer as f32 + 0.6);
        let q = rng.quaternion();
        let rot = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
        starts.push((
            k,
            Isometry3::from_parts(Translation3::new(x as f64, y as f64, z as f64), rot),
        ));
    }
    settle(models, which, &starts, statics, params, |c| {
        c.x.abs() < lx as f64 / 2.0 && c.y.abs() < ly as f64 / 2.0 && c.z > -0.01
    })
}

/// Scatters objects over a table (the plane z = 0, 3 x 3 m, no walls) within `half` (x, y half
/// extents) of its centre, as on a desk: each stands in its model's own upright pose (z up,
/// random yaw) with probability `upright`, else starts in a random orientation, and drops a
/// millimetre onto the table or the objects beside it. Footprints never overlap at the start
/// (upright: the box's horizontal half diagonal; else the bounding sphere); an object for
/// which 60 random places find no room is left out, so a crowded request gives a packed table
/// of fewer objects. `which` is placed in order (list the parts before the distractors).
pub fn scatter_on_table(
    models: &[&Model],
    which: &[usize],
    half: [f32; 2],
    upright: f64,
    params: &PileParams,
    seed: u64,
) -> Result<Pile> {
    if !(half
        .iter()
        .all(|v| v.is_finite() && *v > 0.0 && *v <= TABLE_HALF)
        && (0.0..=1.0).contains(&upright))
    {
        return Err(SynthError::param(
            "table",
            format!(
                "half extents {half:?} must be in (0, {TABLE_HALF}] m and the upright share \
                 {upright} in [0, 1]"
            ),
        ));
    }
    check_request(models, which, params)?;
    let th = 0.1f32;
    let statics = vec![
        ColliderBuilder::cuboid(TABLE_HALF, TABLE_HALF, th)
            .translation(Vector::new(0.0, 0.0, -th))
            .friction(params.friction)
            .restitution(params.restitution),
    ];
    let mut rng = Rng::new(seed);
    let mut placed: Vec<([f64; 2], f64)> = Vec::new();
    let mut starts = Vec::new();
    for (k, &m) in which.iter().enumerate() {
        let model = models[m];
        let (lo, hi) = bounds(model)?;
        let stand = rng.unit() < upright;
        let (rot, r, z) = if stand {
            let yaw = rng.range(0.0, std::f64::consts::TAU);
            let (dx, dy) = ((hi.x - lo.x) as f64, (hi.y - lo.y) as f64);
            (
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
                0.5 * dx.hypot(dy),
                0.5 * (hi.z - lo.z) as f64 + 1e-3,
            )
        } else {
            let q = rng.quaternion();
            let r = 0.5 * model.diameter as f64;
            (
                UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3])),
                r,
                r + 1e-3,
            )
        };
        let spot = (0..60).find_map(|_| {
            let p = [
                rng.range(-half[0] as f64, half[0] as f64),
                rng.range(-half[1] as f64, half[1] as f64),
            ];
            placed
                .iter()
                .all(|(q, rq)| (p[0] - q[0]).hypot(p[1] - q[1]) > r + rq + 1e-3)
                .then_some(p)
        });
        if let Some(p) = spot {
            placed.push((p, r));
            starts.push((
                k,
                Isometry3::from_parts(Translation3::new(p[0], p[1], z), rot),
            ));
        }
    }
    let edge = TABLE_HALF as f64;
    settle(models, which, &starts, statics, params, |c| {
        c.x.abs() < edge && c.y.abs() < edge && c.z > -0.01
    })
}

/// Half the side of [`scatter_on_table`]'s table, metres.
pub const TABLE_HALF: f32 = 1.5;

fn check_request(models: &[&Model], which: &[usize], params: &PileParams) -> Result<()> {
    if !(params.dt > 0.0 && params.dt <= 0.05) || params.max_steps == 0 {
        return Err(SynthError::param(
            "pile",
            format!(
                "time step {} s must be in (0, 0.05] and steps {} positive",
                params.dt, params.max_steps
            ),
        ));
    }
    if let Some(&k) = which.iter().find(|&&k| k >= models.len()) {
        return Err(SynthError::param(
            "pile",
            format!("model index {k} but {} models", models.len()),
        ));
    }
    Ok(())
}

fn bounds(model: &Model) -> Result<(nalgebra::Point3<f32>, nalgebra::Point3<f32>)> {
    model.mesh.bounds().ok_or_else(|| SynthError::BadMesh {
        name: model.name.clone(),
        msg: "has no vertices".into(),
    })
}

/// Simulates the objects from their starting poses (`(k, body pose)`: `which[k]`'s model, its
/// box centre at the pose) among the static colliders until they sleep, separates what the
/// solver left overlapping, and keeps those whose centre `inside` accepts.
// Long on purpose: one rapier world is built, stepped and read back here, and its bodies,
// colliders and handles are shared by every phase; split, each part would take them all.
fn settle(
    models: &[&Model],
    which: &[usize],
    starts: &[(usize, Isometry3<f64>)],
    statics: Vec<ColliderBuilder>,
    params: &PileParams,
    inside: impl Fn(&Vector3<f64>) -> bool,
) -> Result<Pile> {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    world.integration_parameters = IntegrationParameters {
        dt: params.dt,
        // Parts are centimetres across: scale the solver's tolerances (slop 0.5 mm, not 5 mm).
        length_unit: 1.0,
        num_solver_iterations: 8,
        ..IntegrationParameters::default()
    };
    for c in statics {
        world.insert_collider(c, None);
    }
    let mut bodies: Vec<(usize, RigidBodyHandle, Vector3<f64>)> = Vec::new();
    for &(k, iso) in starts {
        let model = models[which[k]];
        // Place the model so that its bounding-box centre is at the start pose.
        let (lo, hi) = bounds(model)?;
        let c = ((lo.coords + hi.coords) * 0.5).cast::<f64>();
        let shape = match model.collider {
            Collider::Ball(r) => Some(ColliderBuilder::ball(r).translation(Vector::new(
                -c.x as f32,
                -c.y as f32,
                -c.z as f32,
            ))),
            Collider::Cuboid(h) => Some(
                ColliderBuilder::cuboid(h[0], h[1], h[2]).translation(Vector::new(
                    -c.x as f32,
                    -c.y as f32,
                    -c.z as f32,
                )),
            ),
            Collider::Hull => {
                let pts: Vec<Vector> = model
                    .mesh
                    .vertices
                    .iter()
                    .map(|p| {
                        let q = p.coords - c.cast::<f32>();
                        Vector::new(q.x, q.y, q.z)
                    })
                    .collect();
                ColliderBuilder::convex_hull(&pts)
            }
        }
        .ok_or_else(|| SynthError::BadMesh {
            name: model.name.clone(),
            msg: "its convex hull is degenerate (a flat or empty mesh cannot be dropped)".into(),
        })?;
        let (h, _) = world.insert(
            RigidBodyBuilder::dynamic()
                .pose(to_pose(&iso))
                .ccd_enabled(true)
                .linear_damping(0.1)
                .angular_damping(0.3),
            shape
                .density(1000.0)
                .friction(params.friction)
                .restitution(params.restitution),
        );
        bodies.push((k, h, c));
    }
    let mut steps = 0;
    while steps < params.max_steps {
        world.step();
        steps += 1;
        if steps > 30
            && world
                .bodies
                .iter()
                .all(|(_, b)| !b.is_dynamic() || b.is_sleeping())
        {
            break;
        }
    }
    // The solver leaves heavy stacks slightly interpenetrating (centimetres at the bottom of a
    // 30-part pile). A separation pass fixes that: exact contact queries at the final poses, and
    // of two overlapping objects the upper one is lifted (out of a wall: pushed along the
    // contact normal), until nothing overlaps by more than 0.5 mm.
    let mut poses: Vec<Pose> = bodies
        .iter()
        .map(|(_, h, _)| {
            world
                .bodies
                .get(*h)
                .map_or(Pose::IDENTITY, |b| *b.position())
        })
        .collect();
    let dyn_shapes: Vec<rapier3d::parry::shape::SharedShape> = bodies
        .iter()
        .filter_map(|(_, h, _)| {
            let b = world.bodies.get(*h)?;
            let c = b.colliders().first()?;
            let col = world.colliders.get(*c)?;
            // Collider offset relative to the body.
            Some((
                col.shared_shape().clone(),
                *col.position_wrt_parent().unwrap_or(&Pose::IDENTITY),
            ))
        })
        .map(|(s, off)| rapier3d::parry::shape::SharedShape::compound(vec![(off, s)]))
        .collect();
    let statics: Vec<(Pose, rapier3d::parry::shape::SharedShape)> = world
        .colliders
        .iter()
        .filter(|(_, c)| c.parent().is_none())
        .map(|(_, c)| (*c.position(), c.shared_shape().clone()))
        .collect();
    let tol = 5e-4f32;
    let contact = |pa: &Pose,
                   a: &dyn rapier3d::parry::shape::Shape,
                   pb: &Pose,
                   b: &dyn rapier3d::parry::shape::Shape| {
        rapier3d::parry::query::contact(pa, a, pb, b, 0.0)
            .ok()
            .flatten()
    };
    let mut max_penetration = 0.0f32;
    if dyn_shapes.len() == poses.len() {
        for _pass in 0..30 {
            let mut moved = false;
            for i in 0..poses.len() {
                for (sp, ss) in &statics {
                    let hit = contact(&poses[i], dyn_shapes[i].as_ref(), sp, ss.as_ref());
                    if let Some(c) = hit.filter(|c| -c.dist > tol) {
                        // normal1 points from shape 1 (the object) towards the wall.
                        poses[i].translation -= c.normal1 * (-c.dist + 2e-4);
                        moved = true;
                    }
                }
                for j in 0..poses.len() {
                    if i == j || poses[j].translation.z > poses[i].translation.z {
                        continue; // i is the upper one of the pair
                    }
                    let hit = contact(
                        &poses[i],
                        dyn_shapes[i].as_ref(),
                        &poses[j],
                        dyn_shapes[j].as_ref(),
                    );
                    if let Some(c) = hit.filter(|c| -c.dist > tol) {
                        let nz = (-c.normal1.z).max(0.3);
                        poses[i].translation.z += (-c.dist + 2e-4) / nz;
                        moved = true;
                    }
                }
            }
            if !moved {
                break;
            }
        }
        for i in 0..poses.len() {
            for (sp, ss) in &statics {
                if let Some(c) = contact(&poses[i], dyn_shapes[i].as_ref(), sp, ss.as_ref()) {
                    max_penetration = max_penetration.max(-c.dist);
                }
            }
            for j in i + 1..poses.len() {
                if let Some(c) = contact(
                    &poses[i],
                    dyn_shapes[i].as_ref(),
                    &poses[j],
                    dyn_shapes[j].as_ref(),
                ) {
                    max_penetration = max_penetration.max(-c.dist);
                }
            }
        }
    }
    let mut objects = Vec::new();
    for ((k, _, centre), pose) in bodies.into_iter().zip(&poses) {
        let body = from_pose(pose);
        let iso = body * Translation3::from(-centre);
        let c = body.translation.vector;
        if c.z.is_finite() && inside(&c) {
            objects.push((k, iso));
        }
    }
    Ok(Pile {
        objects,
        steps,
        max_penetration,
    })
}
