//! `--config FILE`: one TOML file of settings per node. Every flag of a
//! service subcommand is a key, named as the flag without its dashes
//! (`--http-listen 0.0.0.0:8080` ⇔ `http-listen = "0.0.0.0:8080"`). Keys at
//! the top apply to every subcommand that has the flag, so one file serves
//! every service of a node; a table named after a subcommand (`[router]`,
//! `[teleop-gateway]`) applies to it alone and wins over the top. Flags on
//! the command line and `WARD_*` variables win over the file.
//!
//! The file becomes command-line flags, inserted after the subcommand's
//! name where neither the flag nor its variable is given, so clap checks
//! every value as it checks a typed flag. A key no subcommand knows, a
//! table that names no subcommand, or a value of the wrong shape is an
//! error naming the file and the key.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::Path;

use clap::{ArgAction, Command};

/// The subcommands that read a config file: those that run a service, the
/// probe that checks them from the same node, and the operator's tools on
/// the dashboard's files (users, audit trail).
pub const SERVICE_COMMANDS: &[&str] = &[
    "up",
    "sim",
    "sensor-gateway",
    "teleop-gateway",
    "robot-agent",
    "learner",
    "router",
    "probe",
    "user",
    "audit",
];

/// Flags never read from a file: the file's own and clap's.
const NOT_FROM_FILE: &[&str] = &["config", "help", "version"];

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ConfigFileError {
    #[error("config {file}: {msg}")]
    Read { file: String, msg: String },
    #[error("config {file}: unknown key `{key}` (keys are the flags of {scope} without their dashes: {known})")]
    UnknownKey {
        file: String,
        key: String,
        scope: String,
        known: String,
    },
    #[error("config {file}: `{key}`: {msg}")]
    BadValue {
        file: String,
        key: String,
        msg: String,
    },
}

/// The flags (long names) of a subcommand that a file may set.
fn flags(sub: &Command) -> BTreeMap<String, &clap::Arg> {
    sub.get_arguments()
        .filter_map(|a| a.get_long().map(|l| (l.to_string(), a)))
        .filter(|(l, _)| !NOT_FROM_FILE.contains(&l.as_str()))
        .collect()
}

/// A TOML value as the text of a flag's value; arrays join with commas
/// (every repeatable flag splits on them).
fn flag_text(file: &str, key: &str, v: &toml::Value) -> Result<String, ConfigFileError> {
    let bad = |msg: &str| ConfigFileError::BadValue {
        file: file.into(),
        key: key.into(),
        msg: msg.into(),
    };
    Ok(match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(f) => f.to_string(),
        toml::Value::Boolean(b) => b.to_string(),
        toml::Value::Array(items) => items
            .iter()
            .map(|i| match i {
                toml::Value::Table(_) | toml::Value::Array(_) => {
                    Err(bad("a list may hold only strings and numbers"))
                }
                other => flag_text(file, key, other),
            })
            .collect::<Result<Vec<_>, _>>()?
            .join(","),
        toml::Value::Datetime(_) => return Err(bad("a date is not a setting")),
        toml::Value::Table(_) => return Err(bad("a table here is not a setting")),
    })
}

/// The command line `argv` with the settings of `file` for the subcommand it
/// runs inserted after that subcommand's name (module doc). `env_set` says
/// whether an environment variable is set (the process environment, or a
/// test's).
pub fn apply(
    cli: &Command,
    argv: &[OsString],
    file: &Path,
    env_set: impl Fn(&str) -> bool,
) -> Result<Vec<OsString>, ConfigFileError> {
    let fname = file.display().to_string();
    let text = std::fs::read_to_string(file).map_err(|e| ConfigFileError::Read {
        file: fname.clone(),
        msg: e.to_string(),
    })?;
    apply_text(cli, argv, &fname, &text, env_set)
}

