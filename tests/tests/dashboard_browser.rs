//! The operator dashboard in a real browser (Debian's chromium, headless,
//! driven over WebDriver by chromedriver) against the whole platform in real
//! time (`ward up`'s shape, every service on its own Zenoh session, a 1 s
//! network delay each way so the test sees effects quickly): log in, watch
//! the robot move on the map (and where the predictive display puts it
//! now), take control and send a speed (v_ref changes,
//! then the command reaches the robot), press E-stop (the simulated robot
//! stops: checked on the page and in the simulator's ground truth), an
//! unauthenticated API call gets 401, a viewer trying to drive gets 403.
//! The audit trail then holds the speed command with the robot's real
//! application delay. Screenshots go to `target/artifacts/dashboard/`.
//!
//! Needs `chromium` and `chromedriver` (`apt-get install -y chromium
//! chromium-driver`, which `.ci/run` does): without them the test fails.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::{Client, ClientBuilder, Locator};
use tokio::sync::watch;
use ward::embedded;
use ward_proto::ControllerKind;
use ward_runtime::ZenohConfig;
use ward_teleop_gateway::control::Role;
use ward_tests::scenario;

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
const DELAY_S: f64 = 1.0;

struct Driver(Child);
impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn artifacts() -> PathBuf {
    // tests/ is one level below the workspace root.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf();
    let dir = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"))
        .join("artifacts")
        .join("dashboard");
    std::fs::create_dir_all(&dir).expect("artifacts dir");
    dir
}

async fn shot(c: &Client, name: &str) {
    let png = c.screenshot().await.expect("screenshot");
    let p = artifacts().join(name);
    std::fs::write(&p, png).expect("write screenshot");
    eprintln!("screenshot: {}", p.display());
}

async fn text(c: &Client, css: &str) -> String {
    c.find(Locator::Css(css))
        .await
        .unwrap_or_else(|e| panic!("{css}: {e}"))
        .text()
        .await
        .expect("text")
}

async fn js(c: &Client, script: &str) -> serde_json::Value {
    c.execute(script, vec![])
        .await
        .unwrap_or_else(|e| panic!("script {script}: {e}"))
}

