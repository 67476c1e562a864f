//! Doors across the route: each leaf's opening fraction, its random
//! open/close schedule, the automatic opener triggered by the robot waiting
//! nearby, and door geometry for collision and range sensing (a door that is
//! not almost fully open is a solid rectangle).

use rand::Rng;
use ward_nav::{DoorSpec, Rect};

/// Door behaviour shared by every door.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DoorParams {
    /// Leaf speed, fraction of full travel per second (~2 s to open: hospital swing-door operators).
    pub speed_frac_per_s: f64,
    /// Scheduled open period is uniform in this range, s (staff propping doors open).
    pub open_s: [f64; 2],
    /// Scheduled closed period is uniform in this range, s.
    pub closed_s: [f64; 2],
    /// How long the robot must wait within `auto_open_range_m` of a closed door before it opens, s.
    pub auto_open_dwell_s: f64,
    /// Below this opening fraction the leaf blocks the passage.
    pub block_below_frac: f64,
    /// Like a real automatic door's presence sensor, never start closing while
    /// the robot is within range (it would shut on the robot in the doorway).
    pub hold_open_while_near: bool,
}

impl Default for DoorParams {
    fn default() -> Self {
        Self {
            speed_frac_per_s: 0.5,
            open_s: [40.0, 120.0],
            closed_s: [8.0, 30.0],
            auto_open_dwell_s: 2.0,
            block_below_frac: 0.9,
            hold_open_while_near: true,
        }
    }
}

/// One door's state.
#[derive(Debug, Clone, PartialEq)]
pub struct Door {
    pub spec: DoorSpec,
    /// 0 = closed, 1 = fully open.
    pub open_frac: f64,
    /// Where the leaf is heading.
    pub target_open: bool,
    /// Time left in the current scheduled phase, s.
    phase_left_s: f64,
    /// How long the robot has been continuously within range while the door was closed, s.
    robot_wait_s: f64,
}

