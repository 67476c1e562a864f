//! `ward-nav`: the navigation logic of the ward robot, free of I/O apart from loading map
//! files. Occupancy grids in the ROS map_server format, the ward's semantic layout, A*
//! route planning, arc-length paths, the planned speed profile along the route and the
//! keep-right lanes a fleet drives on, with its traffic rule.

pub mod astar;
pub mod grid;
pub mod lanes;
pub mod layout;
pub mod mission;
pub mod path;
pub mod profile;
pub mod traffic;

pub use astar::{plan, PlanError};
pub use grid::{MapError, OccupancyGrid};
pub use layout::{BeaconSpec, BedSpec, DoorSpec, Lane, Layout, LayoutError, Rect, Zone, ZoneKind};
pub use mission::{End, Leg, Mission, DEFAULT_DWELL_S};
pub use path::Path;
pub use profile::{RangeSlowZone, SpeedProfile, ROBOT_RANGE_SLOW_ZONE};

/// Radius of the robot's footprint circle.
pub const DEFAULT_ROBOT_RADIUS_M: f64 = 0.30;