/// Polls `f` until it gives `Some` or `timeout` passes.
async fn until<T, F, Fut>(what: &str, timeout: Duration, mut f: F) -> T
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Option<T>>,
{
    let t0 = Instant::now();
    loop {
        if let Some(v) = f().await {
            return v;
        }
        assert!(
            t0.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

async fn robot_xy(c: &Client) -> Option<(f64, f64)> {
    let v = js(c, "const d = document.getElementById('map').dataset; return d.robotX ? [Number(d.robotX), Number(d.robotY)] : null;").await;
    let a = v.as_array()?;
    Some((a[0].as_f64()?, a[1].as_f64()?))
}

/// The number in an element's text, e.g. "0.31 m/s" → 0.31.
async fn number(c: &Client, css: &str) -> Option<f64> {
    text(c, css).await.split_whitespace().next()?.parse().ok()
}

async fn login(c: &Client, base: &str, user: &str, pw: &str) {
    submit_login(c, base, user, pw).await;
    wait_dash(c).await;
}

/// Fills in and sends the login form.
async fn submit_login(c: &Client, base: &str, user: &str, pw: &str) {
    c.goto(base).await.expect("open the page");
    let u = c
        .wait()
        .at_most(Duration::from_secs(20))
        .for_element(Locator::Css("#username"))
        .await
        .expect("login form");
    until("the login form", Duration::from_secs(10), || async {
        js(
            c,
            "return !document.getElementById('login-view').classList.contains('hidden')",
        )
        .await
        .as_bool()
        .filter(|b| *b)
    })
    .await;
    u.clear().await.expect("clear");
    u.send_keys(user).await.expect("type user");
    let p = c.find(Locator::Css("#password")).await.expect("password");
    p.send_keys(pw).await.expect("type password");
    c.find(Locator::Css("#login-btn"))
        .await
        .expect("button")
        .click()
        .await
        .expect("click");
}

/// Waits for the dashboard view to show.
async fn wait_dash(c: &Client) {
    until(
        "the dashboard after login",
        Duration::from_secs(20),
        || async {
            js(
                c,
                "return !document.getElementById('dash-view').classList.contains('hidden')",
            )
            .await
            .as_bool()
            .filter(|b| *b)
        },
    )
    .await;
}

/// A fetch from the page, as the browser sends it: returns (status, JSON body).
async fn page_fetch(
    c: &Client,
    method: &str,
    path: &str,
    body: Option<&str>,
    credentials: &str,
) -> (u64, serde_json::Value) {
    let script = format!(
        "const done = arguments[arguments.length - 1];
         fetch({path:?}, {{method: {method:?}, credentials: {credentials:?}, headers: {{'Content-Type': 'application/json'}}, body: {body}}})
           .then(async r => done([r.status, await r.text()])).catch(e => done([0, String(e)]));",
        body = body.map_or("undefined".to_string(), |b| format!("{b:?}"))
    );
    let v = c
        .execute_async(&script, vec![])
        .await
        .expect("fetch script");
    let status = v[0].as_u64().expect("status");
    let body =
        serde_json::from_str(v[1].as_str().unwrap_or("null")).unwrap_or(serde_json::Value::Null);
    (status, body)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_in_a_real_browser() {
    assert!(
        Path::new(CHROMIUM).exists() && Path::new(CHROMEDRIVER).exists(),
        "this test needs Debian's chromium and chromium-driver: apt-get install -y chromium chromium-driver (.ci/run installs them)"
    );
    // The platform with its dashboard.
    let (dir, dash) = ward_tests::dashboard(
        "browser",
        &[
            ("doc", Role::Operator, "doctor-password"),
            ("nurse", Role::Viewer, "nurse-password"),
        ],
    );
    let audit_db = dash.audit_db.clone();
    let bound = dash.bound.clone();
    let mut sc = scenario(3, ControllerKind::Spid, DELAY_S, 1.0e6);
    sc.lockstep = false;
    sc.duration_s = None;
    sc.dashboard = Some(dash);
    let (stop, rx) = watch::channel(false);
    let mesh = ZenohConfig::loopback_mesh(embedded::PEERS).expect("ports");
    let sc2 = sc.clone();
    let platform = tokio::spawn(async move { embedded::run_on(&sc2, &mesh, rx, false).await });
    let addr = until(
        "the dashboard to listen",
        Duration::from_secs(60),
        || async {
            assert!(
                !platform.is_finished(),
                "the platform stopped during start-up"
            );
            bound.get().copied()
        },
    )
    .await;
    let base = format!("http://{addr}/");

    // Unauthenticated API → 401, over plain HTTP.
    let http = reqwest::Client::new();
    let r = http
        .get(format!("http://{addr}/api/v1/state"))
        .send()
        .await
        .expect("state");
    assert_eq!(r.status(), 401, "unauthenticated state");
    let r = http
        .post(format!("http://{addr}/api/v1/estop"))
        .json(&serde_json::json!({"engaged": true}))
        .send()
        .await
        .expect("estop");
    assert_eq!(r.status(), 401, "unauthenticated E-stop");

    // The browser.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .expect("port")
        .local_addr()
        .expect("addr")
        .port();
    let _driver = Driver(
        Command::new(CHROMEDRIVER)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromedriver"),
    );
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        serde_json::json!({
            "binary": CHROMIUM,
            "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1440,2000", "--hide-scrollbars"],
        }),
    );
    let c = until(
        "chromedriver to accept a session",
        Duration::from_secs(30),
        || {
            let caps = caps.clone();
            async move {
                let mut b =
                    ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new());
                b.capabilities(caps);
                b.connect(&format!("http://127.0.0.1:{port}")).await.ok()
            }
        },
    )
    .await;

    // Log in and see the robot move on the map.
    login(&c, &base, "doc", "doctor-password").await;
    let (x0, y0) = until("the robot on the map", Duration::from_secs(60), || {
        robot_xy(&c)
    })
    .await;
    let (x1, y1) = until(
        "the robot to move 1 m on the map",
        Duration::from_secs(60),
        || async {
            robot_xy(&c)
                .await
                .filter(|(x, y)| (x - x0).hypot(y - y0) > 1.0)
        },
    )
    .await;
    eprintln!("robot moved on the map from ({x0:.2}, {y0:.2}) to ({x1:.2}, {y1:.2})");
    // The live plots redraw at the telemetry rate (≥ 5 Hz asked for).
    let r0 = js(&c, "return window.wardStats.renders")
        .await
        .as_f64()
        .expect("renders");
    let t0 = Instant::now();
    tokio::time::sleep(Duration::from_secs(3)).await;
    let r1 = js(&c, "return window.wardStats.renders")
        .await
        .as_f64()
        .expect("renders");
    let hz = (r1 - r0) / t0.elapsed().as_secs_f64();
    eprintln!("plots redrawn at {hz:.1} Hz in the browser");
    assert!(hz >= 5.0, "plots redrawn at {hz:.1} Hz");
    let banner = text(&c, "#banner").await;
    assert!(
        banner.contains("controller spid"),
        "banner names the controller: {banner}"
    );
    // The predictive display: where the robot is now, and in simulation how far from the truth.
    let note = until(
        "the predictive display",
        Duration::from_secs(10),
        || async {
            let n = text(&c, "#map-note").await;
            (n.contains("predicted now") && n.contains("from the true pose")).then_some(n)
        },
    )
    .await;
    eprintln!("map note: {note}");
    // The fleet table: this robot's line, with its controller and its Stop
    // button, and the button that stops the whole fleet.
    let fleet = until("the fleet table", Duration::from_secs(10), || async {
        let t = text(&c, "#fleet tbody").await;
        (t.contains("r1 (driven here)")
            && t.contains("spid")
            && t.contains("Driving")
            && t.contains("Stop"))
        .then_some(t)
    })
    .await;
    assert_eq!(text(&c, "#estop-all").await, "E-STOP ALL ROBOTS");
    eprintln!("fleet: {fleet}");
    shot(&c, "01-dashboard-robot-moving.png").await;

    // Take control, drive manually, send a speed: v_ref changes at once, the robot gets it one uplink delay later.
    c.find(Locator::Css("#take"))
        .await
        .expect("take")
        .click()
        .await
        .expect("click");
    until("doc to drive", Duration::from_secs(10), || async {
        (text(&c, "#driver").await == "doc").then_some(())
    })
    .await;
    c.find(Locator::Css("[data-mode=manual]"))
        .await
        .expect("manual")
        .click()
        .await
        .expect("click");
    js(&c, "const s = document.getElementById('speed'); s.value = '0.30'; s.dispatchEvent(new Event('input')); return true;").await;
    c.find(Locator::Css("#send-speed"))
        .await
        .expect("send")
        .click()
        .await
        .expect("click");
    until(
        "v_ref 0.30 by doc on the page",
        Duration::from_secs(10),
        || async {
            let t = text(&c, "#vref").await;
            (t.starts_with("0.30 m/s by doc")).then_some(())
        },
    )
    .await;
    until(
        "the robot to have the 0.30 m/s command",
        Duration::from_secs(20),
        || async { (text(&c, "#robot-cmd").await.starts_with("0.30 m/s")).then_some(()) },
    )
    .await;
    until(
        "the robot in manual mode",
        Duration::from_secs(20),
        || async {
            text(&c, "#controller")
                .await
                .ends_with("manual")
                .then_some(())
        },
    )
    .await;
    let v = until(
        "the robot to settle near 0.30 m/s",
        Duration::from_secs(30),
        || async {
            number(&c, "#vtarget")
                .await
                .filter(|v| *v <= 0.301)
                .and(number(&c, "#v").await)
                .filter(|v| (v - 0.30).abs() < 0.1)
        },
    )
    .await;
    eprintln!("robot at {v:.2} m/s after the 0.30 m/s command");
    shot(&c, "02-speed-command.png").await;

    // E-stop: the banner shows it and the robot stops.
    c.find(Locator::Css("#estop"))
        .await
        .expect("estop")
        .click()
        .await
        .expect("click");
    until("the E-stop banner", Duration::from_secs(20), || async {
        js(
            &c,
            "return !document.getElementById('estop-banner').classList.contains('hidden')",
        )
        .await
        .as_bool()
        .filter(|b| *b)
    })
    .await;
    until("the robot to stop", Duration::from_secs(20), || async {
        number(&c, "#v").await.filter(|v| v.abs() < 0.01)
    })
    .await;
    shot(&c, "03-estop-stopped.png").await;

    // The browser without its cookie gets 401; the driver's own fetch works.
    let (st, body) = page_fetch(&c, "GET", "/api/v1/state", None, "omit").await;
    assert_eq!(st, 401, "fetch without credentials: {body}");
    assert_eq!(body["code"], "unauthenticated");
    let (st, body) = page_fetch(&c, "GET", "/api/v1/state", None, "same-origin").await;
    assert_eq!(st, 200, "{body}");
    assert_eq!(
        body["telemetry"]["estop"], true,
        "state shows the E-stop: {body}"
    );

    // A viewer: the controls are disabled, and driving anyway gets 403.
    c.find(Locator::Css("#logout"))
        .await
        .expect("logout")
        .click()
        .await
        .expect("click");
    // The nurse's password was given to her: the page asks for her own first.
    let users_file = dir.join("users.toml");
    let mut users = ward_teleop_gateway::users::Users::load(&users_file).expect("users");
    assert!(users.require_change("nurse"));
    users.save(&users_file).expect("save users");
    submit_login(&c, &base, "nurse", "nurse-password").await;
    until("the password form", Duration::from_secs(20), || async {
        js(
            &c,
            "return !document.getElementById('password-form').classList.contains('hidden') && document.getElementById('dash-view').classList.contains('hidden')",
        )
        .await
        .as_bool()
        .filter(|b| *b)
    })
    .await;
    shot(&c, "04a-password-change.png").await;
    for (id, value) in [
        ("#pw-current", "nurse-password"),
        ("#pw-new", "nurse-own-password"),
        ("#pw-again", "nurse-own-password"),
    ] {
        c.find(Locator::Css(id))
            .await
            .expect("password field")
            .send_keys(value)
            .await
            .expect("type");
    }
    c.find(Locator::Css("#pw-btn"))
        .await
        .expect("button")
        .click()
        .await
        .expect("click");
    wait_dash(&c).await;
    // A viewer sees the bedside monitor's row, not the patient's vitals.
    until("the vitals withheld", Duration::from_secs(20), || async {
        let t = text(&c, "#vitals-age").await;
        t.contains("clinicians only").then_some(())
    })
    .await;
    assert_eq!(text(&c, "#hr").await, "—", "no heart rate for a viewer");
    assert!(
        !ward_teleop_gateway::users::Users::load(&users_file)
            .expect("users")
            .get("nurse")
            .expect("nurse")
            .must_change,
        "the change reached the users file"
    );
    assert_eq!(
        js(&c, "return document.getElementById('estop').disabled").await,
        true,
        "a viewer's E-stop is disabled"
    );
    assert_eq!(
        js(&c, "return document.getElementById('take').disabled").await,
        true
    );
    let (st, body) = page_fetch(
        &c,
        "POST",
        "/api/v1/cmd/speed",
        Some(r#"{"v_mps": 0.5}"#),
        "same-origin",
    )
    .await;
    assert_eq!(st, 403, "viewer driving: {body}");
    assert_eq!(body["code"], "forbidden");
    let (st, _) = page_fetch(
        &c,
        "POST",
        "/api/v1/estop",
        Some(r#"{"engaged": false}"#),
        "same-origin",
    )
    .await;
    assert_eq!(st, 403, "viewer releasing the E-stop");
    until(
        "the robot on the viewer's map",
        Duration::from_secs(20),
        || robot_xy(&c),
    )
    .await;
    shot(&c, "04-viewer.png").await;

    // Tablet-sized window.
    c.set_window_size(820, 1180).await.expect("resize");
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let overflow = js(
        &c,
        "return document.documentElement.scrollWidth > window.innerWidth + 1",
    )
    .await;
    assert_eq!(overflow, false, "no horizontal scrolling at tablet width");
    shot(&c, "05-tablet.png").await;
    c.close().await.expect("close browser");

    // The ground truth: the simulated robot stood still after the E-stop.
    let _ = stop.send(true);
    let out = tokio::time::timeout(Duration::from_secs(60), platform)
        .await
        .expect("stops")
        .expect("join")
        .expect("platform ran");
    let tail: Vec<f64> = out.trace.iter().rev().take(20).map(|r| r.v_mps).collect();
    assert!(
        tail.iter().all(|v| v.abs() < 0.01),
        "simulated robot stopped: last speeds {tail:?}"
    );

    // The audit trail: doc's speed command, applied at the robot one uplink delay after it was sent.
    let a = ward_teleop_gateway::audit::AuditReader::open(&audit_db, "any").expect("audit db");
    let rows = a.recent(10_000, Some("doc"), false).expect("rows");
    let speed = rows
        .iter()
        .find(|r| r.action == "speed 0.30 m/s")
        .expect("speed command audited");
    assert_eq!(speed.outcome, "applied", "{speed:?}");
    let d = speed.delay_s.expect("delay known from the ack");
    // The emulated link and the robot both work on the simulator's 0.1 s
    // ticks, and the command's stamp falls anywhere inside a tick.
    assert!(
        (DELAY_S - 0.15..DELAY_S + 0.35).contains(&d),
        "applied {d:.3} s after sending (link delay {DELAY_S} s)"
    );
    let estop = rows
        .iter()
        .find(|r| r.kind == "estop")
        .expect("E-stop audited");
    assert_eq!(estop.outcome, "applied", "{estop:?}");
    let refused = a.recent(10_000, Some("nurse"), false).expect("rows");
    assert!(
        refused.iter().any(|r| r.outcome.starts_with("refused")),
        "viewer's attempt audited"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
