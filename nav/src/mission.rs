//! The ward mission both the robot and the scripted operator know: drive
//! A → B, dwell at B, drive B → A, dwell at A, and so on (SPEC §3). Each leg
//! is an A* route on the map inflated by the robot's footprint, with its
//! planned speed profile. Planning takes ~0.3 s, so the embedded ward's
//! mission is planned once per process and shared.

use std::sync::{Arc, OnceLock};

use crate::astar::{plan, PlanError};
use crate::grid::OccupancyGrid;
use crate::layout::{Layout, ZoneKind};
use crate::path::Path;
use crate::profile::{SpeedProfile, ROBOT_RANGE_SLOW_ZONE};

/// Extra clearance the planner keeps beyond the robot's radius, m: path
/// following cuts corners by a few centimetres and localisation is noisy.
pub const PLANNING_MARGIN_M: f64 = 0.15;

/// Planned dwell at each end of the route before the next leg, s.
pub const DEFAULT_DWELL_S: f64 = 20.0;

/// Which end a leg drives to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum End {
    A,
    B,
}

#[derive(Debug, Clone)]
pub struct Leg {
    pub to: End,
    pub path: Path,
    pub profile: SpeedProfile,
}

#[derive(Debug, Clone)]
pub struct Mission {
    /// `legs[0]` is A → B, `legs[1]` is B → A.
    pub legs: [Leg; 2],
    pub dwell_s: f64,
    pub layout: Arc<Layout>,
    pub grid: Arc<OccupancyGrid>,
    /// [`Mission::fleet_lanes`], made on first use.
    lanes: OnceLock<Arc<Mission>>,
}

impl Mission {
    pub fn plan(grid: Arc<OccupancyGrid>, layout: Arc<Layout>) -> Result<Self, PlanError> {
        let inflated = grid.inflate(layout.robot_radius_m + PLANNING_MARGIN_M);
        let ab = plan(&inflated, layout.start_a_m, layout.goal_b_m)?;
        let ba = ab.reversed();
        Ok(Self::with_paths(grid, layout, ab, ba))
    }

    fn with_paths(grid: Arc<OccupancyGrid>, layout: Arc<Layout>, ab: Path, ba: Path) -> Self {
        let leg = |to, path: Path| {
            let mut profile = SpeedProfile::plan(&path, &layout);
            profile.cap_by_clearance(&path, &grid, layout.robot_radius_m, &ROBOT_RANGE_SLOW_ZONE);
            Leg { to, profile, path }
        };
        Mission {
            legs: [leg(End::B, ab), leg(End::A, ba)],
            dwell_s: DEFAULT_DWELL_S,
            layout,
            grid,
            lanes: OnceLock::new(),
        }
    }

    /// The same mission for a fleet: each leg on its keep-right lane
    /// ([`crate::lanes`]), at most `corridor_m` right of the route in
    /// corridors and doorways and `open_m` elsewhere; profiles planned again
    /// on the lanes.
    pub fn with_lanes(&self, corridor_m: f64, open_m: f64) -> Mission {
        let inflated = self
            .grid
            .inflate(self.layout.robot_radius_m + PLANNING_MARGIN_M);
        let cap = |p: [f64; 2]| match self.layout.zone_at(p).map(|z| z.kind) {
            Some(ZoneKind::Corridor | ZoneKind::Doorway) => corridor_m,
            _ => open_m,
        };
        // Off the people's walking lines by a person's and a robot's radius and a margin.
        let people: Vec<Path> = self
            .layout
            .people_lanes
            .iter()
            .map(|l| Path::new(l.points_m.clone()))
            .collect();
        let keep_off = crate::lanes::PEOPLE_CLEARANCE_M + self.layout.robot_radius_m;
        let near = |l: &Path, p: [f64; 2]| {
            let q = l.point_at(l.project(p, None));
            (p[0] - q[0]).hypot(p[1] - q[1]) < keep_off
        };
        let allowed =
            |route: [f64; 2], p: [f64; 2]| people.iter().all(|l| near(l, route) || !near(l, p));
        let [ab, ba] =
            [0, 1].map(|i| crate::lanes::keep_right(&self.legs[i].path, &inflated, cap, &allowed));
        let mut m = Self::with_paths(self.grid.clone(), self.layout.clone(), ab, ba);
        m.dwell_s = self.dwell_s;
        m
    }

    /// [`Mission::with_lanes`] at [`crate::lanes::LANE_OFFSET_M`] and
    /// [`crate::lanes::OPEN_OFFSET_M`], made once per mission (a fleet's
    /// trials share it).
    pub fn fleet_lanes(&self) -> Arc<Mission> {
        self.lanes
            .get_or_init(|| {
                Arc::new(self.with_lanes(crate::lanes::LANE_OFFSET_M, crate::lanes::OPEN_OFFSET_M))
            })
            .clone()
    }

    /// The embedded ward's mission, planned once per process.
    pub fn embedded_ward() -> Arc<Mission> {
        static M: OnceLock<Arc<Mission>> = OnceLock::new();
        M.get_or_init(|| {
            let grid = Arc::new(OccupancyGrid::embedded_ward());
            let layout = Arc::new(Layout::embedded_ward());
            // The shipped map and layout are tested to plan; failing here is a build defect.
            Arc::new(Mission::plan(grid, layout).expect("the embedded ward map has a route A to B"))
        })
        .clone()
    }

    /// Index of the leg that follows `leg`.
    pub fn next_leg(leg: usize) -> usize {
        (leg + 1) % 2
    }
}
