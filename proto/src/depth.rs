//! The robot's forward depth camera as a planar fan of ranges (the row of a
//! depth image at the camera's height, as a RealSense D430 pair gives it),
//! published by the robot body on `robot/<robot>/hw/depth`.

use serde::{Deserialize, Serialize};

use crate::envelope::Message;
use crate::error::{check, Invalid};
use crate::keys::{Id, KeyKind};
use crate::msg::MAX_TIME_S;

/// Most beams in one frame (a 0.25° fan over 120°).
pub const MAX_DEPTH_BEAMS: usize = 480;
/// Longest range a frame may claim, m.
pub const MAX_DEPTH_RANGE_M: f64 = 50.0;
/// A range of exactly 0: no return on that beam (a dropout: glare, a dark or
/// glossy surface), as in a depth image.
pub const NO_RETURN_M: f32 = 0.0;

/// One depth frame. Beam `i` looks at `angle_min_rad + i · angle_step_rad` from
/// the robot's heading (counter-clockwise positive), from a point
/// `mount_ahead_m` ahead of the robot's centre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthScan {
    pub robot: Id,
    /// The body tick this frame was captured at.
    pub tick: u64,
    /// Capture time, Ward clock s.
    pub t_s: f64,
    pub mount_ahead_m: f64,
    pub angle_min_rad: f64,
    pub angle_step_rad: f64,
    /// Nothing nearer than this on a beam: the range reads `range_max_m`.
    pub range_max_m: f64,
    /// Per beam, m: in `(0, range_max_m]`, or [`NO_RETURN_M`].
    pub ranges_m: Vec<f32>,
}

impl DepthScan {
    /// Beam `i`'s direction relative to the robot's heading, rad.
    pub fn angle_rad(&self, i: usize) -> f64 {
        self.angle_min_rad + i as f64 * self.angle_step_rad
    }
}

impl Message for DepthScan {
    const KIND: &'static str = "depth_scan";
    fn validate(&self) -> Result<(), Invalid> {
        check::range("t_s", self.t_s, 0.0, MAX_TIME_S)?;
        check::range("mount_ahead_m", self.mount_ahead_m, -2.0, 2.0)?;
        check::range("angle_min_rad", self.angle_min_rad, -3.2, 3.2)?;
        check::range("angle_step_rad", self.angle_step_rad, 1.0e-4, 0.5)?;
        check::range("range_max_m", self.range_max_m, 0.1, MAX_DEPTH_RANGE_M)?;
        let n = self.ranges_m.len();
        check::len("ranges_m", n, MAX_DEPTH_BEAMS)?;
        if n == 0 {
            return Err(Invalid::OutOfRange {
                field: "ranges_m.len",
                value: 0.0,
                min: 1.0,
                max: MAX_DEPTH_BEAMS as f64,
            });
        }
        check::range("angle_max_rad", self.angle_rad(n - 1), -3.2, 3.2)?;
        for &r in &self.ranges_m {
            check::range("ranges_m", f64::from(r), 0.0, self.range_max_m)?;
        }
        Ok(())
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        match kind {
            KeyKind::HwDepth { robot } if *robot == self.robot => Ok(()),
            KeyKind::HwDepth { robot } => Err(format!(
                "body is for robot `{}` but the key is robot `{robot}`",
                self.robot
            )),
            other => Err(format!("{other:?} is not a key for this message")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{decode, encode, Keys, RejectReason};

    fn scan(ranges_m: Vec<f32>) -> DepthScan {
        DepthScan {
            robot: Id::new("r1").expect("id"),
            tick: 7,
            t_s: 0.7,
            mount_ahead_m: 0.25,
            angle_min_rad: -0.75,
            angle_step_rad: 0.015,
            range_max_m: 8.0,
            ranges_m,
        }
    }

    fn reason(s: &DepthScan, robot: &str) -> Option<RejectReason> {
        let keys = Keys::new(Id::new("gh1").expect("id"));
        let key = keys.hw_depth(&Id::new(robot).expect("id"));
        let bytes = encode("sim", 1, s.t_s, s);
        decode::<DepthScan>(&key, &bytes).err().map(|e| e.reason())
    }

    #[test]
    fn a_full_frame_fits_and_decodes() {
        let s = scan(vec![7.5; 101]);
        assert_eq!(reason(&s, "r1"), None);
        let max = scan(vec![7.5; MAX_DEPTH_BEAMS]);
        let len = encode("sim", 1, 0.7, &max).len();
        assert!(len <= DepthScan::MAX_BYTES, "{len} bytes");
        assert!(scan(vec![NO_RETURN_M, 8.0]).validate().is_ok());
    }

    #[test]
    fn bad_frames_are_refused_with_their_reason() {
        assert_eq!(
            reason(&scan(vec![1.0, f32::NAN]), "r1"),
            Some(RejectReason::NonFinite)
        );
        assert_eq!(
            reason(&scan(vec![1.0, 9.0]), "r1"),
            Some(RejectReason::OutOfRange),
            "beyond the frame's own max range"
        );
        assert_eq!(
            reason(&scan(vec![1.0, -0.1]), "r1"),
            Some(RejectReason::OutOfRange)
        );
        assert_eq!(reason(&scan(vec![]), "r1"), Some(RejectReason::OutOfRange));
        assert!(scan(vec![1.0; MAX_DEPTH_BEAMS + 1]).validate().is_err());
        let mut wide = scan(vec![1.0; 400]);
        wide.angle_step_rad = 0.02;
        assert!(wide.validate().is_err(), "a fan past ±180°");
        assert_eq!(
            reason(&scan(vec![1.0]), "r2"),
            Some(RejectReason::KeyMismatch)
        );
    }
}
