//! The learned controller shipped in the binary matches what the robot and
//! the learner run now: the files are those the manifest names (SHA-256),
//! the policy passes the robot's own checks (layout, checksum, finite, shape),
//! the learner's seed holds the same actor, version and layout, and the
//! robot's observation has the order and scaling the policy was trained on
//! (the probe below) under the same layout name. When this fails after a
//! change of the observation, name the new layout (`OBS_LAYOUT`) and train
//! again with the command in `services/ward/policy/README.md`.

use sha2::{Digest, Sha256};
use ward_robot_agent::ddpg::{CommandView, Observation, ACTION_DIM, OBS_LAYOUT, STATE_DIM};

/// An observation with every feature away from its clamps and defaults.
fn probe() -> Observation {
    Observation {
        v_mps: 0.61,
        accel_mps2: -0.12,
        v_plan_mps: [0.7, 0.8, 0.5, 0.3],
        door_ahead: Some((4.5, 0.25)),
        person_range_m: 2.5,
        person_range_prev_m: 3.1,
        front_range_m: 5.3,
        beacon_range_m: Some(6.2),
        zone_occupancy: Some(3),
        command: Some(CommandView {
            v_mps: 0.55,
            uplink_s: 4.0,
            age_s: 4.5,
            robot_then_mps: Some(0.66),
        }),
    }
}

fn hex(b: &[u8]) -> String {
    Sha256::digest(b)
        .iter()
        .map(|x| format!("{x:02x}"))
        .collect()
}

#[test]
fn the_shipped_policy_is_the_manifests_and_fits_the_robot_of_today() {
    let m = ward::shipped::manifest().expect("manifest");
    let (policy_json, seed) = ward::shipped::files();
    assert_eq!(
        hex(policy_json),
        m.policy_sha256,
        "busy.policy.json is not the manifest's"
    );
    assert_eq!(
        hex(seed),
        m.learner_seed_sha256,
        "busy.learner-seed is not the manifest's"
    );

    let p = ward::shipped::policy().expect("the robot takes the shipped policy");
    assert_eq!(p.version, m.version);
    assert_eq!(
        (
            p.layer_sizes.first().copied(),
            p.layer_sizes.last().copied()
        ),
        (Some(STATE_DIM as u32), Some(ACTION_DIM as u32))
    );
    assert_eq!(p.obs_layout, m.obs_layout);
    let probe_now = probe().to_vec().to_vec();
    assert!(
        probe_now == m.observation_probe || OBS_LAYOUT != m.obs_layout,
        "the robot's observation changed under the same layout name `{OBS_LAYOUT}`: a robot \
         would misread every policy of the old layout; name the new layout (OBS_LAYOUT)"
    );
    assert_eq!(
        (OBS_LAYOUT, &probe_now),
        (m.obs_layout.as_str(), &m.observation_probe),
        "the robot's observation changed since the shipped policy was trained: train it again \
         (services/ward/policy/README.md) and record obs_layout = {OBS_LAYOUT:?}, \
         observation_probe = {probe_now:?}"
    );

    let t = ward_learner::checkpoint::from_bytes(seed).expect("the learner takes the seed");
    assert_eq!(
        t.version(),
        m.version,
        "seed and policy from different runs"
    );
    assert_eq!(t.config().obs_layout, m.obs_layout, "the seed's layout");
    let seed_actor = t.policy();
    assert_eq!(
        seed_actor.params, p.params,
        "the seed's actor is not the shipped policy"
    );
    assert!(
        t.streams.is_empty(),
        "a seed must not carry a robot's stream position"
    );
    assert_eq!(t.replay().len(), 0);
}
