//! The safety layer that sits after every controller (spec §3); nothing reaches the motors
//! without passing through [`SafetyLayer::apply`]. It is stateless: each tick it turns the
//! controller's proposal and what the robot knows now into a safe wheel command.
//!
//! Rules, strictest wins:
//! 1. operator E-stop: brake, duties 0;
//! 2. stale sensors (watchdog): speed cap `stale_slow_speed_mps` after `stale_slow_s`, 0 after
//!    `stale_stop_s`; a depth camera that has sent frames and then stops for `camera_stale_s`
//!    caps the speed at `camera_stale_speed_mps` (the front ranger still stops the robot; what
//!    it loses is people ahead and aside);
//! 3. range (front sensor and corridor beacon ahead): cap 0 below `stop_range_m`, rising
//!    linearly to `slow_speed_mps` at `slow_range_m`, and never above the speed that can still
//!    stop before `stop_range_m` (reaction time + braking deceleration);
//! 4. people (speed and separation, from the depth camera's tracks): a person ahead of
//!    the robot's centre within `ssm_slow_m` caps the speed at `ssm_slow_speed_mps`;
//!    one in its way caps it at the speed that still stops `ssm_stop_m` short of them
//!    (0 within it); the body's people detector caps it at `person_slow_speed_mps`;
//! 5. zone speed limit;
//! 6. zone acceleration limit: drive above the steady-state duty is scaled back in
//!    proportion when the measured acceleration exceeds the limit.
//!
//! The speed cap is enforced by a governor on the common duty,
//! `duty ≤ duty_for_speed(v_cap) + governor_kp·(v_cap − v)`; the common duty never goes
//! below `reverse_duty_floor` (active deceleration only) and never below 0 once the robot is
//! stopped (no reversing). A cap of 0 brakes. No rule ever raises the (sanitised) duty or
//! the turn duty.

use crate::drive_model::DriveModel;
use serde::{Deserialize, Serialize};
use ward_proto::SafetyLimit;

/// Safety settings. Each default is documented with its reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SafetyConfig {
    /// Obstacle closer than this: stop, m (robot radius 0.25 m plus a person's arm's length).
    pub stop_range_m: f64,
    /// Obstacle closer than this: slow down, m (≈1 s of travel at the ward's ~1.2 m/s limit
    /// plus the stop range).
    pub slow_range_m: f64,
    /// Speed cap at `slow_range_m`, m/s (walking pace near people).
    pub slow_speed_mps: f64,
    /// Sensor data older than this: slow, s (5 control ticks at 10 Hz).
    pub stale_slow_s: f64,
    /// Sensor data older than this: stop, s (15 ticks; the robot has driven blind ≈0.3 m).
    pub stale_stop_s: f64,
    /// Speed cap while the data is stale but not yet too old, m/s.
    pub stale_slow_speed_mps: f64,
    /// Depth frames older than this: slow, s (5 frames at 10 Hz).
    pub camera_stale_s: f64,
    /// Speed cap without the camera, m/s (a brisk walking pace).
    pub camera_stale_speed_mps: f64,
    /// Factor on the zone acceleration limit before the accel rule acts (1 = exactly the limit).
    pub accel_margin: f64,
    /// Governor gain, duty per (m/s) of overspeed: with the plant's ≈0.75 (m/s)/duty this
    /// pulls 1.1× the overspeed back per model time constant, without oscillating at 10 Hz.
    pub governor_kp: f64,
    /// Largest duty the governor adds above `duty_for_speed(v_cap)` while below the cap:
    /// the plant settles within one 0.1 s tick, so an unbounded `governor_kp·(v_cap − v)`
    /// boost from standstill overshoots the cap (measured: +16 cm/s at a 0.3 m/s cap).
    pub governor_max_boost_duty: f64,
    /// Deceleration assumed for the stopping-distance cap, m/s²: the sim's mechanical brake
    /// alone gives 1.5 m/s² (dynamic braking adds more above 0.3 m/s); 1.2 leaves margin.
    pub brake_decel_mps2: f64,
    /// Latency between a range reading and the brake acting, s (one 0.1 s tick plus
    /// sensor and actuation latency).
    pub reaction_time_s: f64,
    /// Lowest common duty ever output, (active deceleration without reversing).
    pub reverse_duty_floor: f64,
    /// Below this speed the robot counts as stopped, m/s (no negative duty then).
    pub stopped_speed_mps: f64,
    /// Allow turning in place when only the range rule stops the robot and it is stopped
    /// (the robot turns round facing walls at A and B; rotation does not close the range).
    pub allow_turn_when_blocked: bool,
    /// A person in the warning field closer than this caps the speed, m.
    pub person_slow_m: f64,
    /// The cap: a slow walking pace, m/s.
    pub person_slow_speed_mps: f64,
    /// A tracked person ahead this close (outline to outline) stops the robot, m
    /// (ISO 13482-style protective separation: a hand's breadth more than a touch).
    pub ssm_stop_m: f64,
    /// Within this of a tracked person ahead of the robot's centre the speed is
    /// capped, m (arm's length plus a step).
    pub ssm_slow_m: f64,
    /// That cap, m/s (slow walking: a person brushed at this speed is not hurt).
    pub ssm_slow_speed_mps: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            stop_range_m: 0.6,
            slow_range_m: 1.2,
            slow_speed_mps: 0.3,
            stale_slow_s: 0.5,
            stale_stop_s: 1.5,
            stale_slow_speed_mps: 0.2,
            camera_stale_s: 0.5,
            camera_stale_speed_mps: 0.5,
            accel_margin: 1.0,
            governor_kp: 1.5,
            governor_max_boost_duty: 0.02,
            brake_decel_mps2: 1.2,
            reaction_time_s: 0.2,
            reverse_duty_floor: -0.3,
            stopped_speed_mps: 0.05,
            allow_turn_when_blocked: true,
            person_slow_m: 1.0,
            person_slow_speed_mps: 0.35,
            ssm_stop_m: 0.25,
            ssm_slow_m: 1.0,
            ssm_slow_speed_mps: 0.3,
        }
    }
}

