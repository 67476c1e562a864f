//! The simulated ward as one stepped world: the robots' bodies (drive,
//! encoders, gyro, localisation, front ranger, depth camera; [`body`]), the
//! people and the doors, and the contact bookkeeping that counts collisions.
//! Robots are obstacles for each other: each one's front ranger and camera
//! see the others, people give way to all of them, and a robot touching
//! another counts as a collision of both. It answers in the wire types the
//! real robot body and the dashboard use: [`HwState`] and [`Truth`]. No I/O;
//! one `step` per control tick.

mod body;

use std::sync::Arc;

use ward_nav::grid::front_strip_beams;
use ward_nav::Mission;
use ward_proto::{DepthScan, DoorTruth, HwState, Id, PersonTruth, Pose2, RobotTruth, Truth};

use crate::camera::CameraParams;
use crate::crowd::{Crowd, CrowdError, CrowdParams};
use crate::doors::{DoorParams, Doors};
use crate::dynamics::{DriveInput, DriveParams};
use crate::rng::stream;
use body::Body;

/// Control tick of the simulated robot, s (10 Hz, a common rate for a
/// mobile base's velocity loop over a field bus).
pub const TICK_S: f64 = 0.1;
pub use ward_nav::grid::FRONT_FIELD_MARGIN_M;
/// How far beside the robot's outline the people detector's warning field reaches, m.
pub const PERSON_FIELD_LATERAL_M: f64 = 0.6;
/// `person_range_m` when nobody is in view.
pub const PERSON_RANGE_NONE_M: f64 = 100.0;
/// Clearance reported while nothing has come near yet, m.
pub const CLEARANCE_NONE_M: f64 = 1.0e6;
/// Radius around each robot's start inside which nobody starts walking, m.
const KEEP_CLEAR_M: f64 = 2.0;

/// One robot of the world and where it starts: `start_s_m` along the
/// mission's first leg (A → B), heading along it.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotStart {
    pub id: Id,
    pub start_s_m: f64,
}

#[derive(Debug, Clone)]
pub struct WorldConfig {
    pub seed: u64,
    /// The robots, in order (at least one); the first one's random streams
    /// are the same as a one-robot world's.
    pub robots: Vec<RobotStart>,
    pub tick_s: f64,
    /// Std dev of the localisation estimate (AMCL on a good map: a few cm).
    pub loc_noise_m: f64,
    pub loc_noise_rad: f64,
    pub front_max_range_m: f64,
    pub drive: DriveParams,
    pub crowd: CrowdParams,
    pub doors: DoorParams,
    pub camera: CameraParams,
}

