//! The trial's composition: the fleet every service agrees on, and the
//! deployments its tasks are wired for.

use super::*;
use ward_runtime::Task as _;

fn trial(robot: &str, robots: usize) -> Trial {
    let mut t = Trial::new(1, ControllerKind::Spid, DelayProfile::constant(0.0));
    t.robot = Id::new(robot).expect("id");
    t.robots = Some(robots);
    t
}

fn ids(t: &Trial) -> Vec<String> {
    t.fleet_ids()
        .expect("ids")
        .iter()
        .map(|r| r.to_string())
        .collect()
}

/// Every service of a deployment, whichever robot it is for, sees the
/// fleet in one order; a service run alone runs its own robot's tasks.
#[test]
fn every_robot_s_services_agree_on_the_fleet_and_run_their_own_robot() {
    for robot in ["r1", "r2", "r3"] {
        assert_eq!(ids(&trial(robot, 3)), ["r1", "r2", "r3"], "{robot}");
    }
    assert_eq!(ids(&trial("alpha", 3)), ["alpha", "r2", "r3"]);
    assert_eq!(ids(&trial("r7", 1)), ["r7"]);
    let t = trial("r2", 3);
    let tasks = t.build(t.world.mission()).expect("build");
    assert_eq!(tasks.agent.id().instance.as_str(), "r2");
    assert_eq!(tasks.teleop.id().instance.as_str(), "r2");
    let others: Vec<&str> = tasks
        .others
        .iter()
        .map(|(_, a)| a.id().instance.as_str())
        .collect();
    assert_eq!(others, ["r1", "r3"]);
    assert_eq!(
        tasks.others[0].0.id().instance.as_str(),
        "main",
        "r1's teleop gateway is the fleet's first, `main`"
    );
    assert_eq!(t.rollout().expect("rollout").expect("staged").canary, "r1");
}

/// Without the emulator the gateways publish on the robots' own keys and,
/// in lockstep, each agent waits for its gateway's watermark instead of
/// the network's: a zero-delay emulated link and a direct one drive the
/// same trajectory, tick for tick.
#[test]
fn a_direct_network_drives_as_a_zero_delay_emulated_one() {
    let mut t = trial("r1", 1);
    t.duration_s = Some(30.0);
    let emulated = t.run_inproc(t.world.mission()).expect("emulated run");
    t.network = Network::Direct;
    assert!(t.build(t.world.mission()).expect("build").netem.is_none());
    let direct = t.run_inproc(t.world.mission()).expect("direct run");
    assert_eq!(direct.len(), 300, "30 s at 10 Hz");
    assert_eq!(emulated, direct);
    let moved = direct[299].x_m - direct[0].x_m;
    assert!(moved.abs() > 5.0, "the robot drove ({moved:.1} m)");
    t.operators = Operators::People;
    assert!(
        t.build(t.world.mission()).is_err(),
        "lockstep needs the script"
    );
}