impl SafetyConfig {
    /// The range rule's slow zone (the planner caps the target speed curve with the same).
    pub fn range_slow_zone(&self) -> ward_nav::RangeSlowZone {
        ward_nav::RangeSlowZone {
            stop_range_m: self.stop_range_m,
            slow_range_m: self.slow_range_m,
            slow_speed_mps: self.slow_speed_mps,
            brake_decel_mps2: self.brake_decel_mps2,
            reaction_time_s: self.reaction_time_s,
        }
    }
}

/// What the robot knows now, for the safety rules.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SafetyInput {
    /// Measured forward speed, m/s (non-finite: treated as stale data).
    pub v_meas_mps: f64,
    /// Measured forward acceleration, m/s².
    pub accel_meas_mps2: f64,
    /// Speed limit of the zone the robot is in, m/s (non-finite or negative: 0).
    pub zone_speed_limit_mps: f64,
    /// Acceleration limit of the zone, m/s².
    pub zone_accel_limit_mps2: f64,
    /// Onboard forward range, m (non-finite or negative: 0, i.e. stop).
    pub front_range_m: f64,
    /// How far ahead along the route a corridor beacon sees a body, if one does, m
    /// (`Surroundings::beacon_range_ahead`; non-finite values ignored: messages are
    /// validated on receipt, a missing beacon is not an obstacle).
    pub beacon_range_ahead_m: Option<f64>,
    /// People detector: distance to the nearest person ahead in its warning field, m; large when nobody is seen.
    pub person_range_m: f64,
    /// Tracked people: outline-to-outline distance to the nearest whose centre is
    /// ahead of the robot's, m (infinite with nobody tracked, or without a camera).
    #[serde(default = "far_m")]
    pub person_gap_m: f64,
    /// ...and how far the robot can drive straight on before one is within
    /// `ssm_stop_m` of it, m (infinite: nobody in its way).
    #[serde(default = "far_m")]
    pub person_path_m: f64,
    /// Age of the freshest body state / localisation, s.
    pub sensor_age_s: f64,
    /// Age of the newest depth frame, s; none before the first (a robot without a camera).
    #[serde(default)]
    pub camera_age_s: Option<f64>,
    /// Operator E-stop.
    pub estop: bool,
    pub battery_v: f64,
}

fn far_m() -> f64 {
    f64::INFINITY
}

/// A controller's proposal: common and differential duty (right = duty + diff,
/// left = duty − diff).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Proposal {
    pub duty: f64,
    pub diff_duty: f64,
}

/// The command that goes to the motors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SafeCommand {
    pub duty_l: f64,
    pub duty_r: f64,
    pub brake: bool,
    /// The rule that limited the output (`None` if the proposal passed unchanged).
    pub limit: SafetyLimit,
    /// Speed cap in force, m/s (`f64::INFINITY` when nothing caps the speed).
    pub v_cap_mps: f64,
}

impl SafeCommand {
    /// Common-mode duty of the command.
    pub fn duty(&self) -> f64 {
        (self.duty_l + self.duty_r) / 2.0
    }
    fn braking(limit: SafetyLimit) -> Self {
        Self {
            duty_l: 0.0,
            duty_r: 0.0,
            brake: true,
            limit,
            v_cap_mps: 0.0,
        }
    }
}

