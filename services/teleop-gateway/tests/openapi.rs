//! The running server against `openapi.yaml`: every route the router has is
//! documented and every documented operation exists; unauthenticated calls
//! get the documented 401, roles below `x-min-role` the documented 403,
//! allowed calls the documented success status with the schema's required
//! fields; driving needs control (409 without); bad input is a 4xx JSON
//! error; the WebSocket checks the cookie and the Origin; logins are
//! throttled (429, counted). Every command lands in the SQLite audit trail. The
//! document has no key without a value (the mark of an unquoted comma).

mod common;

use std::collections::BTreeSet;

use common::{get_json, login, pw, Server};
use serde_yaml::Value as Y;

fn spec() -> Y {
    serde_yaml::from_str(include_str!("../openapi.yaml")).expect("openapi.yaml parses")
}

/// Keys with no value, by path. The document has none on purpose: one
/// means a plain scalar with `, ` inside a flow mapping, which YAML splits
/// into a second key (`{ description: a, b }` is `description: a` and `b:`).
fn keys_without_value(v: &Y, at: &str, out: &mut Vec<String>) {
    match v {
        Y::Mapping(m) => {
            for (k, x) in m {
                let here = format!("{at}/{}", k.as_str().unwrap_or("?"));
                if x.is_null() {
                    out.push(here.clone());
                }
                keys_without_value(x, &here, out);
            }
        }
        Y::Sequence(s) => {
            for (i, x) in s.iter().enumerate() {
                keys_without_value(x, &format!("{at}[{i}]"), out);
            }
        }
        _ => {}
    }
}

#[test]
fn openapi_yaml_has_no_keys_without_value() {
    let mut stray = Vec::new();
    keys_without_value(&spec(), "", &mut stray);
    assert!(
        stray.is_empty(),
        "openapi.yaml: keys without a value (quote the scalar before them): {stray:?}"
    );
}

fn resolve<'a>(spec: &'a Y, v: &'a Y) -> &'a Y {
    match v.get("$ref").and_then(|r| r.as_str()) {
        Some(r) => {
            let mut cur = spec;
            for part in r.trim_start_matches("#/").split('/') {
                cur = &cur[part];
            }
            resolve(spec, cur)
        }
        None => v,
    }
}

/// The schema's `required` fields are present (for arrays: in every item).
fn check_required(spec: &Y, schema: &Y, body: &serde_json::Value, what: &str) {
    let schema = resolve(spec, schema);
    if schema.get("type").and_then(|t| t.as_str()) == Some("array") {
        let items = &schema["items"];
        for (i, b) in body
            .as_array()
            .unwrap_or_else(|| panic!("{what}: not an array: {body}"))
            .iter()
            .enumerate()
        {
            check_required(spec, items, b, &format!("{what}[{i}]"));
        }
        return;
    }
    if let Some(req) = schema.get("required").and_then(|r| r.as_sequence()) {
        for f in req {
            let f = f.as_str().expect("field name");
            assert!(
                body.get(f).is_some(),
                "{what}: required field `{f}` missing in {body}"
            );
        }
    }
}

fn role_rank(r: &str) -> u8 {
    match r {
        "viewer" => 0,
        "operator" => 1,
        "clinician" => 2,
        "admin" => 3,
        other => panic!("unknown x-min-role {other}"),
    }
}

struct Op {
    method: String,
    path: String,
    op: Y,
}

fn ops(spec: &Y) -> Vec<Op> {
    let mut out = Vec::new();
    for (path, item) in spec["paths"].as_mapping().expect("paths") {
        for (method, op) in item.as_mapping().expect("path item") {
            out.push(Op {
                method: method.as_str().expect("method").to_uppercase(),
                path: path.as_str().expect("path").to_string(),
                op: op.clone(),
            });
        }
    }
    out
}

