//! Cross-check of `ward_rl::Pendulum` against Gymnasium's own `Pendulum-v1`.
//!
//! Python comes from `WARD_GYM_PYTHON` if set, else the venv `<workspace>/target/gym-venv`
//! with `gymnasium` and `numpy` ([`ward_testkit::python_venv`]). If neither works the test
//! FAILS with the reason: a silent pass would hide that the port was never checked.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};
use ward_rl::Pendulum;

#[test]
fn pendulum_matches_gymnasium() {
    let python = ward_testkit::python_venv("gym-venv", &["gymnasium", "numpy"], "WARD_GYM_PYTHON")
        .unwrap_or_else(|e| {
            panic!("gymnasium reference unavailable (set WARD_GYM_PYTHON or allow PyPI): {e}")
        });
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut episodes = Vec::new();
    let mut total = 0;
    while total < 10_000 {
        // Lengths up to 210 cross the 200-step TimeLimit; states and torques beyond the
        // limits exercise the clips and angle wrapping.
        let len = rng.random_range(1..=210usize);
        let th = rng.random_range(-7.0..7.0f64);
        let thdot = rng.random_range(-9.0..9.0f64);
        let actions: Vec<f64> = (0..len).map(|_| rng.random_range(-3.0..3.0)).collect();
        total += len;
        episodes.push((th, thdot, actions));
    }
    let req = json!({"episodes": episodes.iter().map(|(th, thdot, a)| json!({"th": th, "thdot": thdot, "actions": a})).collect::<Vec<_>>()});
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/pendulum_ref.py");
    let mut child = Command::new(&python)
        .arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {python:?}: {e}"));
    child
        .stdin
        .take()
        .expect("stdin piped")
        .write_all(req.to_string().as_bytes())
        .expect("write request");
    let out = child.wait_with_output().expect("reference run");
    assert!(
        out.status.success(),
        "pendulum_ref.py failed (is gymnasium installed for {python:?}?):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let resp: Value = serde_json::from_slice(&out.stdout).expect("reference JSON");
    let eps = resp["episodes"].as_array().expect("episodes");
    assert_eq!(eps.len(), episodes.len());
    let (mut worst_obs, mut worst_r, mut worst_state) = (0.0f64, 0.0f64, 0.0f64);
    let mut env = Pendulum::default();
    for (k, ((th, thdot, actions), r)) in episodes.iter().zip(eps).enumerate() {
        env.reset_to(*th, *thdot);
        for (t, &u) in actions.iter().enumerate() {
            let s = env.step(u);
            let go = &r["obs"][t];
            for i in 0..3 {
                let d = (s.obs[i] as f64 - go[i].as_f64().expect("obs")).abs();
                worst_obs = worst_obs.max(d);
                assert!(
                    d <= 1e-9,
                    "episode {k} step {t} obs[{i}]: rust {} gym {}",
                    s.obs[i],
                    go[i]
                );
            }
            let dr = (s.reward - r["rewards"][t].as_f64().expect("reward")).abs();
            worst_r = worst_r.max(dr);
            assert!(
                dr <= 1e-9,
                "episode {k} step {t} reward: rust {} gym {}",
                s.reward,
                r["rewards"][t]
            );
            for i in 0..2 {
                worst_state = worst_state
                    .max((env.state()[i] - r["state"][t][i].as_f64().expect("state")).abs());
            }
            assert_eq!(
                s.truncated,
                r["truncated"][t].as_bool().expect("truncated"),
                "episode {k} step {t}"
            );
            assert_eq!(
                s.terminated,
                r["terminated"][t].as_bool().expect("terminated")
            );
        }
    }
    assert!(worst_state <= 1e-9, "internal state drift {worst_state}");
    println!("gymnasium {}: {total} steps over {} episodes, max |Δobs| {worst_obs:e}, |Δr| {worst_r:e}, |Δstate| {worst_state:e}", resp["gymnasium"], episodes.len());
}
