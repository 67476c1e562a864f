//! [`Perception`]: what the forward depth camera shows that the map does not.
//! Each frame's returns are checked against the map: a hit on or near a
//! mapped wall, or inside a door's frame, is background; the rest are
//! grouped into bodies (people, other robots, anything unmapped) and tracked
//! from frame to frame for their velocity. The agent asks for the nearest
//! body ahead (how far, how far aside, how fast the gap closes) and for the
//! free space straight ahead. Pure: the agent feeds it frames and poses.

use std::sync::Arc;

use serde::{Deserialize, Serialize};
use ward_nav::{Mission, OccupancyGrid, Rect};
use ward_proto::{DepthScan, Pose2, NO_RETURN_M};

/// Perception settings; each default says why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PerceptionConfig {
    /// A return this close to a mapped wall is the wall, m, plus three of the
    /// camera's range std devs (`noise_sd_at_1m_m · r²`).
    pub wall_margin_m: f64,
    pub noise_sd_at_1m_m: f64,
    /// Bodies are looked for only this far, m: past it stereo noise (≈ 0.2 m
    /// at 6 m) blurs a person into the wall behind them.
    pub body_range_m: f64,
    /// Neighbouring returns closer than this belong to one body, m.
    pub cluster_gap_m: f64,
    /// A body's centre lies this far behind its visible surface, m (a person's radius).
    pub body_radius_m: f64,
    /// A body in this frame is the tracked one if its centre is within this, m
    /// (a person walks ≈ 0.15 m per 0.1 s frame).
    pub track_gate_m: f64,
    /// A track not seen for this long is dropped, s...
    pub track_keep_s: f64,
    /// ...unless it has left the field of view: then it is carried on at its
    /// velocity for this long (a person passing beside the robot), s.
    pub out_of_view_keep_s: f64,
    /// Weight of each frame's velocity in the track's low-passed velocity.
    pub velocity_alpha: f64,
    /// Frames older than this are stale: the watchdog acts, s.
    pub stale_s: f64,
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        PerceptionConfig {
            wall_margin_m: 0.12,
            noise_sd_at_1m_m: 0.005,
            body_range_m: 6.0,
            cluster_gap_m: 0.35,
            body_radius_m: 0.25,
            track_gate_m: 0.6,
            track_keep_s: 0.5,
            out_of_view_keep_s: 2.0,
            velocity_alpha: 0.3,
            stale_s: 0.5,
        }
    }
}

/// A tracked body, map frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    pub id: u32,
    pub pos_m: [f64; 2],
    pub vel_mps: [f64; 2],
    pub seen_s: f64,
    /// Frames it has been seen in.
    pub frames: u32,
}

/// The nearest body ahead, in the robot's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyAhead {
    /// Distance ahead of the robot's centre, m.
    pub along_m: f64,
    /// Distance aside (left positive), m.
    pub lateral_m: f64,
    /// How fast the gap along the heading shrinks, m/s (robot speed minus the body's).
    pub closing_mps: f64,
}

#[derive(Debug)]
pub struct Perception {
    cfg: PerceptionConfig,
    grid: Arc<OccupancyGrid>,
    doors: Vec<Rect>,
    bodies: Vec<Body>,
    next_id: u32,
    last_frame_s: Option<f64>,
    free_ahead_m: Option<f64>,
    robot_radius_m: f64,
    frames: u64,
    /// Beams per frame, as the first frame taken had them.
    beams: Option<usize>,
}

impl Perception {
    /// For the mission's map, doors and robot.
    pub fn new(mission: &Mission, cfg: PerceptionConfig) -> Self {
        let doors = mission.layout.doors.iter().map(|d| d.rect).collect();
        Self::with_map(
            mission.grid.clone(),
            doors,
            mission.layout.robot_radius_m,
            cfg,
        )
    }

    pub fn with_map(
        grid: Arc<OccupancyGrid>,
        doors: Vec<Rect>,
        robot_radius_m: f64,
        cfg: PerceptionConfig,
    ) -> Self {
        Perception {
            grid,
            doors,
            robot_radius_m,
            cfg,
            bodies: Vec::new(),
            next_id: 0,
            last_frame_s: None,
            free_ahead_m: None,
            frames: 0,
            beams: None,
        }
    }

    pub fn config(&self) -> &PerceptionConfig {
        &self.cfg
    }

