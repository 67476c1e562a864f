//! The simulated ward as one stepped world: the robot's body (drive,
//! encoders, gyro, localisation, front ranger), the people and the doors,
//! and the contact bookkeeping that counts collisions. It answers in the
//! wire types the real robot body and the dashboard use: [`HwState`] and
//! [`Truth`]. No I/O; one `step` per control tick.

use std::sync::Arc;

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use ward_nav::grid::front_strip_beams;
use ward_nav::Mission;
use ward_proto::{DepthScan, DoorTruth, HwState, Id, PersonTruth, Pose2, RobotTruth, Truth};

use crate::camera::CameraParams;
use crate::crowd::{Crowd, CrowdError, CrowdParams};
use crate::doors::{DoorParams, Doors};
use crate::dynamics::{
    self, DiffDrive, DriveInput, DriveParams, EncoderParams, Encoders, Gyro, GyroParams,
};
use crate::rng::stream;

/// Control tick of the simulated robot, s (10 Hz, a common rate for a
/// mobile base's velocity loop over a field bus).
pub const TICK_S: f64 = 0.1;
pub use ward_nav::grid::FRONT_FIELD_MARGIN_M;
/// How far beside the robot's outline the people detector's warning field reaches, m.
pub const PERSON_FIELD_LATERAL_M: f64 = 0.6;
/// `person_range_m` when nobody is in view.
pub const PERSON_RANGE_NONE_M: f64 = 100.0;

