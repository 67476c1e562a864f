//! `ward eval`'s report for people: the §5 metrics per controller (a learned
//! controller per training seed and its min–max), then the paper's Tables 2,
//! 3 and 4 in its layout for whichever arms ran.

use crate::eval::{ControllerReport, EvalReport};

/// The human-readable table.
pub fn table(r: &EvalReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Ward eval: scenario {} ({}), route {:.1} m, delay {} ({:.0} s), {} trials x {:.0} s, {} threads, {:.1} s wall, real-time factor {:.0}",
        r.scenario.name, &r.scenario.sha256[..12.min(r.scenario.sha256.len())], r.route_length_m, r.delay_profile, r.delay_s, r.trials, r.trial_duration_s, r.threads, r.wall_s, r.real_time_factor
    );
    let _ = writeln!(
        s,
        "|v - v_ref| in cm/s, sampled every 0.5 s; n_error = runs of >= 2 samples over 10 cm/s"
    );
    let _ = writeln!(
        s,
        "{:<8} {:>8} {:>8} {:>8} | {:>8} {:>8} | {:>8} {:>8} | {:>5} {:>5} {:>7} {:>7} | {:>8} {:>8}",
        "ctrl",
        "n_error",
        "mean",
        "std",
        "n_e<30",
        "mean<30",
        "n_e>=30",
        "mean>=30",
        "coll",
        "goals",
        "clear_m",
        "near_s",
        "best_ne",
        "best_mn"
    );
    let row = |s: &mut String, name: &str, c: &ControllerReport| {
        let _ = writeln!(
            s,
            "{:<8} {:>8.3} {:>8.3} {:>8.3} | {:>8.3} {:>8.3} | {:>8.3} {:>8.3} | {:>5} {:>5} {:>7.2} {:>7.1} | {:>8.0} {:>8.3}",
            name,
            c.n_error,
            c.mean_abs_diff,
            c.std_diff,
            c.low_speed.n_error,
            c.low_speed.mean_abs_diff,
            c.high_speed.n_error,
            c.high_speed.mean_abs_diff,
            c.collisions,
            c.goals_reached,
            c.min_clearance_m,
            c.near_person_s,
            c.best.n_error,
            c.best.mean_abs_diff
        );
    };
    for (name, c) in &r.controllers {
        row(&mut s, name, c);
        for p in &c.per_train_seed {
            row(
                &mut s,
                &format!(" @{}", p.train_seed.unwrap_or_default()),
                p,
            );
        }
        if !c.per_train_seed.is_empty() {
            let _ = writeln!(
                s,
                "{:<8} {:>8} {:>8} {:>8}   (mean over {} training seeds above; min-max: n_error {}, mean {}, std {})",
                "", "", "", "",
                c.per_train_seed.len(),
                spread(c, |x| x.n_error),
                spread(c, |x| x.mean_abs_diff),
                spread(c, |x| x.std_diff)
            );
        }
    }
    s.push_str(&display_table(r));
    s.push_str(&fleet_table(r));
    for (name, c) in &r.controllers {
        if let Some(d) = c.drivers {
            s.push_str(&format!(
                "{name}: who drove: {}\n",
                crate::drivers::shares(&d)
            ));
        }
    }
    s.push_str(&paper_tables(r));
    s
}

/// A fleet: each robot's figures per controller (the table above then gives
/// the fleet's: the mean over robots of the indices, the totals of
/// collisions and goals).
fn fleet_table(r: &EvalReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    if r.controllers.values().all(|c| c.per_robot.is_empty()) {
        return s;
    }
    let _ = writeln!(
        s,
        "\nFleet: each robot (the rows above are the fleet's: indices the mean over robots, collisions and goals the totals)"
    );
    let _ = writeln!(
        s,
        "{:<8} {:<6} {:>8} {:>8} {:>8} | {:>5} {:>9} {:>5} {:>7} {:>12} {:>8}",
        "ctrl",
        "robot",
        "n_error",
        "mean",
        "std",
        "coll",
        "robot_col",
        "goals",
        "clear_m",
        "robot_clr_m",
        "dist_m"
    );
    for (name, c) in &r.controllers {
        for p in &c.per_robot {
            let _ = writeln!(
                s,
                "{:<8} {:<6} {:>8.3} {:>8.3} {:>8.3} | {:>5} {:>9} {:>5} {:>7.2} {:>12.2} {:>8.0}",
                name,
                p.robot,
                p.n_error,
                p.mean_abs_diff,
                p.std_diff,
                p.collisions,
                p.robot_collisions,
                p.goals_reached,
                p.min_clearance_m,
                p.min_robot_clearance_m,
                p.distance_m
            );
        }
    }
    s
}