fn concrete(o: &Op) -> String {
    let mut p = o.path.clone();
    if let Some(params) = o.op.get("parameters").and_then(|p| p.as_sequence()) {
        for prm in params {
            if prm["in"] == Y::from("path") {
                let name = prm["name"].as_str().expect("name");
                let ex = prm["example"].as_str().expect("path parameter example");
                p = p.replace(&format!("{{{name}}}"), ex);
            }
        }
    }
    p
}

fn example_body(o: &Op) -> Option<serde_json::Value> {
    let ex =
        o.op.get("requestBody")?
            .get("content")?
            .get("application/json")?
            .get("example")?;
    Some(serde_json::to_value(ex).expect("example as JSON"))
}

fn secured(o: &Op) -> bool {
    !matches!(o.op.get("security").and_then(|s| s.as_sequence()), Some(s) if s.is_empty())
}

fn documents(o: &Op, status: u16) -> bool {
    o.op["responses"].get(status.to_string()).is_some()
}

async fn call(
    http: &reqwest::Client,
    s: &Server,
    o: &Op,
    cookie: Option<&str>,
    body: Option<serde_json::Value>,
) -> reqwest::Response {
    let url = s.url(&concrete(o));
    let mut rb = match o.method.as_str() {
        "GET" => http.get(url),
        "POST" => http.post(url),
        m => panic!("method {m} not handled by the test"),
    };
    if let Some(c) = cookie {
        rb = rb.header("Cookie", c);
    }
    if let Some(b) = body {
        rb = rb.json(&b);
    }
    rb.send().await.expect("request")
}