#[derive(Debug, Clone)]
pub struct WorldConfig {
    pub seed: u64,
    pub robot: Id,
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
    pub fn new(seed: u64, robot: Id) -> Self {
        WorldConfig {
            seed,
            robot,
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
}

pub struct World {
    cfg: WorldConfig,
    mission: Arc<Mission>,
    tick: u64,
    drive: DiffDrive,
    encoders: Encoders,
    gyro: Gyro,
    crowd: Crowd,
    doors: Doors,
    rng_body: ChaCha8Rng,
    rng_crowd: ChaCha8Rng,
    rng_doors: ChaCha8Rng,
    rng_camera: ChaCha8Rng,
    door_ids: Vec<Id>,
    collisions: u32,
    in_contact: bool,
    min_clearance_m: f64,
    near_person_s: f64,
}

impl World {
    pub fn new(cfg: WorldConfig, mission: Arc<Mission>) -> Result<Self, WorldError> {
        let layout = mission.layout.clone();
        let start = Pose2 {
            x_m: layout.start_a_m[0],
            y_m: layout.start_a_m[1],
            theta_rad: mission.legs[0].path.heading_at(0.0),
        };
        let mut rng_body = stream(cfg.seed, "world/body");
        let mut rng_crowd = stream(cfg.seed, "world/crowd");
        let mut rng_doors = stream(cfg.seed, "world/doors");
        let crowd = Crowd::with_keep_clear(
            &layout.people_lanes,
            cfg.crowd.clone(),
            Some((layout.start_a_m, 2.0)),
            &mut rng_crowd,
        )?;
        let doors = Doors::with_params(&layout.doors, cfg.doors.clone(), &mut rng_doors);
        let gyro = Gyro::new(GyroParams::default(), &mut rng_body);
        let door_ids = layout
            .doors
            .iter()
            .map(|d| Id::new(d.id.clone()).unwrap_or_else(|_| Id::new("door").expect("literal id")))
            .collect();
        Ok(World {
            drive: DiffDrive::new(
                cfg.drive.clone(),
                dynamics::Pose2 {
                    x_m: start.x_m,
                    y_m: start.y_m,
                    theta_rad: start.theta_rad,
                },
            ),
            encoders: Encoders::new(EncoderParams::default()),
            gyro,
            crowd,
            doors,
            rng_body,
            rng_crowd,
            rng_doors,
            rng_camera: stream(cfg.seed, "world/camera"),
            door_ids,
            collisions: 0,
            in_contact: false,
            min_clearance_m: f64::INFINITY,
            near_person_s: 0.0,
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

    pub fn robot_id(&self) -> &Id {
        &self.cfg.robot
    }

    pub fn collisions(&self) -> u32 {
        self.collisions
    }

    pub fn pose(&self) -> Pose2 {
        let p = self.drive.pose();
        Pose2 {
            x_m: p.x_m,
            y_m: p.y_m,
            theta_rad: p.theta_rad,
        }
    }

    pub fn v_mps(&self) -> f64 {
        self.drive.v_mps()
    }

    /// Distance from the robot's front to the nearest obstacle in its swept
    /// path straight ahead (a rectangle as wide as the robot plus a margin,
    /// like a safety lidar's protective field), m.
    pub fn front_range_m(&self) -> f64 {
        let p = self.drive.pose();
        let r = self.mission.layout.robot_radius_m;
        let max = self.cfg.front_max_range_m + r;
        let mut best = max;
        for (x, y, front) in front_strip_beams(p.x_m, p.y_m, p.theta_rad, r) {
            let d = self
                .mission
                .grid
                .raycast(x, y, p.theta_rad, max)
                .min(self.crowd.raycast(x, y, p.theta_rad, max))
                .min(self.doors.raycast(x, y, p.theta_rad, max));
            best = best.min(d - front);
        }
        best.clamp(0.0, self.cfg.front_max_range_m)
    }

    /// People detector's warning field: distance ahead (from the robot's
    /// front) of the nearest person within `PERSON_FIELD_LATERAL_M` of the
    /// robot's outline sideways, m. Unlike the protective strip of
    /// `front_range_m` it sees people about to step into the robot's way.
    pub fn person_range_m(&self) -> f64 {
        let p = self.drive.pose();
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

    /// The depth camera's frame this tick, if it has a camera and a frame is
    /// due (every `period_s`, counted in ticks from tick 0).
    pub fn depth_scan(&mut self) -> Option<DepthScan> {
        let cam = &self.cfg.camera;
        let every = (cam.period_s / self.cfg.tick_s).round().max(1.0) as u64;
        if !cam.enabled || self.tick % every != 0 {
            return None;
        }
        let p = self.drive.pose();
        let mount = self.mission.layout.robot_radius_m;
        let (x, y) = (
            p.x_m + mount * p.theta_rad.cos(),
            p.y_m + mount * p.theta_rad.sin(),
        );
        let max = cam.max_range_m;
        let ranges_m = (0..cam.beams())
            .map(|i| {
                let th = p.theta_rad + cam.angle_rad(i);
                let d = self
                    .mission
                    .grid
                    .raycast(x, y, th, max)
                    .min(self.crowd.raycast(x, y, th, max))
                    .min(self.doors.raycast(x, y, th, max));
                cam.measure(d.min(max), &mut self.rng_camera)
            })
            .collect();
        Some(DepthScan {
            robot: self.cfg.robot.clone(),
            tick: self.tick,
            t_s: self.t_s(),
            mount_ahead_m: mount,
            angle_min_rad: cam.angle_rad(0),
            angle_step_rad: cam.resolution_deg.to_radians(),
            range_max_m: max,
            ranges_m,
        })
    }

    /// What the robot's body reports this tick (sensors with their noise).
    pub fn hw_state(&mut self) -> HwState {
        let enc = self
            .encoders
            .read(&self.drive, self.cfg.tick_s, &mut self.rng_body);
        let yaw_rate = self
            .gyro
            .read(&self.drive, self.cfg.tick_s, &mut self.rng_body);
        let pose = self.drive.pose();
        let noise = |rng: &mut ChaCha8Rng, sd: f64| {
            Normal::new(0.0, sd).map(|n| n.sample(rng)).unwrap_or(0.0)
        };
        let loc = Pose2 {
            x_m: pose.x_m + noise(&mut self.rng_body, self.cfg.loc_noise_m),
            y_m: pose.y_m + noise(&mut self.rng_body, self.cfg.loc_noise_m),
            theta_rad: dynamics::wrap_pi(
                pose.theta_rad + noise(&mut self.rng_body, self.cfg.loc_noise_rad),
            ),
        };
        HwState {
            robot: self.cfg.robot.clone(),
            tick: self.tick,
            t_s: self.t_s(),
            pose: loc,
            wheel_radps: enc.wheel_radps,
            wheel_angle_rad: enc.wheel_angle_rad,
            yaw_rate_radps: yaw_rate,
            front_range_m: self.front_range_m(),
            person_range_m: self.person_range_m(),
            battery_v: self.drive.battery_v(),
        }
    }

    /// The world as it really is this tick.
    pub fn truth(&self) -> Truth {
        Truth {
            tick: self.tick,
            t_s: self.t_s(),
            robots: vec![RobotTruth {
                robot: self.cfg.robot.clone(),
                pose: self.pose(),
                v_mps: self.drive.v_mps(),
                omega_radps: self.drive.omega_radps(),
                collisions: self.collisions,
                min_clearance_m: if self.min_clearance_m.is_finite() {
                    self.min_clearance_m
                } else {
                    1.0e6
                },
                near_person_s: self.near_person_s,
            }],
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

    /// Applies `input` for one tick and advances everything.
    pub fn step(&mut self, input: DriveInput) {
        let dt = self.cfg.tick_s;
        self.drive.step(dt, input);
        let p = self.drive.pose();
        let xy = [p.x_m, p.y_m];
        self.crowd.step(dt, xy, &mut self.rng_crowd);
        self.doors.step(dt, xy, &mut self.rng_doors);
        self.tick += 1;

        let r = self.mission.layout.robot_radius_m;
        let clearance = self.crowd.nearest_distance(xy) - r;
        if clearance < self.min_clearance_m {
            self.min_clearance_m = clearance.max(0.0);
        }
        if clearance < ward_proto::NEAR_PERSON_M {
            self.near_person_s += dt;
        }
        let contact = clearance <= 0.0
            || self.mission.grid.circle_collides(p.x_m, p.y_m, r)
            || self.doors.blocks(xy, r);
        // A contact counts once, when it begins, not once per tick it lasts.
        if contact && !self.in_contact {
            self.collisions += 1;
        }
        self.in_contact = contact;
    }
}
