//! Exploring around the actor while training (paper eq. 8–9), in two phases:
//! for [`START_EXPLORE_S`] after each departure from a standstill the steps
//! draw from the start schedule ([`ward_rl::DdpgConfig::start_noise`]),
//! otherwise from the main one ([`ward_rl::DdpgConfig::noise`]). Each phase
//! has its own σ, decayed only by its own steps, and its own noise stream.
//!
//! Why a start phase: a departure from the plan's 40 cm/s is accelerated at
//! the robot's limit by any gain above ≈ 0.83, so with the paper's σ₀ around
//! gain 1 the start's reward is flat in the action and the critic never sees
//! the slope towards the operator's soft start.

use ward_rl::{Exploration, NoiseSchedule};

/// The start phase: RL steps this soon after the robot leaves a standstill,
/// s. It spans an operator's soft start to the corridor's speed (40 cm/s at
/// 0.15 m/s² takes 2.7 s).
pub const START_EXPLORE_S: f64 = 3.0;
/// Mixed into the robot's seed for the start phase's own noise stream.
const START_NOISE_SEED: u64 = 0x57A2_7000;

/// The schedules (the learner's) and the seed of this robot's noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Explore {
    pub noise: NoiseSchedule,
    /// The start phase's schedule; `None`: `noise` there too.
    pub start_noise: Option<NoiseSchedule>,
    pub seed: u64,
}

/// Both phases' noise and when the robot last departed.
#[derive(Debug, Clone)]
pub struct Explorer {
    main: Exploration,
    start: Option<Exploration>,
    /// When the robot last left a standstill (this leg's departure), s.
    departed_at_s: Option<f64>,
}

impl Explorer {
    pub fn new(x: &Explore) -> Self {
        Explorer {
            main: Exploration::new(x.noise, x.seed),
            start: x
                .start_noise
                .map(|n| Exploration::new(n, x.seed ^ START_NOISE_SEED)),
            departed_at_s: None,
        }
    }

    /// Every control tick: the robot dwells (at a goal) or drives.
    pub fn on_tick(&mut self, dwelling: bool, t_s: f64) {
        if dwelling {
            self.departed_at_s = None;
        } else if self.departed_at_s.is_none() {
            self.departed_at_s = Some(t_s);
        }
    }

    /// A leg ended: the next driving tick is a departure.
    pub fn on_leg_end(&mut self) {
        self.departed_at_s = None;
    }

    /// In the start phase at `t_s`.
    pub fn starting(&self, t_s: f64) -> bool {
        self.departed_at_s
            .is_some_and(|t0| t_s - t0 < START_EXPLORE_S)
    }

    /// One RL step's action at `t_s`, perturbed by the phase's noise.
    pub fn perturb(&mut self, t_s: f64, action: &mut [f32]) {
        let starting = self.starting(t_s);
        match self.start.as_mut() {
            Some(start) if starting => start.perturb(action),
            _ => self.main.perturb(action),
        }
    }

    /// Current σ of the main and the start phase.
    pub fn sigmas(&self) -> (f64, Option<f64>) {
        (
            self.main.sigma(),
            self.start.as_ref().map(Exploration::sigma),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn explore(start: bool) -> Explore {
        let n = |sigma0| NoiseSchedule {
            sigma0,
            decay: 0.5,
            sigma_min: 0.0,
        };
        Explore {
            noise: n(0.06),
            start_noise: start.then(|| n(0.4)),
            seed: 3,
        }
    }

    #[test]
    fn the_first_seconds_after_each_departure_draw_from_the_start_schedule() {
        let mut x = Explorer::new(&explore(true));
        let mut a = [0.0f32];
        // Dwelling at A, then departing at t = 20 s.
        x.on_tick(true, 19.9);
        assert!(!x.starting(19.9));
        x.on_tick(false, 20.0);
        x.on_tick(false, 20.5);
        assert!(x.starting(20.5) && x.starting(22.9) && !x.starting(23.0));
        x.perturb(20.5, &mut a);
        x.perturb(22.5, &mut a);
        assert_eq!(
            x.sigmas(),
            (0.06, Some(0.1)),
            "two start steps, none of the main"
        );
        x.on_tick(false, 23.5);
        x.perturb(23.5, &mut a);
        assert_eq!(x.sigmas(), (0.03, Some(0.1)));
        // The leg ends at B; the next leg's departure starts a new start phase.
        x.on_leg_end();
        x.on_tick(false, 60.0);
        assert!(x.starting(61.0));
        x.perturb(61.0, &mut a);
        assert_eq!(x.sigmas(), (0.03, Some(0.05)));
        // A dwell in between also ends the phase's clock.
        x.on_tick(true, 62.0);
        assert!(!x.starting(62.0));
    }

    #[test]
    fn without_a_start_schedule_every_step_draws_from_the_main_one() {
        let mut x = Explorer::new(&explore(false));
        let mut a = [0.0f32];
        x.on_tick(false, 0.0);
        x.perturb(0.5, &mut a);
        assert_eq!(x.sigmas(), (0.03, None));
        assert!(a[0] != 0.0 && (-1.0..=1.0).contains(&a[0]));
    }
}
