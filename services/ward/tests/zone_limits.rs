//! The robot keeps each zone's acceleration limit in closed loop: the whole
//! stack (planner, controller, speed loop, safety layer, simulated drive) on
//! the paper's route, SPID tracking the plan, every doorway exit and the
//! lobby's tight corner included. A reference the safety layer holds back and
//! then releases must not lurch the robot forward, nor may a plan that asks
//! for more than the range rule allows round a corner (the robot is braked
//! hard, then leaps back to the plan).

use ward::trial::Trial;
use ward_proto::ControllerKind;
use ward_sim::scenario::Scenario as WorldScenario;
use ward_sim::DelayProfile;

/// Acceleration is measured over this window of true speed, s (five ticks:
/// long enough that one tick's actuation noise does not count).
const WINDOW_S: f64 = 0.5;
/// Largest accepted ratio of measured acceleration to the zone's limit: the
/// speed loop overshoots the ramp a little.
const MAX_RATIO: f64 = 1.3;

/// One leg A -> B and most of the way back: every kind of zone is crossed.
fn spid_on_the_paper_route() -> (
    std::sync::Arc<ward_nav::Mission>,
    Vec<ward_sim_service::TickRecord>,
) {
    let mut trial = Trial::new(1, ControllerKind::Spid, DelayProfile::constant(30.0));
    trial.world = WorldScenario::load("paper").expect("the paper scenario file loads");
    trial.duration_s = Some(400.0);
    let mission = trial.world.mission();
    let trace = trial.run_inproc(mission.clone()).expect("trial runs");
    (mission, trace)
}

#[test]
fn spid_keeps_every_zones_acceleration_limit() {
    let (mission, trace) = spid_on_the_paper_route();
    let limit_at = |x: f64, y: f64| {
        mission
            .layout
            .zone_at([x, y])
            .map_or(ward_robot_agent::agent::OFF_MAP_ACCEL_LIMIT_MPS2, |z| {
                z.accel_limit_mps2
            })
    };
    let w = (WINDOW_S / 0.1).round() as usize;
    let mut worst = (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
    for pair in trace.windows(w + 1) {
        let (a, b) = (&pair[0], &pair[w]);
        let accel = (b.v_mps - a.v_mps) / (b.t_s - a.t_s);
        let limit = limit_at(a.x_m, a.y_m).max(limit_at(b.x_m, b.y_m));
        let ratio = accel / limit;
        if ratio > worst.0 {
            worst = (ratio, a.t_s, a.x_m, a.y_m);
        }
    }
    let (ratio, t, x, y) = worst;
    eprintln!("worst acceleration: {ratio:.2} x the zone's limit at t={t:.1} s ({x:.1}, {y:.1})");
    assert!(
        ratio <= MAX_RATIO,
        "the robot accelerated at {ratio:.2} x its zone's limit at t={t:.1} s ({x:.1}, {y:.1})"
    );
}
