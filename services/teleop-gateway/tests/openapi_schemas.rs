//! Live answers of the running gateway against the response schemas of
//! `openapi.yaml`, both ways: every property an answer carries is documented
//! with its JSON type (and enum, and `nullable` for nulls), and every
//! documented property of an object the answers show is returned. Covers the
//! GET operations that answer JSON without robot traffic, once with nobody
//! driving and once with a human holding control, so both shapes of the
//! driver appear.

mod common;

use std::collections::BTreeSet;

use common::{login, pw, Server};
use serde_json::Value as J;
use serde_yaml::Value as Y;

fn spec() -> Y {
    serde_yaml::from_str(include_str!("../openapi.yaml")).expect("openapi.yaml parses")
}

/// The node at a `#/a/b` pointer.
fn at<'a>(spec: &'a Y, ptr: &str) -> &'a Y {
    let mut cur = spec;
    for part in ptr
        .trim_start_matches('#')
        .split('/')
        .filter(|p| !p.is_empty())
    {
        cur = cur
            .get(part)
            .unwrap_or_else(|| panic!("openapi.yaml has nothing at {ptr}"));
    }
    cur
}

/// Follows `$ref`s: the schema and the pointer it really lives at.
fn resolve(spec: &Y, ptr: String) -> (&Y, String) {
    match at(spec, &ptr).get("$ref").and_then(|r| r.as_str()) {
        Some(r) => resolve(spec, r.to_string()),
        None => (at(spec, &ptr), ptr),
    }
}

fn str_of<'a>(y: &'a Y, key: &str) -> Option<&'a str> {
    y.get(key).and_then(|v| v.as_str())
}

fn json_type_ok(ty: &str, v: &J) -> bool {
    match ty {
        "string" => v.is_string(),
        "number" => v.is_number(),
        "integer" => v.is_i64() || v.is_u64(),
        "boolean" => v.is_boolean(),
        "array" => v.is_array(),
        "object" => v.is_object(),
        other => panic!("schema type {other} not handled by the test"),
    }
}

/// What the answers showed, by schema pointer.
#[derive(Default)]
struct Seen {
    /// Objects with documented properties that appeared (non-null).
    objects: BTreeSet<String>,
    /// `<object pointer>/properties/<name>` that appeared.
    properties: BTreeSet<String>,
    /// A set: both rounds see the same disagreements.
    problems: BTreeSet<String>,
}

impl Seen {
    fn check(&mut self, spec: &Y, ptr: String, v: &J, at_json: &str) {
        let (schema, ptr) = resolve(spec, ptr);
        if v.is_null() {
            if schema.get("nullable").and_then(|n| n.as_bool()) != Some(true) {
                self.problems
                    .insert(format!("{at_json}: null, but {ptr} is not nullable"));
            }
            return;
        }
        if let Some(ty) = str_of(schema, "type") {
            if !json_type_ok(ty, v) {
                self.problems
                    .insert(format!("{at_json}: {v} is not of type {ty} ({ptr})"));
                return;
            }
        }
        if let Some(allowed) = schema.get("enum").and_then(|e| e.as_sequence()) {
            let allowed: Vec<J> = allowed
                .iter()
                .map(|a| serde_json::to_value(a).expect("enum value as JSON"))
                .collect();
            if !allowed.contains(v) {
                self.problems
                    .insert(format!("{at_json}: {v} not in the enum of {ptr}"));
            }
        }
        if let Some(items) = v.as_array() {
            for (i, item) in items.iter().enumerate() {
                self.check(
                    spec,
                    format!("{ptr}/items"),
                    item,
                    &format!("{at_json}[{i}]"),
                );
            }
            return;
        }
        let Some(obj) = v.as_object() else { return };
        // An object schema without properties is free-form (the layout, IoT values).
        let Some(props) = schema.get("properties").and_then(|p| p.as_mapping()) else {
            return;
        };
        self.objects.insert(ptr.clone());
        for (name, value) in obj {
            let here = format!("{at_json}.{name}");
            if props.get(name.as_str()).is_none() {
                self.problems
                    .insert(format!("{here}: not documented in {ptr}/properties"));
                continue;
            }
            let p = format!("{ptr}/properties/{name}");
            self.properties.insert(p.clone());
            self.check(spec, p, value, &here);
        }
        for req in schema
            .get("required")
            .and_then(|r| r.as_sequence())
            .into_iter()
            .flatten()
        {
            let req = req.as_str().expect("required field name");
            if !obj.contains_key(req) {
                self.problems
                    .insert(format!("{at_json}: required `{req}` missing ({ptr})"));
            }
        }
    }

