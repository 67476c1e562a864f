//! Pedestrians in the ward: people walking back and forth along the layout's
//! lane polylines with their own speeds and occasional pauses, who stop for
//! the robot when it is in their way; plus the geometry queries (ray casts,
//! clearances) the simulator's sensors and collision checks need.

use rand::Rng;
use rand_distr::{Distribution, Exp};
use ward_nav::{Lane, OccupancyGrid};

/// Crowd behaviour shared by every pedestrian.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CrowdParams {
    /// Body radius used for collisions and sensing, m (shoulder half-width plus margin).
    pub person_radius_m: f64,
    /// Each person's speed is the lane speed times a factor uniform in 1 ± this.
    pub speed_spread: f64,
    /// Mean walking time between pauses, s (exponential: pauses come unannounced).
    pub mean_walk_between_pauses_s: f64,
    /// Pause length, uniform in this range, s (chatting, reading a sign).
    pub pause_s: [f64; 2],
    /// A person stops while the robot's centre is within this distance ahead of them, m.
    pub courtesy_range_m: f64,
    /// After waiting this long for the robot, a person turns back; a real
    /// pedestrian would not stand still forever, and it breaks robot/person deadlocks, s.
    pub turn_back_after_s: f64,
}

impl Default for CrowdParams {
    fn default() -> Self {
        Self {
            person_radius_m: 0.25,
            speed_spread: 0.2,
            mean_walk_between_pauses_s: 30.0,
            pause_s: [2.0, 8.0],
            courtesy_range_m: 1.2,
            turn_back_after_s: 6.0,
        }
    }
}

/// What a pedestrian looks like from outside.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Person {
    pub id: u32,
    pub pos_m: [f64; 2],
    pub vel_mps: [f64; 2],
    pub radius_m: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CrowdError {
    #[error("lane {lane} is invalid: {reason}")]
    InvalidLane { lane: String, reason: &'static str },
    #[error("lane {lane} crosses an occupied cell near ({x_m:.2}, {y_m:.2})")]
    LaneBlocked { lane: String, x_m: f64, y_m: f64 },
}

/// A lane as a polyline with cumulative arc lengths.
#[derive(Debug, Clone)]
struct Track {
    points_m: Vec<[f64; 2]>,
    /// `cum_m[i]` is the arc length at `points_m[i]`.
    cum_m: Vec<f64>,
}

impl Track {
    fn new(lane: &Lane) -> Result<Self, CrowdError> {
        let invalid = |reason| CrowdError::InvalidLane {
            lane: lane.id.clone(),
            reason,
        };
        if lane.points_m.len() < 2 {
            return Err(invalid("needs at least two points"));
        }
        if !lane
            .points_m
            .iter()
            .all(|p| p[0].is_finite() && p[1].is_finite())
        {
            return Err(invalid("non-finite point"));
        }
        if !(lane.speed_mps.is_finite() && lane.speed_mps >= 0.0) {
            return Err(invalid("speed must be finite and non-negative"));
        }
        let mut cum_m = vec![0.0];
        for w in lane.points_m.windows(2) {
            let last = cum_m[cum_m.len() - 1];
            cum_m.push(last + (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]));
        }
        Ok(Self {
            points_m: lane.points_m.clone(),
            cum_m,
        })
    }

    fn length_m(&self) -> f64 {
        self.cum_m[self.cum_m.len() - 1]
    }

    /// Position and unit tangent (direction of increasing s) at arc length `s_m`.
    fn at(&self, s_m: f64) -> ([f64; 2], [f64; 2]) {
        let s = s_m.clamp(0.0, self.length_m());
        // Segment containing s; skip zero-length segments for the tangent.
        let mut i = 0;
        while i + 2 < self.points_m.len() && self.cum_m[i + 1] < s {
            i += 1;
        }
        let (a, b) = (self.points_m[i], self.points_m[i + 1]);
        let seg = self.cum_m[i + 1] - self.cum_m[i];
        if seg <= 0.0 {
            return (a, [0.0, 0.0]);
        }
        let u = ((s - self.cum_m[i]) / seg).clamp(0.0, 1.0);
        let t = [(b[0] - a[0]) / seg, (b[1] - a[1]) / seg];
        ([a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])], t)
    }
}

/// A pedestrian's private state.
#[derive(Debug, Clone)]
struct Walker {
    lane: usize,
    s_m: f64,
    /// +1 walks toward the lane's last point, −1 toward its first.
    dir: f64,
    speed_mps: f64,
    pause_left_s: f64,
    walk_until_pause_s: f64,
    waited_for_robot_s: f64,
}

