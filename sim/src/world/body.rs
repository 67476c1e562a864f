//! One simulated robot's body: its differential drive, wheel encoders, gyro
//! and localisation noise, and the contact bookkeeping of that one robot
//! (collisions, clearance to people and to other robots). The world owns one
//! per robot and does the sensing that needs everything else in the ward.

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use ward_proto::{Id, Pose2};

use crate::dynamics::{
    self, DiffDrive, DriveInput, DriveParams, EncoderParams, Encoders, Gyro, GyroParams,
};

pub(super) struct Body {
    pub id: Id,
    pub drive: DiffDrive,
    encoders: Encoders,
    gyro: Gyro,
    rng: ChaCha8Rng,
    pub rng_camera: ChaCha8Rng,
    pub input: DriveInput,
    pub collisions: u32,
    /// Of `collisions`, those with another robot.
    pub robot_collisions: u32,
    in_contact: bool,
    pub min_clearance_m: f64,
    pub min_robot_clearance_m: f64,
    pub near_person_s: f64,
}

/// What one body's sensors read this tick.
pub(super) struct Reading {
    pub wheel_radps: [f64; 2],
    pub wheel_angle_rad: [f64; 2],
    pub yaw_rate_radps: f64,
    pub loc: Pose2,
}

impl Body {
    pub fn new(
        id: Id,
        drive: DriveParams,
        start: Pose2,
        mut rng: ChaCha8Rng,
        rng_camera: ChaCha8Rng,
    ) -> Self {
        let gyro = Gyro::new(GyroParams::default(), &mut rng);
        Body {
            id,
            drive: DiffDrive::new(
                drive,
                dynamics::Pose2 {
                    x_m: start.x_m,
                    y_m: start.y_m,
                    theta_rad: start.theta_rad,
                },
            ),
            encoders: Encoders::new(EncoderParams::default()),
            gyro,
            rng,
            rng_camera,
            input: DriveInput::default(),
            collisions: 0,
            robot_collisions: 0,
            in_contact: false,
            min_clearance_m: f64::INFINITY,
            min_robot_clearance_m: f64::INFINITY,
            near_person_s: 0.0,
        }
    }

    pub fn pose(&self) -> Pose2 {
        let p = self.drive.pose();
        Pose2 {
            x_m: p.x_m,
            y_m: p.y_m,
            theta_rad: p.theta_rad,
        }
    }

    pub fn xy(&self) -> [f64; 2] {
        let p = self.drive.pose();
        [p.x_m, p.y_m]
    }

    /// Encoders, gyro and the localisation estimate, with their noise.
    pub fn read(&mut self, tick_s: f64, loc_noise_m: f64, loc_noise_rad: f64) -> Reading {
        let enc = self.encoders.read(&self.drive, tick_s, &mut self.rng);
        let yaw_rate_radps = self.gyro.read(&self.drive, tick_s, &mut self.rng);
        let pose = self.drive.pose();
        let noise = |rng: &mut ChaCha8Rng, sd: f64| {
            Normal::new(0.0, sd).map(|n| n.sample(rng)).unwrap_or(0.0)
        };
        let loc = Pose2 {
            x_m: pose.x_m + noise(&mut self.rng, loc_noise_m),
            y_m: pose.y_m + noise(&mut self.rng, loc_noise_m),
            theta_rad: dynamics::wrap_pi(pose.theta_rad + noise(&mut self.rng, loc_noise_rad)),
        };
        Reading {
            wheel_radps: enc.wheel_radps,
            wheel_angle_rad: enc.wheel_angle_rad,
            yaw_rate_radps,
            loc,
        }
    }

    /// Books this tick's contacts: `person_clearance_m` to the nearest
    /// person, `robot_clearance_m` to the nearest other robot (outline to
    /// outline), `blocked` by a wall or a door. A contact counts once, when
    /// it begins, not once per tick it lasts.
    pub fn book(
        &mut self,
        dt_s: f64,
        person_clearance_m: f64,
        robot_clearance_m: f64,
        blocked: bool,
    ) {
        if person_clearance_m < self.min_clearance_m {
            self.min_clearance_m = person_clearance_m.max(0.0);
        }
        if robot_clearance_m < self.min_robot_clearance_m {
            self.min_robot_clearance_m = robot_clearance_m.max(0.0);
        }
        if person_clearance_m < ward_proto::NEAR_PERSON_M {
            self.near_person_s += dt_s;
        }
        let robot_contact = robot_clearance_m <= 0.0;
        let contact = person_clearance_m <= 0.0 || robot_contact || blocked;
        if contact && !self.in_contact {
            self.collisions += 1;
            if robot_contact {
                self.robot_collisions += 1;
            }
        }
        self.in_contact = contact;
    }
}
