//! The scripted operator's `preview_s`: a driver who reads the target speed
//! curve `preview_s` ahead starts to slow for a slow section before the
//! robot reaches it, by about that much time. Driven on the paper scenario's
//! first leg with a robot that tracks the operator exactly.

mod common;

use std::sync::Arc;

use ward_sim::operator::{OperatorParams, ScriptedOperator};
use ward_sim::scenario::Scenario;

const DT_S: f64 = 0.1;

/// (time, arc length) at which the operator's intent first falls `drop_mps`
/// below the cruise it had reached, on leg 0.
fn first_slowdown(params: OperatorParams, drop_mps: f64) -> (f64, f64) {
    let world = Scenario::load("paper").expect("paper scenario");
    let mission = world.mission();
    let path = &mission.legs[0].path;
    let mut op = ScriptedOperator::new(params, Arc::clone(&mission), 3);
    let (mut s, mut v, mut peak) = (0.0f64, 0.0f64, 0.0f64);
    let mut slowed = None;
    for tick in 0..600u64 {
        let t = tick as f64 * DT_S;
        let truth = common::robot_on_path(tick, t, path, s, v);
        v = op.step(&truth).v_ref_mps;
        peak = peak.max(v);
        if slowed.is_none() && peak > 0.5 && v < peak - drop_mps {
            slowed = Some((t, s));
        }
        s += v * DT_S;
    }
    slowed.expect("the first leg slows down somewhere")
}

#[test]
fn an_operator_who_previews_the_curve_slows_earlier() {
    let world = Scenario::load("paper").expect("paper scenario");
    let mut base = world.operator.clone();
    base.preview_s = 0.0;
    base.jitter_mps = 0.0;
    let mut ahead = base.clone();
    ahead.preview_s = 2.0;
    let (t0, s0) = first_slowdown(base, 0.1);
    let (t2, s2) = first_slowdown(ahead, 0.1);
    println!(
        "slow-down starts at {t0:.1} s ({s0:.1} m) without preview, {t2:.1} s ({s2:.1} m) with 2 s"
    );
    assert!(
        t0 - t2 > 1.0 && s0 > s2,
        "with 2 s of preview the slow-down starts at {t2:.1} s ({s2:.1} m), without at {t0:.1} s ({s0:.1} m)"
    );
    assert!(
        t0 - t2 < 3.0,
        "earlier by more than the preview: {t0:.1} vs {t2:.1}"
    );
}