impl WorldConfig {
    /// One robot, `robot`, at the start of the route.
    pub fn new(seed: u64, robot: Id) -> Self {
        WorldConfig {
            seed,
            robots: vec![RobotStart {
                id: robot,
                start_s_m: 0.0,
            }],
            tick_s: TICK_S,
            loc_noise_m: 0.02,
            loc_noise_rad: 0.01,
            front_max_range_m: 8.0,
            drive: DriveParams::default(),
            crowd: CrowdParams::default(),
            doors: DoorParams::default(),
            camera: CameraParams::default(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("people lanes: {0}")]
    Crowd(#[from] CrowdError),
    #[error("a world needs at least one robot")]
    NoRobot,
    #[error("robot {0} appears twice")]
    DuplicateRobot(Id),
    #[error("robot {id} starts {start_s_m} m along the route, outside [0, {len_m:.1}] m")]
    StartOffRoute { id: Id, start_s_m: f64, len_m: f64 },
    #[error("robots {a} and {b} start {gap_m:.2} m apart, centre to centre: they would overlap")]
    StartsOverlap { a: Id, b: Id, gap_m: f64 },
}

pub struct World {
    cfg: WorldConfig,
    mission: Arc<Mission>,
    tick: u64,
    bodies: Vec<Body>,
    crowd: Crowd,
    doors: Doors,
    rng_crowd: rand_chacha::ChaCha8Rng,
    rng_doors: rand_chacha::ChaCha8Rng,
    door_ids: Vec<Id>,
}

/// Distance along a ray from (`x_m`, `y_m`) at `theta_rad` to a circle of
/// `radius_m` at `centre`: 0 from inside it, none when the ray misses.
fn ray_circle(x_m: f64, y_m: f64, theta_rad: f64, centre: [f64; 2], radius_m: f64) -> Option<f64> {
    let oc = [centre[0] - x_m, centre[1] - y_m];
    let c = oc[0] * oc[0] + oc[1] * oc[1] - radius_m * radius_m;
    if c <= 0.0 {
        return Some(0.0);
    }
    let b = oc[0] * theta_rad.cos() + oc[1] * theta_rad.sin();
    let disc = b * b - c;
    (b > 0.0 && disc >= 0.0).then(|| b - disc.sqrt())
}

impl World {
    pub fn new(cfg: WorldConfig, mission: Arc<Mission>) -> Result<Self, WorldError> {
        let layout = mission.layout.clone();
        let leg = &mission.legs[0].path;
        let r = layout.robot_radius_m;
        if cfg.robots.is_empty() {
            return Err(WorldError::NoRobot);
        }
        let mut starts = Vec::with_capacity(cfg.robots.len());
        for (i, rs) in cfg.robots.iter().enumerate() {
            if cfg.robots[..i].iter().any(|o| o.id == rs.id) {
                return Err(WorldError::DuplicateRobot(rs.id.clone()));
            }
            if !(rs.start_s_m.is_finite() && (0.0..=leg.length_m()).contains(&rs.start_s_m)) {
                return Err(WorldError::StartOffRoute {
                    id: rs.id.clone(),
                    start_s_m: rs.start_s_m,
                    len_m: leg.length_m(),
                });
            }
            // The route's own start is the layout's start pose, exactly.
            let xy = if rs.start_s_m == 0.0 {
                layout.start_a_m
            } else {
                leg.point_at(rs.start_s_m)
            };
            for (j, p) in starts.iter().enumerate() {
                let p: &Pose2 = p;
                let gap_m = (p.x_m - xy[0]).hypot(p.y_m - xy[1]);
                if gap_m < 2.0 * r {
                    return Err(WorldError::StartsOverlap {
                        a: cfg.robots[j].id.clone(),
                        b: rs.id.clone(),
                        gap_m,
                    });
                }
            }
            starts.push(Pose2 {
                x_m: xy[0],
                y_m: xy[1],
                theta_rad: leg.heading_at(rs.start_s_m),
            });
        }
        // The first robot's streams are a one-robot world's, so that adding
        // robots leaves the first one's noise alone.
        let streams = |i: usize, part: &str| match i {
            0 => stream(cfg.seed, &format!("world/{part}")),
            _ => stream(cfg.seed, &format!("world/{part}/{i}")),
        };
        let bodies: Vec<Body> = cfg
            .robots
            .iter()
            .zip(&starts)
            .enumerate()
            .map(|(i, (rs, start))| {
                Body::new(
                    rs.id.clone(),
                    cfg.drive.clone(),
                    *start,
                    streams(i, "body"),
                    streams(i, "camera"),
                )
            })
            .collect();
        let mut rng_crowd = stream(cfg.seed, "world/crowd");
        let mut rng_doors = stream(cfg.seed, "world/doors");
        let keep_clear: Vec<([f64; 2], f64)> = starts
            .iter()
            .map(|p| ([p.x_m, p.y_m], KEEP_CLEAR_M))
            .collect();
        let crowd = Crowd::with_keep_clear(
            &layout.people_lanes,
            cfg.crowd.clone(),
            &keep_clear,
            &mut rng_crowd,
        )?;
        let doors = Doors::with_params(&layout.doors, cfg.doors.clone(), &mut rng_doors);
        let door_ids = layout
            .doors
            .iter()
            .map(|d| Id::new(d.id.clone()).unwrap_or_else(|_| Id::new("door").expect("literal id")))
            .collect();
        Ok(World {
            bodies,
            crowd,
            doors,
            rng_crowd,
            rng_doors,
            door_ids,
            tick: 0,
            cfg,
            mission,
        })
    }

    pub fn tick(&self) -> u64 {
        self.tick
    }

    pub fn t_s(&self) -> f64 {
        self.tick as f64 * self.cfg.tick_s
    }

    /// How many robots drive in this world.
    pub fn robots(&self) -> usize {
        self.bodies.len()
    }

    /// Robot `i`'s id (robots in the order of the config).
    pub fn robot_id(&self, i: usize) -> Option<&Id> {
        self.bodies.get(i).map(|b| &b.id)
    }

    /// Index of the robot `id`.
    pub fn index_of(&self, id: &Id) -> Option<usize> {
        self.bodies.iter().position(|b| &b.id == id)
    }

    pub fn collisions(&self, i: usize) -> u32 {
        self.bodies.get(i).map_or(0, |b| b.collisions)
    }

    pub fn pose(&self, i: usize) -> Pose2 {
        self.bodies[i].pose()
    }

    pub fn v_mps(&self, i: usize) -> f64 {
        self.bodies[i].drive.v_mps()
    }

    /// Distance along the ray to the nearest of the other robots' bodies
    /// (robot `i` does not see itself), capped at `max_m`.
    fn robots_raycast(&self, i: usize, x_m: f64, y_m: f64, theta_rad: f64, max_m: f64) -> f64 {
        let r = self.mission.layout.robot_radius_m;
        self.bodies
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .filter_map(|(_, b)| ray_circle(x_m, y_m, theta_rad, b.xy(), r))
            .fold(max_m, f64::min)
    }

    /// Distance from robot `i`'s front to the nearest obstacle in its swept
    /// path straight ahead (a rectangle as wide as the robot plus a margin,
    /// like a safety lidar's protective field), m. Other robots are obstacles.
    pub fn front_range_m(&self, i: usize) -> f64 {
        let p = self.bodies[i].pose();
        let r = self.mission.layout.robot_radius_m;
        let max = self.cfg.front_max_range_m + r;
        let mut best = max;
        for (x, y, front) in front_strip_beams(p.x_m, p.y_m, p.theta_rad, r) {
            let d = self
                .mission
                .grid
                .raycast(x, y, p.theta_rad, max)
                .min(self.crowd.raycast(x, y, p.theta_rad, max))
                .min(self.doors.raycast(x, y, p.theta_rad, max))
                .min(self.robots_raycast(i, x, y, p.theta_rad, max));
            best = best.min(d - front);
        }
        best.clamp(0.0, self.cfg.front_max_range_m)
    }

    /// People detector's warning field of robot `i`: distance ahead (from the
    /// robot's front) of the nearest person within `PERSON_FIELD_LATERAL_M` of the
    /// robot's outline sideways, m. Unlike the protective strip of
    /// `front_range_m` it sees people about to step into the robot's way.
    pub fn person_range_m(&self, i: usize) -> f64 {
        let p = self.bodies[i].pose();
        let r = self.mission.layout.robot_radius_m;
        let (c, s) = (p.theta_rad.cos(), p.theta_rad.sin());
        self.crowd
            .people()
            .iter()
            .filter_map(|q| {
                let d = [q.pos_m[0] - p.x_m, q.pos_m[1] - p.y_m];
                let along = d[0] * c + d[1] * s;
                let lateral = (-d[0] * s + d[1] * c).abs();
                (along > 0.0 && lateral < r + q.radius_m + PERSON_FIELD_LATERAL_M)
                    .then(|| (along - r - q.radius_m).max(0.0))
            })
            .fold(PERSON_RANGE_NONE_M, f64::min)
    }

    /// Robot `i`'s depth camera frame this tick, if it has a camera and a
    /// frame is due (every `period_s`, counted in ticks from tick 0).
    pub fn depth_scan(&mut self, i: usize) -> Option<DepthScan> {
        let cam = &self.cfg.camera;
        let every = (cam.period_s / self.cfg.tick_s).round().max(1.0) as u64;
        if !cam.enabled || self.tick % every != 0 || i >= self.bodies.len() {
            return None;
        }
        let p = self.bodies[i].pose();
        let mount = self.mission.layout.robot_radius_m;
        let (x, y) = (
            p.x_m + mount * p.theta_rad.cos(),
            p.y_m + mount * p.theta_rad.sin(),
        );
        let max = cam.max_range_m;
        let ranges: Vec<f64> = (0..cam.beams())
            .map(|b| {
                let th = p.theta_rad + cam.angle_rad(b);
                self.mission
                    .grid
                    .raycast(x, y, th, max)
                    .min(self.crowd.raycast(x, y, th, max))
                    .min(self.doors.raycast(x, y, th, max))
                    .min(self.robots_raycast(i, x, y, th, max))
                    .min(max)
            })
            .collect();
        let rng = &mut self.bodies[i].rng_camera;
        let ranges_m = ranges.into_iter().map(|d| cam.measure(d, rng)).collect();
        Some(DepthScan {
            robot: self.bodies[i].id.clone(),
            tick: self.tick,
            t_s: self.t_s(),
            mount_ahead_m: mount,
            angle_min_rad: cam.angle_rad(0),
            angle_step_rad: cam.resolution_deg.to_radians(),
            range_max_m: max,
            ranges_m,
        })
    }

    /// What robot `i`'s body reports this tick (sensors with their noise).
    pub fn hw_state(&mut self, i: usize) -> HwState {
        let front_range_m = self.front_range_m(i);
        let person_range_m = self.person_range_m(i);
        let (tick, t_s) = (self.tick, self.t_s());
        let (dt, sd_m, sd_rad) = (
            self.cfg.tick_s,
            self.cfg.loc_noise_m,
            self.cfg.loc_noise_rad,
        );
        let b = &mut self.bodies[i];
        let reading = b.read(dt, sd_m, sd_rad);
        HwState {
            robot: b.id.clone(),
            tick,
            t_s,
            pose: reading.loc,
            wheel_radps: reading.wheel_radps,
            wheel_angle_rad: reading.wheel_angle_rad,
            yaw_rate_radps: reading.yaw_rate_radps,
            front_range_m,
            person_range_m,
            battery_v: b.drive.battery_v(),
        }
    }

    /// The world as it really is this tick.
    pub fn truth(&self) -> Truth {
        let finite = |c: f64| if c.is_finite() { c } else { CLEARANCE_NONE_M };
        Truth {
            tick: self.tick,
            t_s: self.t_s(),
            robots: self
                .bodies
                .iter()
                .map(|b| RobotTruth {
                    robot: b.id.clone(),
                    pose: b.pose(),
                    v_mps: b.drive.v_mps(),
                    omega_radps: b.drive.omega_radps(),
                    collisions: b.collisions,
                    min_clearance_m: finite(b.min_clearance_m),
                    near_person_s: b.near_person_s,
                    robot_collisions: b.robot_collisions,
                    min_robot_clearance_m: finite(b.min_robot_clearance_m),
                })
                .collect(),
            people: self
                .crowd
                .people()
                .iter()
                .map(|p| PersonTruth {
                    id: p.id,
                    x_m: p.pos_m[0],
                    y_m: p.pos_m[1],
                    vx_mps: p.vel_mps[0],
                    vy_mps: p.vel_mps[1],
                })
                .collect(),
            doors: self
                .doors
                .iter()
                .zip(&self.door_ids)
                .map(|((_, open_frac), id)| DoorTruth {
                    door: id.clone(),
                    open_frac: open_frac.clamp(0.0, 1.0),
                })
                .collect(),
        }
    }

    /// Applies `inputs[i]` to robot `i` for one tick (a robot without an
    /// input keeps its last one) and advances everything.
    pub fn step(&mut self, inputs: &[DriveInput]) {
        let dt = self.cfg.tick_s;
        for (b, input) in self.bodies.iter_mut().zip(inputs) {
            b.input = *input;
        }
        for b in &mut self.bodies {
            b.drive.step(dt, b.input);
        }
        let xy: Vec<[f64; 2]> = self.bodies.iter().map(Body::xy).collect();
        self.crowd.step(dt, &xy, &mut self.rng_crowd);
        self.doors.step(dt, &xy, &mut self.rng_doors);
        self.tick += 1;

        let r = self.mission.layout.robot_radius_m;
        for (i, b) in self.bodies.iter_mut().enumerate() {
            let p = xy[i];
            let person = self.crowd.nearest_distance(p) - r;
            let robot = xy
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, q)| (q[0] - p[0]).hypot(q[1] - p[1]) - 2.0 * r)
                .fold(f64::INFINITY, f64::min);
            let blocked =
                self.mission.grid.circle_collides(p[0], p[1], r) || self.doors.blocks(p, r);
            b.book(dt, person, robot, blocked);
        }
    }
}