/// [`apply`] on the file's text.
pub fn apply_text(
    cli: &Command,
    argv: &[OsString],
    fname: &str,
    text: &str,
    env_set: impl Fn(&str) -> bool,
) -> Result<Vec<OsString>, ConfigFileError> {
    let table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| ConfigFileError::Read {
            file: fname.into(),
            msg: e.message().to_string(),
        })?;
    let subs: BTreeMap<&str, &Command> = SERVICE_COMMANDS
        .iter()
        .filter_map(|n| cli.find_subcommand(n).map(|c| (*n, c)))
        .collect();
    let all_flags: BTreeMap<String, ()> = subs
        .values()
        .flat_map(|c| flags(c).into_keys())
        .map(|k| (k, ()))
        .collect();
    let known = |keys: &mut dyn Iterator<Item = String>| keys.collect::<Vec<_>>().join(", ");
    // Check the whole file, whichever subcommand runs: a typo in another
    // service's table is found on this node's first start, not its last.
    for (key, value) in &table {
        match (value, subs.get(key.as_str())) {
            (toml::Value::Table(t), Some(sub)) => {
                let own = flags(sub);
                for (k, v) in t {
                    if !own.contains_key(k) {
                        return Err(ConfigFileError::UnknownKey {
                            file: fname.into(),
                            key: format!("{key}.{k}"),
                            scope: format!("`ward {key}`"),
                            known: known(&mut own.keys().cloned()),
                        });
                    }
                    flag_text(fname, &format!("{key}.{k}"), v)?;
                }
            }
            (toml::Value::Table(_), None) => {
                return Err(ConfigFileError::UnknownKey {
                    file: fname.into(),
                    key: format!("[{key}]"),
                    scope: "a table: the subcommands".into(),
                    known: SERVICE_COMMANDS.join(", "),
                })
            }
            (v, _) => {
                if !all_flags.contains_key(key) {
                    return Err(ConfigFileError::UnknownKey {
                        file: fname.into(),
                        key: key.clone(),
                        scope: "the service subcommands".into(),
                        known: known(&mut all_flags.keys().cloned()),
                    });
                }
                flag_text(fname, key, v)?;
            }
        }
    }

    // The subcommand this command line runs: the first argument naming one.
    let Some((pos, name)) = argv.iter().enumerate().skip(1).find_map(|(i, a)| {
        let a = a.to_str()?;
        subs.contains_key(a).then_some((i, a.to_string()))
    }) else {
        return Err(ConfigFileError::Read {
            file: fname.into(),
            msg: format!(
                "only the service subcommands read a config file: {}",
                SERVICE_COMMANDS.join(", ")
            ),
        });
    };
    let sub = subs[name.as_str()];
    let own = flags(sub);
    let mut settings: BTreeMap<String, &toml::Value> = table
        .iter()
        .filter(|(k, v)| !v.is_table() && own.contains_key(k.as_str()))
        .map(|(k, v)| (k.clone(), v))
        .collect();
    if let Some(toml::Value::Table(t)) = table.get(&name) {
        settings.extend(t.iter().map(|(k, v)| (k.clone(), v)));
    }
    let given = |long: &str| {
        argv[pos + 1..].iter().any(|a| {
            a.to_str()
                .is_some_and(|a| a == format!("--{long}") || a.starts_with(&format!("--{long}=")))
        })
    };
    let mut inserted = Vec::new();
    for (key, value) in settings {
        let arg = own[&key];
        let by_env = arg.get_env().and_then(|e| e.to_str()).is_some_and(&env_set);
        if given(&key) || by_env {
            continue;
        }
        let text = flag_text(fname, &key, value)?;
        if value.as_array().is_some_and(|a| a.is_empty()) {
            continue; // an empty list: the flag's default, none
        }
        match arg.get_action() {
            ArgAction::SetTrue => match value {
                toml::Value::Boolean(true) => inserted.push(OsString::from(format!("--{key}"))),
                toml::Value::Boolean(false) => {}
                _ => {
                    return Err(ConfigFileError::BadValue {
                        file: fname.into(),
                        key,
                        msg: format!("a switch: true or false, not {text}"),
                    })
                }
            },
            _ => inserted.push(OsString::from(format!("--{key}={text}"))),
        }
    }
    let mut out = argv[..=pos].to_vec();
    out.extend(inserted);
    out.extend_from_slice(&argv[pos + 1..]);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Arg;

    fn cli() -> Command {
        let zenoh = |c: Command| {
            c.arg(
                Arg::new("listen")
                    .long("listen")
                    .env("T_LISTEN")
                    .value_delimiter(','),
            )
            .arg(Arg::new("mode").long("mode").env("T_MODE"))
        };
        Command::new("ward")
            .subcommand(zenoh(Command::new("router")))
            .subcommand(
                zenoh(Command::new("teleop-gateway"))
                    .arg(Arg::new("seed").long("seed").env("T_SEED"))
                    .arg(
                        Arg::new("no-dashboard")
                            .long("no-dashboard")
                            .action(ArgAction::SetTrue),
                    ),
            )
    }

    fn args(a: &[&str]) -> Vec<OsString> {
        a.iter().map(OsString::from).collect()
    }

    fn run(argv: &[&str], text: &str, env: &[&str]) -> Result<Vec<String>, ConfigFileError> {
        apply_text(&cli(), &args(argv), "node.toml", text, |e| env.contains(&e)).map(|v| {
            v.into_iter()
                .map(|s| s.into_string().expect("utf-8"))
                .collect()
        })
    }

    #[test]
    fn flags_and_variables_win_over_the_file_and_tables_over_the_top() {
        let file = "mode = \"client\"\nlisten = [\"tcp/a:1\", \"tcp/b:2\"]\nseed = 7\n\
                    [router]\nmode = \"router\"\n[teleop-gateway]\nno-dashboard = true\n";
        assert_eq!(
            run(&["ward", "router"], file, &[]).expect("router"),
            [
                "ward",
                "router",
                "--listen=tcp/a:1,tcp/b:2",
                "--mode=router"
            ]
        );
        assert_eq!(
            run(
                &["ward", "teleop-gateway", "--seed", "9"],
                file,
                &["T_MODE"]
            )
            .expect("gateway"),
            [
                "ward",
                "teleop-gateway",
                "--listen=tcp/a:1,tcp/b:2",
                "--no-dashboard",
                "--seed",
                "9"
            ]
        );
    }

    #[test]
    fn unknown_keys_tables_and_bad_shapes_are_errors_that_name_the_key() {
        let e = run(&["ward", "router"], "modde = \"x\"", &[]).unwrap_err();
        assert!(
            matches!(&e, ConfigFileError::UnknownKey { key, .. } if key == "modde"),
            "{e}"
        );
        // Known to another subcommand but not in its table: still an error.
        let e = run(&["ward", "router"], "[router]\nseed = 1", &[]).unwrap_err();
        assert!(e.to_string().contains("`router.seed`"), "{e}");
        let e = run(&["ward", "router"], "[routr]\nmode = \"x\"", &[]).unwrap_err();
        assert!(e.to_string().contains("`[routr]`"), "{e}");
        let e = run(&["ward", "teleop-gateway"], "no-dashboard = 1", &[]).unwrap_err();
        assert!(
            matches!(&e, ConfigFileError::BadValue { key, .. } if key == "no-dashboard"),
            "{e}"
        );
        let e = run(&["ward", "router"], "mode = \"a\"\nmode = \"b\"", &[]).unwrap_err();
        assert!(e.to_string().starts_with("config node.toml:"), "{e}");
        // A top-level key of another service is fine on this node.
        assert_eq!(
            run(&["ward", "router"], "seed = 3", &[]).expect("ok"),
            ["ward", "router"]
        );
    }
}