    /// Documented properties reachable from `ptr`, each as (object pointer,
    /// property pointer).
    fn documented(spec: &Y, ptr: String, out: &mut BTreeSet<(String, String)>) {
        let (schema, ptr) = resolve(spec, ptr);
        if schema.get("items").is_some() {
            Self::documented(spec, format!("{ptr}/items"), out);
        }
        for (name, _) in schema
            .get("properties")
            .and_then(|p| p.as_mapping())
            .into_iter()
            .flatten()
        {
            let p = format!("{ptr}/properties/{}", name.as_str().expect("name"));
            if out.insert((ptr.clone(), p.clone())) {
                Self::documented(spec, p, out);
            }
        }
    }
}

/// GET operations without path parameters whose success answer is JSON:
/// the path, and the pointer of the schema of the answer or (for a list)
/// of its items.
fn json_gets(spec: &Y) -> Vec<(String, Shape)> {
    let mut out = Vec::new();
    for (path, item) in spec["paths"].as_mapping().expect("paths") {
        let path = path.as_str().expect("path");
        let Some(ok) = item.get("get").and_then(|g| g["responses"].get("200")) else {
            continue;
        };
        if path.contains('{') {
            continue;
        }
        let ok = match str_of(ok, "$ref") {
            Some(r) => at(spec, r),
            None => ok,
        };
        let Some(schema) = ok["content"].get("application/json").map(|c| &c["schema"]) else {
            continue;
        };
        let shape = match (str_of(schema, "$ref"), str_of(&schema["items"], "$ref")) {
            (Some(r), _) => Shape::One(r.to_string()),
            (None, Some(r)) if str_of(schema, "type") == Some("array") => {
                Shape::List(r.to_string())
            }
            _ => panic!("GET {path}: give its schema a $ref (or its items one)"),
        };
        out.push((path.to_string(), shape));
    }
    out
}

enum Shape {
    One(String),
    List(String),
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_answers_match_the_documented_schemas() {
    let spec = spec();
    let gets = json_gets(&spec);
    let paths: Vec<&str> = gets.iter().map(|(p, _)| p.as_str()).collect();
    for must in [
        "/api/v1/me",
        "/api/v1/state",
        "/api/v1/map",
        "/api/v1/audit",
    ] {
        assert!(paths.contains(&must), "{must} not among {paths:?}");
    }

    let s = Server::start("openapi-schemas").await;
    let http = reqwest::Client::new();
    // An admin may read every GET, the audit trail included.
    let adm = login(&http, &s, "adm", pw("adm")).await;
    let mut seen = Seen::default();
    let mut documented = BTreeSet::new();
    for round in ["nobody driving", "a human driving"] {
        if round == "a human driving" {
            let r = http
                .post(s.url("/api/v1/control/take"))
                .header("Cookie", &adm)
                .send()
                .await
                .expect("take");
            assert_eq!(r.status(), 200, "take control");
        }
        for (path, shape) in &gets {
            let r = http
                .get(s.url(path))
                .header("Cookie", &adm)
                .send()
                .await
                .expect("request");
            assert_eq!(r.status(), 200, "GET {path} ({round})");
            let v: J = r.json().await.expect("json");
            match shape {
                Shape::One(ptr) => {
                    seen.check(&spec, ptr.clone(), &v, &format!("GET {path}"));
                    Seen::documented(&spec, ptr.clone(), &mut documented);
                }
                Shape::List(ptr) => {
                    let items = v
                        .as_array()
                        .unwrap_or_else(|| panic!("GET {path}: documented as a list, got {v}"));
                    for (i, item) in items.iter().enumerate() {
                        seen.check(&spec, ptr.clone(), item, &format!("GET {path}[{i}]"));
                    }
                    Seen::documented(&spec, ptr.clone(), &mut documented);
                }
            }
        }
    }
    s.stop().await;

    let mut never = Vec::new();
    let mut unexercised = BTreeSet::new();
    for (obj, prop) in &documented {
        if !seen.objects.contains(obj) {
            unexercised.insert(obj.clone());
        } else if !seen.properties.contains(prop) {
            never.push(prop.clone());
        }
    }
    for n in &never {
        seen.problems
            .insert(format!("{n}: documented but never in an answer"));
    }
    // Empty lists and null objects without robot, sensors or learner traffic.
    println!("not exercised (no instance in the answers): {unexercised:?}");
    assert!(
        seen.problems.is_empty(),
        "live answers and openapi.yaml disagree:\n{}",
        seen.problems.iter().cloned().collect::<Vec<_>>().join("\n")
    );
}
