//! Three robots in one ward, in-process and in lockstep as `ward eval` runs
//! them: each with its own operator, teleop gateway and agent, on the fleet's
//! keep-right lanes. They must share the corridor: the first to reach B
//! turns back and meets the others head-on, so every robot finishing its
//! legs means they passed each other, and no robot may touch another.
//! The robots keep the fleet's traffic rule themselves, from where the
//! fleet's network says the others are: the plan-tracking baseline (`spid`)
//! at the operator's 30 s delay, which follows no operator's hold, still
//! takes the narrow stretches and the goal room one robot at a time.

use ward::metrics::fleet_metrics;
use ward::trial::Trial;
use ward_proto::ControllerKind;
use ward_sim::DelayProfile;

#[test]
fn three_robots_share_the_corridor_and_pass_without_touching() {
    let mut t = Trial::new(11, ControllerKind::Spid, DelayProfile::constant(30.0));
    t.robots = Some(3);
    t.duration_s = Some(900.0);
    let run = t
        .run_inproc_observed(t.world.mission(), false)
        .expect("the fleet's trial runs");
    assert_eq!(run.fleet.len(), 3);
    let ids: Vec<&str> = run.fleet.iter().map(|(id, _)| id.as_str()).collect();
    assert_eq!(ids, ["r1", "r2", "r3"]);
    let m = fleet_metrics(11, &run.fleet);
    for r in &m.robots {
        eprintln!("{r:?}");
    }
    eprintln!(
        "fleet: n_error {:.1} mean {:.2} cm/s collisions {} robot collisions {} min robot gap {:.2} m",
        m.n_error, m.mean_abs_diff, m.collisions, m.robot_collisions, m.min_robot_clearance_m
    );
    assert_eq!(m.robots.len(), 3);
    assert_eq!(m.robot_collisions, 0, "no robot touched another");
    assert!(
        m.min_robot_clearance_m > 0.05,
        "{}",
        m.min_robot_clearance_m
    );
    assert!(m.min_robot_clearance_m < 10.0, "the robots met");
    // Where each robot is along the route (A -> B) every tick: a pass is a
    // change of order between two robots.
    let route = &t.world.mission().legs[0].path;
    let along: Vec<Vec<f64>> = run
        .fleet
        .iter()
        .map(|(_, tr)| {
            tr.iter()
                .map(|r| route.project([r.x_m, r.y_m], None))
                .collect()
        })
        .collect();
    let mut passes = 0;
    for i in 0..3 {
        for j in i + 1..3 {
            let n = along[i].len().min(along[j].len());
            let order = |k: usize| along[i][k] > along[j][k];
            passes += (1..n).filter(|&k| order(k) != order(k - 1)).count();
        }
    }
    assert!(passes >= 2, "robots passed each other {passes} times");
    for r in &m.robots {
        assert!(
            r.goals_reached >= 3,
            "{} reached {} goals: A->B, back and out again means it met the others",
            r.robot,
            r.goals_reached
        );
        assert!(r.n_error.is_finite() && r.mean_abs_diff > 0.0);
    }
    // The fleet's indices are the robots' mean; its counts their totals.
    let mean_n: f64 = m.robots.iter().map(|r| r.n_error).sum::<f64>() / 3.0;
    assert!((m.n_error - mean_n).abs() < 1e-9);
    let goals: u32 = m.robots.iter().map(|r| r.goals_reached).sum();
    assert_eq!(m.goals_reached, goals);
}