    /// Time of the newest frame taken in, s.
    pub fn last_frame_s(&self) -> Option<f64> {
        self.last_frame_s
    }

    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Beams per frame of this camera (the first frame's count), once one was taken.
    pub fn beams(&self) -> Option<usize> {
        self.beams
    }

    /// Age of the newest frame at `t_s`; none before the first.
    pub fn age_s(&self, t_s: f64) -> Option<f64> {
        self.last_frame_s.map(|f| (t_s - f).max(0.0))
    }

    /// The view is usable at `t_s`: a frame arrived within `stale_s`.
    pub fn fresh(&self, t_s: f64) -> bool {
        self.age_s(t_s).is_some_and(|a| a <= self.cfg.stale_s)
    }

    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    /// Nearest return straight ahead in the robot's own width, from its centre, m
    /// (walls included); none before the first frame.
    pub fn free_ahead_m(&self) -> Option<f64> {
        self.free_ahead_m
    }

    /// A return at `p` is background: a mapped wall within the margin, or a door.
    fn background(&self, p: [f64; 2], range_m: f64) -> bool {
        let c = &self.cfg;
        let margin = c.wall_margin_m + 3.0 * c.noise_sd_at_1m_m * range_m * range_m;
        self.grid.circle_collides(p[0], p[1], margin)
            || self.doors.iter().any(|d| {
                let grown = Rect::new(
                    [d.min_m[0] - margin, d.min_m[1] - margin],
                    [d.max_m[0] + margin, d.max_m[1] + margin],
                );
                grown.contains(p)
            })
    }

    /// Takes in one frame, seen from `pose` (the body's pose at the frame's tick).
    pub fn on_frame(&mut self, scan: &DepthScan, pose: Pose2) {
        let c = self.cfg.clone();
        let (hc, hs) = (pose.theta_rad.cos(), pose.theta_rad.sin());
        let origin = [
            pose.x_m + scan.mount_ahead_m * hc,
            pose.y_m + scan.mount_ahead_m * hs,
        ];
        let half_width = self.robot_radius_m;
        let mut free = scan.range_max_m + scan.mount_ahead_m;
        // Each body as the returns it is made of: (sum of hit points, count, last point).
        let mut clusters: Vec<([f64; 2], u32, [f64; 2], f64)> = Vec::new();
        let mut open = false;
        for (i, &r) in scan.ranges_m.iter().enumerate() {
            if r == NO_RETURN_M {
                continue;
            }
            let r = f64::from(r);
            let a = scan.angle_rad(i);
            let (along, aside) = (scan.mount_ahead_m + r * a.cos(), r * a.sin());
            let at_max = r >= scan.range_max_m - 1e-3;
            if !at_max && aside.abs() <= half_width {
                free = free.min(along);
            }
            let th = pose.theta_rad + a;
            let p = [origin[0] + r * th.cos(), origin[1] + r * th.sin()];
            if at_max || r > c.body_range_m || self.background(p, r) {
                open = false;
                continue;
            }
            match clusters.last_mut() {
                Some((sum, n, last, near)) if open && dist(*last, p) < c.cluster_gap_m => {
                    sum[0] += p[0];
                    sum[1] += p[1];
                    *n += 1;
                    *last = p;
                    *near = near.min(r);
                }
                _ => clusters.push((p, 1, p, r)),
            }
            open = true;
        }
        self.free_ahead_m = Some(free.max(0.0));
        // The visible surface is the near side: the centre is a radius further along the ray.
        let seen: Vec<[f64; 2]> = clusters
            .iter()
            .map(|(sum, n, _, _)| {
                let m = [sum[0] / f64::from(*n), sum[1] / f64::from(*n)];
                let d = dist(origin, m).max(1e-6);
                let k = (d + c.body_radius_m) / d;
                [
                    origin[0] + (m[0] - origin[0]) * k,
                    origin[1] + (m[1] - origin[1]) * k,
                ]
            })
            .collect();
        let view = View {
            origin,
            heading_rad: pose.theta_rad,
            angles_rad: [scan.angle_rad(0), scan.angle_rad(scan.ranges_m.len() - 1)],
        };
        self.track(&seen, scan.t_s, &view);
        self.last_frame_s = Some(scan.t_s);
        self.frames += 1;
        self.beams.get_or_insert(scan.ranges_m.len());
    }

    /// Nearest-neighbour association of this frame's bodies with the tracks.
    fn track(&mut self, seen: &[[f64; 2]], t_s: f64, view: &View) {
        let c = &self.cfg;
        let mut taken = vec![false; self.bodies.len()];
        let mut born = Vec::new();
        for &p in seen {
            let best = self
                .bodies
                .iter()
                .enumerate()
                .filter(|(j, _)| !taken[*j])
                .map(|(j, b)| (j, dist(b.pos_m, p)))
                .filter(|(_, d)| *d < c.track_gate_m)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match best {
                Some((j, _)) => {
                    taken[j] = true;
                    let b = &mut self.bodies[j];
                    let dt = t_s - b.seen_s;
                    if dt > 1e-6 {
                        let v = [(p[0] - b.pos_m[0]) / dt, (p[1] - b.pos_m[1]) / dt];
                        let a = if b.frames == 1 { 1.0 } else { c.velocity_alpha };
                        b.vel_mps = [
                            b.vel_mps[0] + a * (v[0] - b.vel_mps[0]),
                            b.vel_mps[1] + a * (v[1] - b.vel_mps[1]),
                        ];
                    }
                    b.pos_m = p;
                    b.seen_s = t_s;
                    b.frames += 1;
                }
                None => born.push(p),
            }
        }
        let (keep, away) = (c.track_keep_s, c.out_of_view_keep_s);
        self.bodies.retain(|b| {
            let unseen = t_s - b.seen_s;
            unseen <= keep || (unseen <= away && !view.sees(b, t_s))
        });
        for p in born {
            self.bodies.push(Body {
                id: self.next_id,
                pos_m: p,
                vel_mps: [0.0, 0.0],
                seen_s: t_s,
                frames: 1,
            });
            self.next_id = self.next_id.wrapping_add(1);
        }
    }

    /// Every tracked body with its map position carried to `t_s` at its
    /// velocity, m; none when the view is stale.
    fn carried(&self, t_s: f64) -> impl Iterator<Item = (&Body, [f64; 2])> {
        let fresh = self.fresh(t_s);
        self.bodies.iter().filter(move |_| fresh).map(move |b| {
            let dt = t_s - b.seen_s;
            let p = [
                b.pos_m[0] + b.vel_mps[0] * dt,
                b.pos_m[1] + b.vel_mps[1] * dt,
            ];
            (b, p)
        })
    }

    /// Every tracked body's map position carried to `t_s` at its velocity, m;
    /// none when the view is stale.
    pub fn positions_at(&self, t_s: f64) -> Vec<[f64; 2]> {
        self.carried(t_s).map(|(_, p)| p).collect()
    }

    /// Every tracked body as `(ahead, aside)` of `pose`, m, carried to `t_s`
    /// at its velocity, with its velocity along the heading, m/s; none when
    /// the view is stale.
    pub fn relative(&self, pose: Pose2, t_s: f64) -> Vec<(f64, f64, f64)> {
        let (hc, hs) = (pose.theta_rad.cos(), pose.theta_rad.sin());
        self.carried(t_s)
            .map(|(b, p)| {
                let d = [p[0] - pose.x_m, p[1] - pose.y_m];
                (
                    d[0] * hc + d[1] * hs,
                    -d[0] * hs + d[1] * hc,
                    b.vel_mps[0] * hc + b.vel_mps[1] * hs,
                )
            })
            .collect()
    }

    /// The nearest body ahead of `pose` within `lateral_m` aside, as of `t_s`;
    /// none when the view is stale.
    pub fn nearest_ahead(
        &self,
        pose: Pose2,
        v_mps: f64,
        t_s: f64,
        lateral_m: f64,
    ) -> Option<BodyAhead> {
        self.relative(pose, t_s)
            .into_iter()
            .filter(|&(along, lateral, _)| along > 0.0 && lateral.abs() < lateral_m)
            .map(|(along_m, lateral_m, v_along)| BodyAhead {
                along_m,
                lateral_m,
                closing_mps: v_mps - v_along,
            })
            .min_by(|a, b| a.along_m.total_cmp(&b.along_m))
    }
}

/// Where a frame looked from and across which angles.
struct View {
    origin: [f64; 2],
    heading_rad: f64,
    angles_rad: [f64; 2],
}

impl View {
    /// Whether the camera could see `b` (carried to `t_s`): inside the fan.
    fn sees(&self, b: &Body, t_s: f64) -> bool {
        let dt = t_s - b.seen_s;
        let p = [
            b.pos_m[0] + b.vel_mps[0] * dt,
            b.pos_m[1] + b.vel_mps[1] * dt,
        ];
        let a = crate::pursuit::wrap_pi(
            (p[1] - self.origin[1]).atan2(p[0] - self.origin[0]) - self.heading_rad,
        );
        a >= self.angles_rad[0] && a <= self.angles_rad[1]
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

#[cfg(test)]
mod tests {
    use super::*;
    use ward_proto::Id;

    /// A 20 m × 4 m corridor along x (walls at y = ±2), a door frame at x = 12.
    fn corridor() -> Perception {
        let mut g = OccupancyGrid::new_free(400, 100, 0.05, [-2.0, -2.5]);
        g.fill_rect([-2.0, -2.5], [18.0, -2.0], true);
        g.fill_rect([-2.0, 2.0], [18.0, 2.5], true);
        let door = Rect::new([12.0, -2.0], [12.1, 2.0]);
        Perception::with_map(Arc::new(g), vec![door], 0.25, PerceptionConfig::default())
    }

    /// A noiseless frame from `pose`: walls at y = ±2, a closed door at x = 12,
    /// and round people of radius 0.25 at `people`.
    fn frame(pose: Pose2, t_s: f64, people: &[[f64; 2]]) -> DepthScan {
        let mount = 0.25;
        let o = [
            pose.x_m + mount * pose.theta_rad.cos(),
            pose.y_m + mount * pose.theta_rad.sin(),
        ];
        let n = 88;
        let (a0, step) = (-43.5_f64.to_radians(), 1.0_f64.to_radians());
        let ranges_m = (0..n)
            .map(|i| {
                let th = pose.theta_rad + a0 + step * i as f64;
                let (dx, dy) = (th.cos(), th.sin());
                let mut best = 8.0_f64;
                if dy.abs() > 1e-9 {
                    let t = ((if dy > 0.0 { 2.0 } else { -2.0 }) - o[1]) / dy;
                    best = best.min(t);
                }
                if dx > 1e-9 {
                    best = best.min((12.0 - o[0]) / dx);
                }
                for p in people {
                    let oc = [p[0] - o[0], p[1] - o[1]];
                    let b = oc[0] * dx + oc[1] * dy;
                    let disc = b * b - (oc[0] * oc[0] + oc[1] * oc[1] - 0.0625);
                    if disc >= 0.0 && b - disc.sqrt() > 0.0 {
                        best = best.min(b - disc.sqrt());
                    }
                }
                best.min(8.0) as f32
            })
            .collect();
        DepthScan {
            robot: Id::new("r1").expect("id"),
            tick: (t_s * 10.0).round() as u64,
            t_s,
            mount_ahead_m: mount,
            angle_min_rad: a0,
            angle_step_rad: step,
            range_max_m: 8.0,
            ranges_m,
        }
    }

    fn pose(x_m: f64) -> Pose2 {
        Pose2 {
            x_m,
            y_m: 0.0,
            theta_rad: 0.0,
        }
    }

    #[test]
    fn walls_and_doors_are_background_and_a_person_is_a_body() {
        let mut p = corridor();
        p.on_frame(&frame(pose(6.0), 0.0, &[]), pose(6.0));
        assert!(p.bodies().is_empty(), "{:?}", p.bodies());
        assert!((p.free_ahead_m().expect("a frame") - 6.0).abs() < 0.05);
        p.on_frame(&frame(pose(6.0), 0.1, &[[9.0, 0.8]]), pose(6.0));
        assert_eq!(p.bodies().len(), 1, "{:?}", p.bodies());
        let b = p.bodies()[0];
        assert!(
            dist(b.pos_m, [9.0, 0.8]) < 0.12,
            "centre {:?} for a person at (9, 0.8)",
            b.pos_m
        );
        let ahead = p.nearest_ahead(pose(6.0), 1.0, 0.1, 1.3).expect("ahead");
        assert!((ahead.along_m - 3.0).abs() < 0.12, "{ahead:?}");
        assert!((ahead.lateral_m - 0.8).abs() < 0.12, "{ahead:?}");
        assert!(
            p.nearest_ahead(pose(6.0), 1.0, 0.1, 0.5).is_none(),
            "outside 0.5 m aside"
        );
    }

    #[test]
    fn a_walking_person_is_tracked_with_their_closing_speed() {
        let mut p = corridor();
        // The robot at 1 m/s, a person walking toward it at 1.2 m/s.
        for k in 0..20 {
            let t = 0.1 * f64::from(k);
            let robot = pose(1.0 + t);
            p.on_frame(&frame(robot, t, &[[7.0 - 1.2 * t, -0.5]]), robot);
        }
        assert_eq!(p.bodies().len(), 1, "one track, not one per frame");
        let robot = pose(2.9);
        let a = p.nearest_ahead(robot, 1.0, 1.9, 1.3).expect("ahead");
        assert!((a.closing_mps - 2.2).abs() < 0.15, "{a:?}");
        assert!((a.along_m - (7.0 - 1.2 * 1.9 - 2.9)).abs() < 0.15, "{a:?}");
        assert!(p.fresh(2.2) && !p.fresh(2.5), "stale after 0.5 s");
        assert!(
            p.nearest_ahead(robot, 1.0, 2.5, 1.3).is_none(),
            "stale view"
        );
    }

    #[test]
    fn two_people_side_by_side_are_two_bodies_and_dropouts_do_not_split_one() {
        let mut p = corridor();
        let mut f = frame(pose(0.0), 0.0, &[[3.0, 0.6], [3.0, -0.6]]);
        p.on_frame(&f, pose(0.0));
        assert_eq!(p.bodies().len(), 2, "{:?}", p.bodies());
        let mut q = corridor();
        f = frame(pose(0.0), 0.0, &[[3.0, 0.0]]);
        let mid = f.ranges_m.len() / 2;
        f.ranges_m[mid] = NO_RETURN_M;
        q.on_frame(&f, pose(0.0));
        assert_eq!(q.bodies().len(), 1, "{:?}", q.bodies());
    }
}