/// All pedestrians.
#[derive(Debug, Clone)]
pub struct Crowd {
    params: CrowdParams,
    tracks: Vec<Track>,
    walkers: Vec<Walker>,
    people: Vec<Person>,
}

fn uniform(rng: &mut impl Rng, range: [f64; 2]) -> f64 {
    let (lo, hi) = (range[0].min(range[1]), range[0].max(range[1]));
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

fn walk_interval_s(params: &CrowdParams, rng: &mut impl Rng) -> f64 {
    match Exp::new(1.0 / params.mean_walk_between_pauses_s) {
        Ok(e) if params.mean_walk_between_pauses_s > 0.0 => e.sample(rng),
        // No (valid) mean: never pause.
        _ => f64::INFINITY,
    }
}

impl Crowd {
    pub fn new(lanes: &[Lane], rng: &mut impl Rng) -> Result<Self, CrowdError> {
        Self::with_params(lanes, CrowdParams::default(), rng)
    }

    pub fn with_params(
        lanes: &[Lane],
        params: CrowdParams,
        rng: &mut impl Rng,
    ) -> Result<Self, CrowdError> {
        Self::with_keep_clear(lanes, params, &[], rng)
    }

    /// Like `with_params`, but nobody starts with their centre within any of
    /// `keep_clear`'s `(centre, radius_m)` (e.g. around the robots' start poses), as
    /// far as the lanes allow: a spawn on top of a robot is a collision no
    /// controller could avoid.
    pub fn with_keep_clear(
        lanes: &[Lane],
        params: CrowdParams,
        keep_clear: &[([f64; 2], f64)],
        rng: &mut impl Rng,
    ) -> Result<Self, CrowdError> {
        let tracks = lanes
            .iter()
            .map(Track::new)
            .collect::<Result<Vec<_>, _>>()?;
        let mut walkers = Vec::new();
        for (li, (lane, track)) in lanes.iter().zip(&tracks).enumerate() {
            let n = lane.people;
            let len = track.length_m();
            for k in 0..n {
                // Stratified start positions: one per equal slice of the lane,
                // jittered within it, so people are spread out, not bunched.
                let slice = len / f64::from(n);
                let mut s_m = slice * (f64::from(k) + rng.random::<f64>());
                if !keep_clear.is_empty() {
                    let blocked = |s: f64| {
                        let q = track.at(s).0;
                        keep_clear
                            .iter()
                            .any(|(c, radius_m)| (q[0] - c[0]).hypot(q[1] - c[1]) < *radius_m)
                    };
                    // Bounded redraws, first within the slice, then anywhere on the lane.
                    for attempt in 0..32 {
                        if !blocked(s_m) {
                            break;
                        }
                        s_m = if attempt < 16 {
                            slice * (f64::from(k) + rng.random::<f64>())
                        } else {
                            len * rng.random::<f64>()
                        };
                    }
                }
                let dir = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let spread = params.speed_spread.clamp(0.0, 1.0);
                let factor = uniform(rng, [1.0 - spread, 1.0 + spread]);
                walkers.push(Walker {
                    lane: li,
                    s_m,
                    dir,
                    speed_mps: lane.speed_mps * factor,
                    pause_left_s: 0.0,
                    walk_until_pause_s: walk_interval_s(&params, rng),
                    waited_for_robot_s: 0.0,
                });
            }
        }
        let mut crowd = Self {
            params,
            tracks,
            walkers,
            people: Vec::new(),
        };
        crowd.refresh_people(&vec![[0.0, 0.0]; crowd.walkers.len()]);
        Ok(crowd)
    }

    /// Check that every lane's centre line crosses only free cells of `grid`.
    pub fn validate_against(lanes: &[Lane], grid: &OccupancyGrid) -> Result<(), CrowdError> {
        for lane in lanes {
            for w in lane.points_m.windows(2) {
                if !grid.segment_free(w[0], w[1]) {
                    return Err(CrowdError::LaneBlocked {
                        lane: lane.id.clone(),
                        x_m: w[0][0],
                        y_m: w[0][1],
                    });
                }
            }
        }
        Ok(())
    }

    pub fn params(&self) -> &CrowdParams {
        &self.params
    }

    fn refresh_people(&mut self, vel: &[[f64; 2]]) {
        self.people = self
            .walkers
            .iter()
            .zip(vel)
            .enumerate()
            .map(|(i, (w, v))| Person {
                id: i as u32,
                pos_m: self.tracks[w.lane].at(w.s_m).0,
                vel_mps: *v,
                radius_m: self.params.person_radius_m,
            })
            .collect();
    }

    /// Advance by `dt_s` with the robots' centres at `robots_xy_m`.
    pub fn step(&mut self, dt_s: f64, robots_xy_m: &[[f64; 2]], rng: &mut impl Rng) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let p = self.params.clone();
        let mut vel = vec![[0.0, 0.0]; self.walkers.len()];
        for (w, v) in self.walkers.iter_mut().zip(vel.iter_mut()) {
            let track = &self.tracks[w.lane];
            let len = track.length_m();
            if w.pause_left_s > 0.0 {
                w.pause_left_s -= dt_s;
                continue;
            }
            let (pos, tangent) = track.at(w.s_m);
            let heading = [tangent[0] * w.dir, tangent[1] * w.dir];
            // Courtesy: stop while a robot is close and in front (positive
            // projection on the walking direction). Checked before moving so
            // a person never steps toward a robot inside the range.
            let robot_in_way = robots_xy_m.iter().any(|r| {
                let rel = [r[0] - pos[0], r[1] - pos[1]];
                let ahead = rel[0] * heading[0] + rel[1] * heading[1];
                r[0].is_finite()
                    && r[1].is_finite()
                    && ahead > 0.0
                    && rel[0].hypot(rel[1]) <= p.courtesy_range_m
            });
            if robot_in_way {
                w.waited_for_robot_s += dt_s;
                if w.waited_for_robot_s >= p.turn_back_after_s {
                    w.dir = -w.dir;
                    w.waited_for_robot_s = 0.0;
                }
                continue;
            }
            w.waited_for_robot_s = 0.0;

            let mut s = w.s_m + w.dir * w.speed_mps * dt_s;
            // Turn around at the lane ends (reflect the overshoot) so nobody leaves the lane.
            if s > len {
                s = (2.0 * len - s).max(0.0);
                w.dir = -1.0;
            } else if s < 0.0 {
                s = (-s).min(len);
                w.dir = 1.0;
            }
            let (new_pos, _) = track.at(s);
            *v = [(new_pos[0] - pos[0]) / dt_s, (new_pos[1] - pos[1]) / dt_s];
            w.s_m = s;

            w.walk_until_pause_s -= dt_s;
            if w.walk_until_pause_s <= 0.0 {
                w.pause_left_s = uniform(rng, p.pause_s);
                w.walk_until_pause_s = walk_interval_s(&p, rng);
            }
        }
        self.refresh_people(&vel);
    }

    pub fn people(&self) -> &[Person] {
        &self.people
    }

    /// Index of the lane person `id` walks on (lanes in the order given to `new`).
    pub fn lane_of(&self, id: u32) -> Option<usize> {
        self.walkers.get(id as usize).map(|w| w.lane)
    }

    /// Distance along the ray to the first person's body, capped at `max_range_m`
    /// (0 when the origin is inside a body).
    pub fn raycast(&self, x_m: f64, y_m: f64, theta_rad: f64, max_range_m: f64) -> f64 {
        let Some(max) = crate::doors::ray_limit(x_m, y_m, theta_rad, max_range_m) else {
            return 0.0;
        };
        let d = [theta_rad.cos(), theta_rad.sin()];
        let mut best = max;
        for person in &self.people {
            let oc = [person.pos_m[0] - x_m, person.pos_m[1] - y_m];
            let r2 = person.radius_m * person.radius_m;
            let c = oc[0] * oc[0] + oc[1] * oc[1] - r2;
            if c <= 0.0 {
                return 0.0;
            }
            // |o + t d − c|² = r²  →  t² − 2 b t + c = 0 with b = d·(c − o).
            let b = oc[0] * d[0] + oc[1] * d[1];
            let disc = b * b - c;
            if b <= 0.0 || disc < 0.0 {
                continue;
            }
            let t = b - disc.sqrt();
            if t < best {
                best = t;
            }
        }
        best
    }

    /// Distance from `p` to the nearest person's body surface, m (0 inside a
    /// body, infinity with nobody around).
    pub fn nearest_distance(&self, p: [f64; 2]) -> f64 {
        self.people
            .iter()
            .map(|q| ((q.pos_m[0] - p[0]).hypot(q.pos_m[1] - p[1]) - q.radius_m).max(0.0))
            .fold(f64::INFINITY, f64::min)
    }
}