/// The speed caps in force this tick ([`SafetyLayer::speed_caps`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedCaps {
    /// The strictest cap, m/s (`f64::INFINITY` when nothing caps the speed).
    pub cap_mps: f64,
    /// The rule that sets it.
    pub limit: SafetyLimit,
    pub zone_cap_mps: f64,
    pub stale_cap_mps: f64,
}

/// The safety layer: configuration plus the drive model used by the governor.
#[derive(Debug, Clone, Default)]
pub struct SafetyLayer {
    pub config: SafetyConfig,
    pub model: DriveModel,
}

fn clean(x: f64, lo: f64, hi: f64) -> f64 {
    if x.is_finite() {
        x.clamp(lo, hi)
    } else {
        0.0
    }
}

impl SafetyLayer {
    pub fn new(config: SafetyConfig, model: DriveModel) -> Self {
        Self { config, model }
    }

    /// The proposal as the rules see it: non-finite → 0, duties within ±1, common duty not
    /// below the reverse floor, nor below 0 when stopped. Rules only ever lower this.
    pub fn sanitise(&self, input: &SafetyInput, p: Proposal) -> Proposal {
        let c = &self.config;
        let v = if input.v_meas_mps.is_finite() {
            input.v_meas_mps
        } else {
            0.0
        };
        let floor = if v < c.stopped_speed_mps {
            0.0
        } else {
            c.reverse_duty_floor.clamp(-1.0, 0.0)
        };
        Proposal {
            duty: clean(p.duty, -1.0, 1.0).max(floor),
            diff_duty: clean(p.diff_duty, -1.0, 1.0),
        }
    }

    /// Range speed cap for an obstacle at `range_m`, m/s (`INFINITY` when far).
    pub fn range_cap_mps(&self, range_m: f64) -> f64 {
        self.config.range_slow_zone().cap_mps(range_m)
    }

    /// Speed allowed by the tracked people: `ssm_slow_speed_mps` with one within
    /// `gap_m < ssm_slow_m` ahead, and never above the speed from which the robot
    /// stops within the `path_m` it can drive before one is `ssm_stop_m` away,
    /// `v·t_r + v²/(2a) = path` (+∞: nobody; NaN or negative: no room at all).
    pub fn separation_cap_mps(&self, gap_m: f64, path_m: f64) -> f64 {
        let c = &self.config;
        let slow = if gap_m.is_nan() || gap_m < c.ssm_slow_m {
            c.ssm_slow_speed_mps.max(0.0)
        } else {
            f64::INFINITY
        };
        if path_m == f64::INFINITY {
            return slow;
        }
        // The range rule's stopping-distance cap, with the stop distance already
        // taken off the path.
        let stop = ward_nav::RangeSlowZone {
            stop_range_m: 0.0,
            slow_range_m: 0.0,
            slow_speed_mps: f64::INFINITY,
            ..c.range_slow_zone()
        }
        .cap_mps(path_m);
        slow.min(stop)
    }

    /// Speed allowed with a person `gap_m` ahead in the warning field: people
    /// may step sideways into the robot's path, so near them it slows to a
    /// walking pace; stopping for someone actually in the way is the range rule's job.
    pub fn person_cap_mps(&self, gap_m: f64) -> f64 {
        let c = &self.config;
        let g = if gap_m.is_finite() {
            gap_m.max(0.0)
        } else {
            0.0
        };
        if g < c.person_slow_m {
            c.person_slow_speed_mps
        } else {
            f64::INFINITY
        }
    }

    /// The speed caps of rules 2–4 for this tick, strictest first.
    pub fn speed_caps(&self, input: &SafetyInput) -> SpeedCaps {
        let c = &self.config;
        let v_ok = input.v_meas_mps.is_finite();
        let zone_cap = if input.zone_speed_limit_mps.is_finite() {
            input.zone_speed_limit_mps.max(0.0)
        } else {
            0.0
        };
        let mut range_m = if input.front_range_m.is_finite() {
            input.front_range_m.max(0.0)
        } else {
            0.0
        };
        if let Some(b) = input.beacon_range_ahead_m.filter(|b| b.is_finite()) {
            range_m = range_m.min(b.max(0.0));
        }
        let range_cap = self.range_cap_mps(range_m);
        let person_cap = self
            .person_cap_mps(input.person_range_m)
            .min(self.separation_cap_mps(input.person_gap_m, input.person_path_m));
        let age = input.sensor_age_s;
        let camera_stale = input
            .camera_age_s
            .is_some_and(|a| !a.is_finite() || a > c.camera_stale_s);
        let stale_cap = if !v_ok || !age.is_finite() || age > c.stale_stop_s {
            0.0
        } else if age > c.stale_slow_s {
            c.stale_slow_speed_mps.max(0.0)
        } else if camera_stale {
            c.camera_stale_speed_mps.max(0.0)
        } else {
            f64::INFINITY
        };
        let range_limit = if range_cap <= 0.0 {
            SafetyLimit::RangeStop
        } else {
            SafetyLimit::RangeSlow
        };
        // Strictest wins; on a tie the more severe rule (later in the list) is reported.
        let mut cap = f64::INFINITY;
        let mut limit = SafetyLimit::None;
        for (rule_cap, rule) in [
            (zone_cap, SafetyLimit::ZoneSpeed),
            (range_cap, range_limit),
            (person_cap, SafetyLimit::PersonNear),
            (stale_cap, SafetyLimit::StaleSensors),
        ] {
            if rule_cap <= cap && rule_cap.is_finite() {
                cap = rule_cap;
                limit = rule;
            }
        }
        SpeedCaps {
            cap_mps: cap,
            limit,
            zone_cap_mps: zone_cap,
            stale_cap_mps: stale_cap,
        }
    }

