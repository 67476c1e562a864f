//! Keep-right lanes for a fleet: each leg of the route moved to the right of
//! its direction of travel, so that two robots meeting in a corridor pass
//! each other without either having to plan around the other. Hospitals run
//! their corridor traffic (beds, trolleys, AGVs) on the same rule.
//!
//! Each point of a leg moves right, at most [`LANE_OFFSET_M`] in corridors and
//! doorways and [`OPEN_OFFSET_M`] elsewhere, as far as the planner's inflated
//! map allows (the robot's radius and the planning margin from every wall).
//! A lane never runs on a people lane (the layout's walking lines) that the
//! route keeps clear of: it stops short of one or crosses to beyond it (a
//! people lane across the route is crossed, as by the route itself). The offset is eroded then averaged
//! along the leg, so that it changes
//! gradually and still never exceeds the free space at any point. In a
//! corridor each direction so drives along its own
//! right-hand wall: in the ward's 2.4 m corridor the lanes are 1.5 m apart
//! centre to centre, 0.9 m between two robots passing, and the middle stays
//! to the people walking it. Where the corridor narrows (by the nurse
//! station) or a lane would run on a people lane, the lanes merge: two robots
//! cannot pass there, and the fleet's operators take such a stretch one robot
//! at a time (`ward_sim::operator`). Where the route already hugs the right-hand
//! wall the lane is the route. The lanes run to the route's ends, so the two
//! directions' ends (where a robot dwells and turns) are apart as well.

use crate::grid::OccupancyGrid;
use crate::path::Path;

/// Furthest a lane runs right of the route in a corridor or a doorway, m.
pub const LANE_OFFSET_M: f64 = 2.0;
/// Furthest a lane runs right of the route elsewhere (lobby, entrance), m.
pub const OPEN_OFFSET_M: f64 = 1.0;
/// How far a lane keeps from a people lane's line beyond the robot's radius,
/// m: a person's radius and a margin.
pub const PEOPLE_CLEARANCE_M: f64 = 0.35;
/// Spacing of the lane's points, m.
const STEP_M: f64 = 0.1;
/// How far to the right the free space is measured, m.
const SEARCH_M: f64 = 2.0;
/// Resolution of the free-width search across the corridor, m.
const PROBE_M: f64 = 0.02;
/// Half-length of the window over which the heading is read, m (a corner's
/// kink would otherwise flip the normal in one step).
const HEADING_WINDOW_M: f64 = 0.5;
/// Half-length of the moving average that smooths the lane's lateral
/// offset, m: lane changes (into a doorway, round a corner) are gradual.
const SMOOTH_M: f64 = 1.5;

/// The farthest free distance from `p` along unit `dir` on `free` (an
/// inflated map; the way there free too), up to `cap_m`, at which `allowed`
/// holds (0 when none does).
fn lane_offset(
    free: &OccupancyGrid,
    p: [f64; 2],
    dir: [f64; 2],
    cap_m: f64,
    allowed: &impl Fn([f64; 2], [f64; 2]) -> bool,
) -> f64 {
    let at = |d: f64| [p[0] + d * dir[0], p[1] + d * dir[1]];
    let mut reach = 0.0;
    while reach + PROBE_M <= SEARCH_M.min(cap_m) + 1e-9 {
        let q = at(reach + PROBE_M);
        if free.occupied_at(q[0], q[1]) {
            break;
        }
        reach += PROBE_M;
    }
    let mut d = reach;
    while d > 0.0 {
        if allowed(p, at(d)) {
            return d;
        }
        d -= PROBE_M;
    }
    0.0
}

/// `path` moved right by up to `max_offset_m(point)`, as far as `free` (the
/// planner's inflated map: a free cell is a safe centre) allows, to a point
/// where `allowed(route point, lane point)` holds.
pub fn keep_right(
    path: &Path,
    free: &OccupancyGrid,
    max_offset_m: impl Fn([f64; 2]) -> f64,
    allowed: impl Fn([f64; 2], [f64; 2]) -> bool,
) -> Path {
    let len = path.length_m();
    if path.is_empty() || len <= 0.0 {
        return path.clone();
    }
    let n = (len / STEP_M).ceil().max(1.0) as usize;
    let samples: Vec<([f64; 2], [f64; 2])> = (0..=n)
        .map(|k| {
            let s = (k as f64 * STEP_M).min(len);
            let p = path.point_at(s);
            let a = path.point_at(s - HEADING_WINDOW_M);
            let b = path.point_at(s + HEADING_WINDOW_M);
            let th = (b[1] - a[1]).atan2(b[0] - a[0]);
            (p, [th.sin(), -th.cos()])
        })
        .collect();
    let lateral: Vec<f64> = samples
        .iter()
        .map(|&(p, right)| {
            let cap = max_offset_m(p);
            if cap.is_finite() && cap > 0.0 {
                lane_offset(free, p, right, cap, &allowed)
            } else {
                0.0
            }
        })
        .collect();
    // Erode, then average, over the same window: every averaged value is a
    // mean of minima that each include this point's own, so the lane never
    // leaves the free space, and it starts moving over a window before an
    // obstacle instead of at it.
    let w = (SMOOTH_M / STEP_M).round() as usize;
    let window = |k: usize| k.saturating_sub(w)..=(k + w).min(n);
    let eroded: Vec<f64> = (0..=n)
        .map(|k| {
            lateral[window(k)]
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    let points: Vec<[f64; 2]> = samples
        .iter()
        .enumerate()
        .map(|(k, &(p, right))| {
            let win = window(k);
            let count = (win.end() - win.start() + 1) as f64;
            let d = eroded[win].iter().sum::<f64>() / count;
            [p[0] + d * right[0], p[1] + d * right[1]]
        })
        .collect();
    Path::new(points)
}