async fn error_json(r: reqwest::Response, want: u16, what: &str) -> serde_json::Value {
    assert_eq!(r.status().as_u16(), want, "{what}");
    let ct = r
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string();
    assert!(
        ct.starts_with("application/json"),
        "{what}: error content-type {ct}"
    );
    let v: serde_json::Value = r.json().await.expect("error body is JSON");
    assert!(
        v["error"].as_str().is_some_and(|e| !e.is_empty()),
        "{what}: {v}"
    );
    assert!(
        v["code"].as_str().is_some_and(|e| !e.is_empty()),
        "{what}: {v}"
    );
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn openapi_matches_the_running_server() {
    let spec = spec();
    let all = ops(&spec);
    // Both ways: documented ⇔ routed.
    let documented: BTreeSet<(String, String)> = all
        .iter()
        .map(|o| (o.method.clone(), o.path.clone()))
        .collect();
    let routed: BTreeSet<(String, String)> = ward_teleop_gateway::http::routes()
        .into_iter()
        .map(|(m, p)| (m.to_string(), p.to_string()))
        .collect();
    assert_eq!(documented, routed, "openapi.yaml and the router disagree");

    let s = Server::start("openapi").await;
    let http = reqwest::Client::new();
    let viewer = login(&http, &s, "nurse", pw("nurse")).await;
    let op_cookie = login(&http, &s, "op", pw("op")).await;

    for o in &all {
        let what = format!("{} {}", o.method, o.path);
        let body = example_body(o);
        if secured(o) {
            assert!(documents(o, 401), "{what}: 401 not documented");
            let r = call(&http, &s, o, None, body.clone()).await;
            error_json(r, 401, &format!("{what} without a session")).await;
            // A made-up cookie is no better.
            let r = call(&http, &s, o, Some("ward_session=00ff"), body.clone()).await;
            error_json(r, 401, &format!("{what} with a forged cookie")).await;
        }
        if matches!(
            o.path.as_str(),
            "/api/v1/logout" | "/api/v1/login" | "/api/v1/ws" | "/api/v1/password"
        ) {
            continue; // exercised below
        }
        let min =
            o.op.get("x-min-role")
                .and_then(|r| r.as_str())
                .unwrap_or("viewer");
        let r = call(
            &http,
            &s,
            o,
            secured(o).then_some(viewer.as_str()),
            body.clone(),
        )
        .await;
        if role_rank(min) > 0 {
            assert!(documents(o, 403), "{what}: 403 not documented");
            let v = error_json(r, 403, &format!("{what} as a viewer")).await;
            assert_eq!(v["code"], "forbidden", "{what}");
            continue;
        }
        let ok: u16 = o.op["responses"]
            .as_mapping()
            .expect("responses")
            .keys()
            .filter_map(|k| k.as_str().and_then(|k| k.parse().ok()))
            .filter(|c: &u16| (200..300).contains(c))
            .min()
            .expect("a 2xx response");
        let status = r.status().as_u16();
        if o.path == "/api/v1/control/release" {
            // A viewer holds no control: releasing nothing is fine.
            assert_eq!(status, 200, "{what}");
        } else {
            assert_eq!(status, ok, "{what} as a viewer");
        }
        let ct = r
            .headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_string();
        let content = resolve(&spec, &o.op["responses"][ok.to_string()])["content"].clone();
        let types: Vec<String> = content
            .as_mapping()
            .map(|m| {
                m.keys()
                    .filter_map(|k| k.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default();
        assert!(
            types.iter().any(|t| ct.starts_with(t.as_str())),
            "{what}: content-type {ct} not in {types:?}"
        );
        if ct.starts_with("application/json") {
            let v: serde_json::Value = r.json().await.expect("json");
            if let Some(schema) = content
                .get("application/json")
                .and_then(|c| c.get("schema"))
            {
                check_required(&spec, schema, &v, &what);
            }
        }
    }

    // Driving needs control: 409 first, 202 once taken.
    let cmds: Vec<&Op> = all
        .iter()
        .filter(|o| o.op.get("x-needs-control").is_some())
        .collect();
    assert_eq!(cmds.len(), 4, "speed, stop, mode, goal");
    for o in &cmds {
        let r = call(&http, &s, o, Some(&op_cookie), example_body(o)).await;
        let v = error_json(r, 409, &format!("{} without control", o.path)).await;
        assert_eq!(v["code"], "not_driver");
    }
    let take = http
        .post(s.url("/api/v1/control/take"))
        .header("Cookie", &op_cookie)
        .send()
        .await
        .expect("take");
    assert_eq!(take.status(), 200);
    let t: serde_json::Value = take.json().await.expect("json");
    assert_eq!(t["driver"]["user"], "op");
    let mut seqs = Vec::new();
    for o in &cmds {
        let r = call(&http, &s, o, Some(&op_cookie), example_body(o)).await;
        assert_eq!(r.status(), 202, "{} as the driver", o.path);
        let v: serde_json::Value = r.json().await.expect("json");
        check_required(
            &spec,
            &spec["components"]["schemas"]["Accepted"],
            &v,
            &o.path,
        );
        seqs.push(v["seq"].as_u64().expect("seq"));
    }
    assert_eq!(
        seqs,
        vec![0, 1, 2, 3],
        "one envelope sequence per command key"
    );
    // Another operator cannot take it; an admin can force it.
    let adm = login(&http, &s, "adm", pw("adm")).await;
    let r = http
        .post(s.url("/api/v1/control/take"))
        .header("Cookie", &adm)
        .send()
        .await
        .expect("take");
    let v = error_json(r, 409, "take held control without force").await;
    assert_eq!(v["code"], "control_held");
    let r = http
        .post(s.url("/api/v1/control/take?force=true"))
        .header("Cookie", &adm)
        .send()
        .await
        .expect("take");
    assert_eq!(r.status(), 200, "admin forces");
    let o = cmds[0];
    let r = call(&http, &s, o, Some(&op_cookie), example_body(o)).await;
    let v = error_json(r, 409, "op after the admin took over").await;
    assert_eq!(v["code"], "control_held");
    // E-stop: any operator engages; releasing needs control (or admin).
    let estop = |c: &str, engaged: bool| {
        http.post(s.url("/api/v1/estop"))
            .header("Cookie", c.to_string())
            .json(&serde_json::json!({"engaged": engaged, "reason": "test"}))
            .send()
    };
    assert_eq!(
        estop(&op_cookie, true).await.expect("estop").status(),
        202,
        "any operator may stop the robot"
    );
    error_json(
        estop(&op_cookie, false).await.expect("estop"),
        409,
        "release without control",
    )
    .await;
    assert_eq!(
        estop(&adm, false).await.expect("estop").status(),
        202,
        "admin releases"
    );

    // Bad input: typed 4xx JSON errors.
    let post = |path: &str, body: &str, ct: Option<&str>| {
        let mut rb = http
            .post(s.url(path))
            .header("Cookie", adm.clone())
            .body(body.to_string());
        if let Some(ct) = ct {
            rb = rb.header("Content-Type", ct.to_string());
        }
        rb.send()
    };
    let j = Some("application/json");
    let v = error_json(
        post("/api/v1/cmd/speed", r#"{"v_mps": 9}"#, j)
            .await
            .expect("req"),
        400,
        "speed 9 m/s",
    )
    .await;
    assert_eq!(v["code"], "invalid_command");
    error_json(
        post("/api/v1/cmd/speed", r#"{"v_mps": -1}"#, j)
            .await
            .expect("req"),
        400,
        "negative speed",
    )
    .await;
    let v = error_json(
        post("/api/v1/cmd/speed", "{not json", j)
            .await
            .expect("req"),
        400,
        "malformed",
    )
    .await;
    assert_eq!(v["code"], "malformed_json");
    error_json(
        post("/api/v1/cmd/speed", r#"{"v_mps": "fast"}"#, j)
            .await
            .expect("req"),
        422,
        "wrong type",
    )
    .await;
    error_json(
        post("/api/v1/cmd/speed", r#"{"v_mps": 0.2}"#, None)
            .await
            .expect("req"),
        415,
        "no content type",
    )
    .await;
    error_json(
        post("/api/v1/cmd/mode", r#"{"mode": "turbo"}"#, j)
            .await
            .expect("req"),
        400,
        "unknown mode",
    )
    .await;
    error_json(
        post("/api/v1/cmd/goal", r#"{"goal": "c"}"#, j)
            .await
            .expect("req"),
        400,
        "unknown goal",
    )
    .await;
    error_json(
        post(
            "/api/v1/estop",
            &format!(r#"{{"engaged": true, "reason": "{}"}}"#, "x".repeat(200)),
            j,
        )
        .await
        .expect("req"),
        400,
        "long reason",
    )
    .await;
    let big = format!(r#"{{"v_mps": 0.1, "pad": "{}"}}"#, "x".repeat(20_000));
    let r = post("/api/v1/cmd/speed", &big, j).await.expect("req");
    assert_eq!(r.status(), 413, "bodies over 16 KiB are refused");
    error_json(
        http.get(s.url("/api/v1/nothing"))
            .send()
            .await
            .expect("req"),
        404,
        "unknown path",
    )
    .await;
    error_json(
        http.get(s.url("/assets/secret.txt"))
            .send()
            .await
            .expect("req"),
        404,
        "unknown asset",
    )
    .await;
    // Cross-site state change refused even with a valid cookie.
    let r = http
        .post(s.url("/api/v1/cmd/stop"))
        .header("Cookie", &adm)
        .header("Origin", "http://evil.example")
        .send()
        .await
        .expect("req");
    let v = error_json(r, 403, "foreign Origin").await;
    assert_eq!(v["code"], "bad_origin");

    // The WebSocket: cookie and Origin.
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let ws_req = |cookie: Option<&str>, origin: Option<&str>| {
        let mut req = format!("ws://{}/api/v1/ws", s.addr)
            .into_client_request()
            .expect("req");
        if let Some(c) = cookie {
            req.headers_mut().insert("Cookie", c.parse().expect("hdr"));
        }
        if let Some(o) = origin {
            req.headers_mut().insert("Origin", o.parse().expect("hdr"));
        }
        req
    };
    let own = format!("http://{}", s.addr);
    for (c, o, want) in [
        (None, Some(own.as_str()), 401u16),
        (Some(viewer.as_str()), None, 403),
        (Some(viewer.as_str()), Some("http://evil.example"), 403),
    ] {
        match tokio_tungstenite::connect_async(ws_req(c, o)).await {
            Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => {
                assert_eq!(resp.status().as_u16(), want, "ws cookie={c:?} origin={o:?}")
            }
            other => panic!(
                "ws cookie={c:?} origin={o:?}: expected HTTP {want}, got {:?}",
                other.map(|_| ())
            ),
        }
    }
    let (mut ws, resp) = tokio_tungstenite::connect_async(ws_req(Some(&viewer), Some(&own)))
        .await
        .expect("ws upgrade");
    assert_eq!(resp.status().as_u16(), 101);
    use futures_util::StreamExt;
    let first = tokio::time::timeout(std::time::Duration::from_secs(5), ws.next())
        .await
        .expect("a frame")
        .expect("open")
        .expect("ok");
    let f: serde_json::Value = serde_json::from_str(first.to_text().expect("text")).expect("json");
    assert_eq!(f["type"], "slow");
    assert_eq!(f["state"]["driver"]["user"], "adm");
    // Logging out ends the socket too.
    let r = http
        .post(s.url("/api/v1/logout"))
        .header("Cookie", &viewer)
        .send()
        .await
        .expect("logout");
    assert_eq!(r.status(), 204);
    let closed = tokio::time::timeout(std::time::Duration::from_secs(5), async {
        while let Some(m) = ws.next().await {
            match m {
                Ok(tokio_tungstenite::tungstenite::Message::Close(Some(c))) => {
                    return Some(u16::from(c.code))
                }
                Ok(_) => continue,
                Err(_) => return None,
            }
        }
        None
    })
    .await
    .expect("socket closes after logout");
    assert_eq!(closed, Some(4401));
    error_json(
        http.get(s.url("/api/v1/me"))
            .header("Cookie", &viewer)
            .send()
            .await
            .expect("req"),
        401,
        "after logout",
    )
    .await;

    // Login throttling.
    // From one address, after the free failures, that address waits for
    // that user (a growing delay) even with the right password.
    for i in 0..ward_teleop_gateway::auth::FREE_PAIR_FAILURES {
        let r = http
            .post(s.url("/api/v1/login"))
            .json(&serde_json::json!({"username": "op", "password": format!("wrong{i}")}))
            .send()
            .await
            .expect("req");
        error_json(r, 401, "wrong password").await;
    }
    let r = http
        .post(s.url("/api/v1/login"))
        .json(&serde_json::json!({"username": "op", "password": pw("op")}))
        .send()
        .await
        .expect("req");
    assert!(
        r.headers().get("retry-after").is_some(),
        "Retry-After on 429"
    );
    let v = error_json(r, 429, "throttled even with the right password").await;
    assert_eq!(v["code"], "rate_limited");
    // Counted, not written one audit row each.
    let st: serde_json::Value = http
        .get(s.url("/api/v1/state"))
        .header("Cookie", &adm)
        .send()
        .await
        .expect("state")
        .json()
        .await
        .expect("state json");
    assert!(
        st["counts"]["login_throttled"].as_u64() >= Some(1),
        "throttled logins counted: {}",
        st["counts"]
    );

    // The audit trail has what happened, refusals included. Rows are written
    // behind the answers (the audit writer commits in batches): read until
    // the last one is in, bounded.
    let want = [
        ("op", "command", "sent"),
        ("op", "estop", "sent"),
        ("nurse", "command", "refused"),
        ("op", "command", "refused"),
        ("op", "login", "failed"),
        ("adm", "control", "ok"),
    ];
    let matches = |rows: &[serde_json::Value], (user, kind, outcome): (&str, &str, &str)| {
        rows.iter().any(|r| {
            r["user"] == user
                && r["kind"] == kind
                && r["outcome"]
                    .as_str()
                    .is_some_and(|o| o.starts_with(outcome))
        })
    };
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    let rows = loop {
        let r = http
            .get(s.url("/api/v1/audit?limit=500"))
            .header("Cookie", &adm)
            .send()
            .await
            .expect("audit");
        assert_eq!(r.status(), 200);
        let rows: Vec<serde_json::Value> = r.json().await.expect("json");
        if want.iter().all(|w| matches(&rows, *w)) || std::time::Instant::now() > deadline {
            break rows;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    };
    let has = |user: &str, kind: &str, outcome: &str| matches(&rows, (user, kind, outcome));
    assert!(has("op", "command", "sent"), "op's commands audited");
    assert!(has("op", "estop", "sent"), "op's E-stop audited");
    assert!(
        has("nurse", "command", "refused"),
        "the viewer's refused drive audited"
    );
    assert!(
        has("op", "command", "refused"),
        "op's refused (no control) drive audited"
    );
    assert!(has("op", "login", "failed"), "failed logins audited");
    assert!(
        !has("op", "login", "throttled"),
        "throttled logins are counted, not rows"
    );
    assert!(has("adm", "control", "ok"), "control changes audited");
    s.stop().await;
}

async fn post_json(
    http: &reqwest::Client,
    s: &Server,
    path: &str,
    cookie: &str,
    body: serde_json::Value,
) -> reqwest::Response {
    http.post(s.url(path))
        .header("Cookie", cookie)
        .json(&body)
        .send()
        .await
        .expect("request")
}

async fn audit_rows(http: &reqwest::Client, s: &Server, cookie: &str) -> Vec<serde_json::Value> {
    let (status, v) = get_json(http, s, "/api/v1/audit?limit=1000", cookie).await;
    assert_eq!(status, 200, "audit: {v}");
    v.as_array().cloned().unwrap_or_default()
}

/// A user whose password was given to them can do nothing but change it,
/// engage the E-stop and log out; the change ends their other sessions and
/// the old password stops working.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_given_password_must_be_changed_before_anything_else() {
    let s = Server::start("must-change").await;
    let http = reqwest::Client::new();
    let users_file = s.dir.join("users.toml");
    let mut u = ward_teleop_gateway::users::Users::load(&users_file).expect("users");
    assert!(u.require_change("op"));
    u.save(&users_file).expect("save");
    let old = pw("op");
    let first = login(&http, &s, "op", old).await;
    let other = login(&http, &s, "op", old).await;
    let (status, me) = get_json(&http, &s, "/api/v1/me", &first).await;
    assert_eq!(
        (status, &me["must_change_password"]),
        (200, &serde_json::json!(true))
    );
    for path in ["/api/v1/state", "/api/v1/sensors", "/api/v1/audit"] {
        let (status, v) = get_json(&http, &s, path, &first).await;
        assert_eq!(status, 403, "GET {path} before the change: {v}");
        assert_eq!(v["code"], "password_change_required", "{path}");
    }
    let r = post_json(
        &http,
        &s,
        "/api/v1/control/take",
        &first,
        serde_json::json!({}),
    )
    .await;
    assert_eq!(r.status(), 403, "taking control before the change");
    // Stopping is always allowed; giving motion back is not.
    let r = post_json(
        &http,
        &s,
        "/api/v1/estop",
        &first,
        serde_json::json!({"engaged": true}),
    )
    .await;
    assert_eq!(r.status(), 202, "engaging the E-stop before the change");
    let r = post_json(
        &http,
        &s,
        "/api/v1/estop",
        &first,
        serde_json::json!({"engaged": false}),
    )
    .await;
    assert_eq!(r.status(), 403, "releasing the E-stop before the change");
    let change = |current: &str, new: &str| serde_json::json!({"current": current, "new": new});
    let r = post_json(
        &http,
        &s,
        "/api/v1/password",
        &first,
        change("not-my-password", "brand-new-password"),
    )
    .await;
    assert_eq!(r.status(), 403, "wrong current password");
    let v: serde_json::Value = r.json().await.expect("json");
    assert_eq!(v["code"], "bad_credentials");
    let r = post_json(&http, &s, "/api/v1/password", &first, change(old, "short")).await;
    assert_eq!(r.status(), 400, "a new password under 8 characters");
    let r = post_json(&http, &s, "/api/v1/password", &first, change(old, old)).await;
    assert_eq!(r.status(), 400, "the same password again");
    let r = post_json(
        &http,
        &s,
        "/api/v1/password",
        &first,
        change(old, "brand-new-password"),
    )
    .await;
    assert_eq!(r.status(), 200, "the change");
    let fresh = r
        .headers()
        .get(reqwest::header::SET_COOKIE)
        .and_then(|v| v.to_str().ok())
        .and_then(|c| c.split(';').next())
        .expect("a fresh session cookie")
        .to_string();
    let me: serde_json::Value = r.json().await.expect("json");
    assert_eq!(me["must_change_password"], false);
    for (cookie, what) in [
        (&first, "the session that changed it"),
        (&other, "another session"),
    ] {
        let (status, _) = get_json(&http, &s, "/api/v1/me", cookie).await;
        assert_eq!(status, 401, "{what} ended with the old password");
    }
    let (status, _) = get_json(&http, &s, "/api/v1/state", &fresh).await;
    assert_eq!(status, 200, "the fresh session works");
    let r = http
        .post(s.url("/api/v1/login"))
        .json(&serde_json::json!({"username": "op", "password": old}))
        .send()
        .await
        .expect("login");
    assert_eq!(r.status(), 401, "the old password no longer logs in");
    login(&http, &s, "op", "brand-new-password").await;
    let u = ward_teleop_gateway::users::Users::load(&users_file).expect("users");
    assert!(
        !u.get("op").expect("op").must_change,
        "the file says the change is done"
    );
    let adm = login(&http, &s, "adm", pw("adm")).await;
    let rows = audit_rows(&http, &s, &adm).await;
    let outcomes: Vec<&str> = rows
        .iter()
        .filter(|r| r["user"] == "op" && r["action"] == "change password")
        .filter_map(|r| r["outcome"].as_str())
        .collect();
    assert!(
        outcomes.contains(&"ok"),
        "the change is audited: {outcomes:?}"
    );
    assert!(
        outcomes.iter().any(|o| o.starts_with("failed")),
        "the wrong current password is audited: {outcomes:?}"
    );
    s.stop().await;
}

/// Vitals reach clinicians and admins only, over REST and the WebSocket,
/// and every read by them is an audit row; other roles see the row withheld.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vitals_are_for_clinicians_and_every_read_is_audited() {
    use futures_util::StreamExt;
    let s = Server::start("vitals").await;
    let http = reqwest::Client::new();
    let keys = ward_proto::Keys::new(ward_proto::Id::new("gh1").expect("id"));
    let bed = ward_proto::Id::new("bed-b").expect("id");
    let reading = ward_proto::IotReading {
        sensor: bed.clone(),
        measured_at_s: 1.0,
        value: ward_proto::IotValue::Vitals {
            heart_rate_bpm: 72.0,
            spo2_pct: 97.0,
            resp_rate_bpm: 14.0,
        },
    };
    let key = keys.iot(ward_proto::SensorKind::Vitals, &bed);
    let doc = login(&http, &s, "doc", pw("doc")).await;
    let nurse = login(&http, &s, "nurse", pw("nurse")).await;
    let op = login(&http, &s, "op", pw("op")).await;
    let adm = login(&http, &s, "adm", pw("adm")).await;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    let mut seq = 0;
    let doc_rows = loop {
        seq += 1;
        s.session()
            .put(
                &key,
                ward_proto::encode("sensor-gateway/test", seq, 1.0, &reading),
            )
            .await
            .expect("put");
        let (status, v) = get_json(&http, &s, "/api/v1/sensors", &doc).await;
        assert_eq!(status, 200);
        if v.as_array().is_some_and(|a| !a.is_empty()) || std::time::Instant::now() > deadline {
            break v;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    };
    let row = |v: &serde_json::Value| {
        v.as_array()
            .and_then(|a| a.iter().find(|r| r["sensor"] == "bed-b").cloned())
            .unwrap_or_else(|| panic!("the vitals row in {v}"))
    };
    let r = row(&doc_rows);
    assert_eq!(
        (r["withheld"].clone(), r["value"]["heart_rate_bpm"].clone()),
        (false.into(), 72.0.into()),
        "a clinician sees them"
    );
    let (_, v) = get_json(&http, &s, "/api/v1/sensors", &adm).await;
    assert_eq!(row(&v)["value"]["spo2_pct"], 97.0, "an admin sees them");
    for (cookie, who) in [(&nurse, "viewer"), (&op, "operator")] {
        let (_, v) = get_json(&http, &s, "/api/v1/sensors", cookie).await;
        let r = row(&v);
        assert_eq!(
            (r["withheld"].clone(), r["value"].clone()),
            (true.into(), serde_json::Value::Null),
            "a {who} does not: {r}"
        );
        assert!(
            !v.to_string().contains("heart_rate"),
            "nothing of them reaches a {who}: {v}"
        );
    }
    // The live channel: the same rule on its once-a-second frames.
    let ws_frame = |cookie: String| {
        let url = format!("ws://{}/api/v1/ws", s.addr);
        let origin = format!("http://{}", s.addr);
        async move {
            use tokio_tungstenite::tungstenite::client::IntoClientRequest;
            let mut req = url.into_client_request().expect("request");
            req.headers_mut()
                .insert("Cookie", cookie.parse().expect("cookie"));
            req.headers_mut()
                .insert("Origin", origin.parse().expect("origin"));
            let (mut ws, _) = tokio_tungstenite::connect_async(req).await.expect("ws");
            let mut slow = None;
            while slow.is_none() {
                let m = tokio::time::timeout(std::time::Duration::from_secs(10), ws.next())
                    .await
                    .expect("a frame in time")
                    .expect("open")
                    .expect("frame");
                if let Ok(t) = m.to_text() {
                    let v: serde_json::Value = serde_json::from_str(t).expect("json");
                    if v["type"] == "slow" {
                        slow = Some(v);
                    }
                }
            }
            let _ = ws.close(None).await;
            slow.expect("slow frame")
        }
    };
    let f = ws_frame(doc.clone()).await;
    assert_eq!(
        row(&f["sensors"])["value"]["heart_rate_bpm"],
        72.0,
        "a clinician's live frame"
    );
    let f = ws_frame(nurse.clone()).await;
    assert_eq!(
        row(&f["sensors"])["withheld"],
        true,
        "a viewer's live frame"
    );
    assert!(!f.to_string().contains("heart_rate"), "{f}");
    // Every read by a clinician is a row: the REST read and the stream's opening and closing.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    let rows = loop {
        let rows = audit_rows(&http, &s, &adm).await;
        let actions: Vec<String> = rows
            .iter()
            .filter(|r| r["user"] == "doc" && r["kind"] == "vitals")
            .filter_map(|r| r["action"].as_str().map(String::from))
            .collect();
        if actions.iter().any(|a| a == "stream closed") || std::time::Instant::now() > deadline {
            break actions;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    };
    for a in ["read", "stream opened", "stream closed"] {
        assert!(
            rows.iter().any(|r| r == a),
            "the clinician's `{a}` is audited: {rows:?}"
        );
    }
    let all = audit_rows(&http, &s, &adm).await;
    assert!(
        !all.iter()
            .any(|r| r["kind"] == "vitals" && (r["user"] == "nurse" || r["user"] == "op")),
        "nothing was read by the others, so nothing is recorded for them"
    );
    s.stop().await;
}