/// The operator's predictive display against the truth, per controller,
/// beside the pose as last reported (a display without prediction).
fn display_table(r: &EvalReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    if r.controllers.values().all(|c| c.display.is_none()) {
        return s;
    }
    let _ = writeln!(
        s,
        "\nPredictive display: where the dashboard puts the robot now (from its late report) against the truth, once a second; \"reported\": the pose as last reported, against the same truth"
    );
    let _ = writeln!(
        s,
        "{:<8} {:>8} {:>8} {:>8} | {:>12} {:>12} {:>8} | {:>9} {:>7}",
        "ctrl",
        "p50_m",
        "p95_m",
        "max_m",
        "reported_p50",
        "reported_p95",
        "p50/rep",
        "ahead_s",
        "n"
    );
    for (name, c) in &r.controllers {
        if let Some(d) = c.display {
            let _ = writeln!(
                s,
                "{:<8} {:>8.2} {:>8.2} {:>8.2} | {:>12.2} {:>12.2} {:>8.3} | {:>9.1} {:>7}",
                name,
                d.p50_m,
                d.p95_m,
                d.max_m,
                d.reported_p50_m,
                d.reported_p95_m,
                d.p50_m / d.reported_p50_m.max(1e-9),
                d.mean_ahead_s,
                d.predictions
            );
        }
    }
    s
}

/// `min-max` of an index over a learned controller's training seeds (empty: one policy).
fn spread(c: &ControllerReport, f: impl Fn(&ControllerReport) -> f64) -> String {
    if c.per_train_seed.is_empty() {
        return String::new();
    }
    let v: Vec<f64> = c.per_train_seed.iter().map(f).collect();
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    format!("{lo:.3}-{hi:.3}")
}

