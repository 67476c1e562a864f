//! The robot's forward depth camera: a planar fan of beams from the front of
//! the robot that sees whatever a ray hits first (walls, obstacles, doors,
//! people), with a stereo camera's range noise (growing with the square of
//! the range) and dropouts. The world casts the rays; this module owns the
//! parameters and what the sensor makes of a true range.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use ward_proto::NO_RETURN_M;

/// `[camera]` of a scenario: the forward depth camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraParams {
    /// False: the robot has no camera (no frames are published).
    pub enabled: bool,
    /// Horizontal field of view, degrees (RealSense D430: 87).
    pub fov_deg: f64,
    /// Nothing is reported beyond this, m.
    pub max_range_m: f64,
    /// Angle between beams, degrees.
    pub resolution_deg: f64,
    /// Range noise std dev at 1 m, m; stereo depth error grows as range².
    pub noise_sd_at_1m_m: f64,
    /// Chance that a beam returns nothing in a frame.
    pub dropout_prob: f64,
    /// Frame period, s (10 Hz: one frame per control tick).
    pub period_s: f64,
}

impl Default for CameraParams {
    fn default() -> Self {
        CameraParams {
            enabled: true,
            fov_deg: 87.0,
            max_range_m: 8.0,
            resolution_deg: 1.0,
            noise_sd_at_1m_m: 0.005,
            dropout_prob: 0.02,
            period_s: 0.1,
        }
    }
}

impl CameraParams {
    /// Beams per frame (both edges of the field of view included).
    pub fn beams(&self) -> usize {
        (self.fov_deg / self.resolution_deg).round() as usize + 1
    }

    /// Direction of beam `i` from the robot's heading, rad.
    pub fn angle_rad(&self, i: usize) -> f64 {
        (-self.fov_deg / 2.0 + i as f64 * self.resolution_deg).to_radians()
    }

    /// What the sensor reports for a true range `true_m` (already capped at
    /// the max range): a dropout, the max range, or the range with its noise.
    pub fn measure(&self, true_m: f64, rng: &mut ChaCha8Rng) -> f32 {
        if rng.random::<f64>() < self.dropout_prob {
            return NO_RETURN_M;
        }
        if true_m >= self.max_range_m {
            return self.max_range_m as f32;
        }
        let sd = self.noise_sd_at_1m_m * true_m * true_m;
        let noise = Normal::new(0.0, sd).map(|n| n.sample(rng)).unwrap_or(0.0);
        // A real camera clips at its range limits; 1 cm keeps 0 for "no return".
        (true_m + noise).clamp(0.01, self.max_range_m) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream;

    #[test]
    fn the_default_fan_is_a_d430_at_one_degree() {
        let c = CameraParams::default();
        assert_eq!(c.beams(), 88);
        assert!((c.angle_rad(0) + 43.5_f64.to_radians()).abs() < 1e-12);
        assert!((c.angle_rad(87) - 43.5_f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn noise_grows_with_range_and_dropouts_read_zero() {
        let c = CameraParams::default();
        let mut rng = stream(1, "camera-test");
        let spread = |true_m: f64, rng: &mut ChaCha8Rng| {
            let v: Vec<f64> = (0..2000)
                .map(|_| f64::from(c.measure(true_m, rng)))
                .filter(|&r| r != 0.0)
                .collect();
            let m = v.iter().sum::<f64>() / v.len() as f64;
            (v.iter().map(|r| (r - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
        };
        let near = spread(1.0, &mut rng);
        let far = spread(5.0, &mut rng);
        assert!((near - 0.005).abs() < 0.001, "{near}");
        assert!((far - 0.125).abs() < 0.02, "{far}");
        let drops = (0..5000)
            .filter(|_| c.measure(2.0, &mut rng) == NO_RETURN_M)
            .count();
        assert!((50..=150).contains(&drops), "{drops} of 5000");
        assert_eq!(
            CameraParams {
                dropout_prob: 0.0,
                ..c.clone()
            }
            .measure(9.0, &mut rng),
            8.0
        );
    }
}