fn uniform(rng: &mut impl Rng, range: [f64; 2]) -> f64 {
    let (lo, hi) = (range[0].min(range[1]), range[0].max(range[1]));
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

/// Distance from a point to an axis-aligned rectangle (0 inside), m.
/// A ray query's usable range: `None` (answer 0, i.e. "blocked") for a
/// non-finite origin or angle; a non-finite range counts as 0.
pub fn ray_limit(x_m: f64, y_m: f64, theta_rad: f64, max_range_m: f64) -> Option<f64> {
    if !(x_m.is_finite() && y_m.is_finite() && theta_rad.is_finite()) {
        return None;
    }
    Some(if max_range_m.is_finite() {
        max_range_m.max(0.0)
    } else {
        0.0
    })
}

pub fn rect_distance_m(rect: &Rect, p: [f64; 2]) -> f64 {
    let dx = (rect.min_m[0] - p[0]).max(0.0).max(p[0] - rect.max_m[0]);
    let dy = (rect.min_m[1] - p[1]).max(0.0).max(p[1] - rect.max_m[1]);
    dx.hypot(dy)
}

/// Distance along a ray to an axis-aligned rectangle (slab method), if it is
/// hit within `max_m`; 0 when the origin is inside.
pub fn ray_rect_m(rect: &Rect, x_m: f64, y_m: f64, theta_rad: f64, max_m: f64) -> Option<f64> {
    let (o, d) = ([x_m, y_m], [theta_rad.cos(), theta_rad.sin()]);
    let (mut t0, mut t1) = (0.0_f64, max_m);
    for k in 0..2 {
        if d[k].abs() < 1e-12 {
            // Parallel to this slab: inside it or never.
            if o[k] < rect.min_m[k] || o[k] > rect.max_m[k] {
                return None;
            }
        } else {
            let ta = (rect.min_m[k] - o[k]) / d[k];
            let tb = (rect.max_m[k] - o[k]) / d[k];
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
            if t0 > t1 {
                return None;
            }
        }
    }
    Some(t0)
}

/// All doors of the ward.
#[derive(Debug, Clone)]
pub struct Doors {
    params: DoorParams,
    doors: Vec<Door>,
}

impl Doors {
    /// Doors with default behaviour; initial states drawn from `rng`.
    pub fn new(specs: &[DoorSpec], rng: &mut impl Rng) -> Self {
        Self::with_params(specs, DoorParams::default(), rng)
    }

    pub fn with_params(specs: &[DoorSpec], params: DoorParams, rng: &mut impl Rng) -> Self {
        let mean = |r: [f64; 2]| (r[0] + r[1]) / 2.0;
        let p_open = mean(params.open_s)
            / (mean(params.open_s) + mean(params.closed_s)).max(f64::MIN_POSITIVE);
        let doors = specs
            .iter()
            .map(|spec| {
                // Start in the schedule's stationary mix, part-way through a phase,
                // so doors are not all synchronised at t = 0.
                let target_open = rng.random_bool(p_open.clamp(0.0, 1.0));
                let period = uniform(
                    rng,
                    if target_open {
                        params.open_s
                    } else {
                        params.closed_s
                    },
                );
                let phase_left_s = period * rng.random::<f64>();
                Door {
                    spec: spec.clone(),
                    open_frac: if target_open { 1.0 } else { 0.0 },
                    target_open,
                    phase_left_s,
                    robot_wait_s: 0.0,
                }
            })
            .collect();
        Self { params, doors }
    }

    pub fn params(&self) -> &DoorParams {
        &self.params
    }

    /// Advance by `dt_s` with the robots at `robots_xy_m`.
    pub fn step(&mut self, dt_s: f64, robots_xy_m: &[[f64; 2]], rng: &mut impl Rng) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let p = &self.params;
        for door in &mut self.doors {
            let near = robots_xy_m.iter().any(|r| {
                r[0].is_finite()
                    && r[1].is_finite()
                    && rect_distance_m(&door.spec.rect, *r) <= door.spec.auto_open_range_m
            });

            door.phase_left_s -= dt_s;
            if door.phase_left_s <= 0.0 {
                if door.target_open && near && p.hold_open_while_near {
                    // Presence sensor: re-check shortly instead of closing on the robot.
                    door.phase_left_s = 1.0;
                } else {
                    door.target_open = !door.target_open;
                    door.phase_left_s = uniform(
                        rng,
                        if door.target_open {
                            p.open_s
                        } else {
                            p.closed_s
                        },
                    );
                }
            }

            // Automatic opener: the robot waiting at a closed door for the dwell time.
            if !door.target_open && near {
                door.robot_wait_s += dt_s;
                if door.robot_wait_s >= p.auto_open_dwell_s {
                    door.target_open = true;
                    door.phase_left_s = uniform(rng, p.open_s);
                    door.robot_wait_s = 0.0;
                }
            } else {
                door.robot_wait_s = 0.0;
            }

            let target = if door.target_open { 1.0 } else { 0.0 };
            let max_move = p.speed_frac_per_s.max(0.0) * dt_s;
            door.open_frac += (target - door.open_frac).clamp(-max_move, max_move);
            door.open_frac = door.open_frac.clamp(0.0, 1.0);
        }
    }

    /// (door id, opening fraction) for every door.
    pub fn iter(&self) -> impl Iterator<Item = (&str, f64)> + '_ {
        self.doors.iter().map(|d| (d.spec.id.as_str(), d.open_frac))
    }

    pub fn doors(&self) -> &[Door] {
        &self.doors
    }

    pub fn get(&self, id: &str) -> Option<&Door> {
        self.doors.iter().find(|d| d.spec.id == id)
    }

    /// Force a door open or closed (scenario scripting); its schedule restarts.
    pub fn set_target(&mut self, id: &str, open: bool, rng: &mut impl Rng) -> bool {
        let p = &self.params;
        match self.doors.iter_mut().find(|d| d.spec.id == id) {
            Some(d) => {
                d.target_open = open;
                d.phase_left_s = uniform(rng, if open { p.open_s } else { p.closed_s });
                true
            }
            None => false,
        }
    }

    fn is_blocking(&self, d: &Door) -> bool {
        d.open_frac < self.params.block_below_frac
    }

    /// Whether a circle at `p` of `radius_m` overlaps any blocking door leaf.
    pub fn blocks(&self, p: [f64; 2], radius_m: f64) -> bool {
        self.doors
            .iter()
            .any(|d| self.is_blocking(d) && rect_distance_m(&d.spec.rect, p) < radius_m.max(0.0))
    }

    /// Distance along the ray to the nearest blocking door, capped at `max_range_m`.
    pub fn raycast(&self, x_m: f64, y_m: f64, theta_rad: f64, max_range_m: f64) -> f64 {
        let Some(max) = ray_limit(x_m, y_m, theta_rad, max_range_m) else {
            return 0.0;
        };
        self.doors
            .iter()
            .filter(|d| self.is_blocking(d))
            .filter_map(|d| ray_rect_m(&d.spec.rect, x_m, y_m, theta_rad, max))
            .fold(max, f64::min)
    }
}