    /// Apply every rule to the controller's proposal.
    pub fn apply(&self, input: &SafetyInput, proposal: Proposal) -> SafeCommand {
        let c = &self.config;
        if input.estop {
            return SafeCommand::braking(SafetyLimit::EStop);
        }
        let p = self.sanitise(input, proposal);
        let v = if input.v_meas_mps.is_finite() {
            input.v_meas_mps
        } else {
            0.0
        };
        let SpeedCaps {
            cap_mps: cap,
            limit: cap_limit,
            zone_cap_mps: zone_cap,
            stale_cap_mps: stale_cap,
        } = self.speed_caps(input);

        if cap <= 0.0 {
            let turn_ok = c.allow_turn_when_blocked
                && zone_cap > 0.0
                && stale_cap > 0.0
                && v.abs() < c.stopped_speed_mps
                && p.diff_duty != 0.0;
            if !turn_ok {
                return SafeCommand {
                    v_cap_mps: 0.0,
                    ..SafeCommand::braking(cap_limit)
                };
            }
            // Stopped and blocked ahead: turn in place only.
            let diff = p.diff_duty.clamp(-1.0, 1.0);
            return SafeCommand {
                duty_l: -diff,
                duty_r: diff,
                brake: false,
                limit: cap_limit,
                v_cap_mps: 0.0,
            };
        }

        let mut duty = p.duty;
        let mut limit = SafetyLimit::None;
        let vb = input.battery_v;
        if cap.is_finite() {
            let correction = (c.governor_kp * (cap - v)).min(c.governor_max_boost_duty.max(0.0));
            let governor = self.model.duty_for_speed(cap, vb) + correction;
            if duty > governor {
                duty = governor;
                limit = cap_limit;
            }
        }

        // Acceleration: scale back the drive above the steady-state duty for the current speed.
        let a_lim = if input.zone_accel_limit_mps2.is_finite() {
            input.zone_accel_limit_mps2.max(0.0)
        } else {
            0.0
        };
        let a_thr = a_lim
            * if c.accel_margin.is_finite() {
                c.accel_margin.max(0.0)
            } else {
                1.0
            };
        let accel = if input.accel_meas_mps2.is_finite() {
            input.accel_meas_mps2
        } else {
            0.0
        };
        if accel > a_thr {
            let hold = self.model.duty_for_speed(v, vb);
            if duty > hold {
                let ratio = if accel > 0.0 {
                    (a_thr / accel).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let backed_off = hold + (duty - hold) * ratio;
                if backed_off < duty {
                    // The binding (last, lowest) limit is the one reported.
                    duty = backed_off;
                    limit = SafetyLimit::Accel;
                }
            }
        }

        let floor = if v < c.stopped_speed_mps {
            0.0
        } else {
            c.reverse_duty_floor.clamp(-1.0, 0.0)
        };
        duty = duty.max(floor).min(p.duty);

        // Keep the turn; if a wheel would saturate, scale forward drive with it (never raise
        // the common duty), or trim the turn when decelerating.
        let mut diff = p.diff_duty;
        let m = duty.abs() + diff.abs();
        if m > 1.0 {
            if duty >= 0.0 {
                duty /= m;
                diff /= m;
            } else {
                diff = diff.signum() * (1.0 - duty.abs()).max(0.0);
            }
        }
        SafeCommand {
            duty_l: duty - diff,
            duty_r: duty + diff,
            brake: false,
            limit,
            v_cap_mps: cap,
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_planner_caps_the_target_speed_with_the_safety_layers_slow_zone() {
        assert_eq!(
            super::SafetyConfig::default().range_slow_zone(),
            ward_nav::ROBOT_RANGE_SLOW_ZONE,
            "the target speed curve must not ask for what the range rule refuses"
        );
    }
}