/// Tables 2, 3 and 4 of the paper, in its layout, for whichever arms ran.
pub fn paper_tables(r: &EvalReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let c = &r.controllers;
    if let (Some(plain), Some(opt)) = (c.get("ddpg-plain"), c.get("ddpg")) {
        let _ = writeln!(
            s,
            "\nTable 2. Effect of optimization (weighted replay, Algorithm 1)."
        );
        let _ = writeln!(
            s,
            "{:<22} {:>20} {:>16}",
            "Parameters", "Non-Optimized Mean", "Optimized Mean"
        );
        let n = plain.per_trial.len();
        let _ = writeln!(s, "{:<22} {:>20} {:>16}", "N_exp", n, opt.per_trial.len());
        let rows: [(&str, fn(&ControllerReport) -> f64); 6] = [
            ("N_error, v<30", |c| c.low_speed.n_error),
            ("N_error, v>30", |c| c.high_speed.n_error),
            ("Mean_diff, v<30", |c| c.low_speed.mean_abs_diff),
            ("Mean_diff, v>30", |c| c.high_speed.mean_abs_diff),
            ("Std_diff, v<30", |c| c.low_speed.std_diff),
            ("Std_diff, v>30", |c| c.high_speed.std_diff),
        ];
        for (name, f) in rows {
            let _ = writeln!(s, "{:<22} {:>20.3} {:>16.3}", name, f(plain), f(opt));
        }
    }
    if let (Some(spid), Some(ddpg)) = (c.get("spid"), c.get("ddpg")) {
        let _ = writeln!(
            s,
            "\nTable 3. Comparison of mean value of DDPG with other algorithms."
        );
        let _ = writeln!(
            s,
            "{:<12} {:>10} {:>10} {:>10} {:>10}   {}",
            "Parameters",
            "SPID Mean",
            "DDPG Mean",
            "SPID Best",
            "DDPG Best",
            "DDPG min-max over training seeds"
        );
        let _ = writeln!(
            s,
            "{:<12} {:>10} {:>10} {:>10} {:>10}",
            "N_exp",
            spid.per_trial.len(),
            ddpg.per_trial.len(),
            "-",
            "-"
        );
        let _ = writeln!(
            s,
            "{:<12} {:>10.3} {:>10.3} {:>10.0} {:>10.0}   {}",
            "N_error",
            spid.n_error,
            ddpg.n_error,
            spid.best.n_error,
            ddpg.best.n_error,
            spread(ddpg, |x| x.n_error)
        );
        let _ = writeln!(
            s,
            "{:<12} {:>10.3} {:>10.3} {:>10.3} {:>10.3}   {}",
            "Mean_diff",
            spid.mean_abs_diff,
            ddpg.mean_abs_diff,
            spid.best.mean_abs_diff,
            ddpg.best.mean_abs_diff,
            spread(ddpg, |x| x.mean_abs_diff)
        );
        let _ = writeln!(
            s,
            "{:<12} {:>10.3} {:>10.3} {:>10.3} {:>10.3}   {}",
            "Std_diff",
            spid.std_diff,
            ddpg.std_diff,
            spid.best.std_diff,
            ddpg.best.std_diff,
            spread(ddpg, |x| x.std_diff)
        );
        let _ = writeln!(s, "\nTable 4. Comparison of DDPG error, mean, and standard deviation with other algorithms.");
        let _ = writeln!(
            s,
            "{:<8} {:>8} {:>8} {:>10} {:>10} {:>10} {:>10}",
            "seed", "SPID", "DDPG", "SPID", "DDPG", "SPID", "DDPG"
        );
        let _ = writeln!(
            s,
            "{:<8} {:>8} {:>8} {:>10} {:>10} {:>10} {:>10}",
            "", "N_error", "N_error", "Mean_diff", "Mean_diff", "Std_diff", "Std_diff"
        );
        for (a, b) in spid.per_trial.iter().zip(&ddpg.per_trial) {
            let _ = writeln!(
                s,
                "{:<8} {:>8.0} {:>8.0} {:>10.3} {:>10.3} {:>10.3} {:>10.3}",
                a.seed,
                a.n_error,
                b.n_error,
                a.mean_abs_diff,
                b.mean_abs_diff,
                a.std_diff,
                b.std_diff
            );
        }
        let _ = writeln!(
            s,
            "{:<8} {:>8.3} {:>8.3} {:>10.3} {:>10.3} {:>10.3} {:>10.3}",
            "Average",
            spid.n_error,
            ddpg.n_error,
            spid.mean_abs_diff,
            ddpg.mean_abs_diff,
            spid.std_diff,
            ddpg.std_diff
        );
        let ratio = if ddpg.n_error > 0.0 {
            spid.n_error / ddpg.n_error
        } else {
            f64::INFINITY
        };
        let _ = writeln!(
            s,
            "n_error(spid) / n_error(ddpg) = {ratio:.2}; mean ratio ddpg/spid = {:.3}; std ratio ddpg/spid = {:.3}",
            ddpg.mean_abs_diff / spid.mean_abs_diff.max(1e-12),
            ddpg.std_diff / spid.std_diff.max(1e-12)
        );
    }
    if let Some(e) = r.training_episodes {
        let _ = writeln!(
            s,
            "training: {e} episodes per training seed ({}), converged after {} (per seed: {})",
            r.train_seeds
                .iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(", "),
            r.episodes_to_converge.map_or_else(
                || "- (a seed never settled)".to_string(),
                |x| format!("{:.1} mean, {:.0}-{:.0}", x.mean, x.min, x.max)
            ),
            r.training
                .iter()
                .map(|t| t.episodes_to_converge.map_or("-".into(), |e| e.to_string()))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    for p in &r.plots {
        let _ = writeln!(s, "wrote {p}");
    }
    s
}
