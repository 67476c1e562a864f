//! `ward user` and `ward audit`: the operator's tools on the dashboard's
//! users file and audit trail.

use anyhow::Context;
use clap::{Args, Subcommand};

use crate::service_args::ConfigArg;

#[derive(Args)]
pub(crate) struct UserArgs {
    #[command(flatten)]
    pub(crate) config: ConfigArg,
    #[command(subcommand)]
    pub(crate) cmd: UserCmd,
    /// Dashboard users file.
    #[arg(
        long,
        env = "WARD_USERS_FILE",
        default_value = "ward-data/users.toml",
        global = true
    )]
    pub(crate) users_file: std::path::PathBuf,
}

#[derive(Subcommand)]
pub(crate) enum UserCmd {
    /// Add a user, or set a user's password and role.
    Add {
        name: String,
        /// viewer, operator, clinician (an operator who also sees patients'
        /// vitals) or admin.
        #[arg(long, default_value = "operator")]
        role: ward_teleop_gateway::control::Role,
        /// Read the password from this environment variable (otherwise: prompt, or one line of stdin).
        #[arg(long)]
        password_env: Option<String>,
        /// The password is one you give the user: the dashboard makes them
        /// choose their own at their first login.
        #[arg(long)]
        temporary: bool,
    },
    /// Remove a user (their sessions end).
    Remove { name: String },
    /// List users and roles.
    List,
}

#[derive(Args)]
pub(crate) struct AuditArgs {
    #[command(flatten)]
    pub(crate) config: ConfigArg,
    #[command(subcommand)]
    pub(crate) cmd: AuditCmd,
    /// Audit trail database (SQLite; may be in use by a running gateway).
    #[arg(
        long,
        env = "WARD_AUDIT_DB",
        default_value = "ward-data/audit.db",
        global = true
    )]
    pub(crate) audit_db: std::path::PathBuf,
}

#[derive(Subcommand)]
pub(crate) enum AuditCmd {
    /// One JSON line: per gateway run and key, rows, first/last sequence number,
    /// missing and doubled numbers, rows the robot's ack filled. Exit 1 if any
    /// stream has a gap or a double, or an ack in `--acks` has no row.
    Check {
        /// `ward probe watch` output (JSON lines): each robot ack of a command
        /// whose source starts with `teleop-gateway/` must have a row.
        #[arg(long)]
        acks: Option<std::path::PathBuf>,
    },
    /// One JSON line: checks the hash chain of the whole trail and says where
    /// any row was edited, deleted, inserted or moved, and where the trail
    /// starts (the genesis, or the seal of the last segment pruned). Exit 1 on
    /// any problem.
    Verify {
        /// A head `ID:HASH` recorded earlier (the gateway logs it at every seal
        /// and shows it in its state as `audit.head`): that row must still be
        /// there, unchanged; catches a cut tail or a rewritten trail.
        #[arg(long)]
        head: Option<String>,
    },
}

pub(crate) fn audit_cmd(a: AuditArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.audit_db.exists(),
        "no audit database at {}",
        a.audit_db.display()
    );
    match a.cmd {
        AuditCmd::Check { acks } => {
            let r = ward_teleop_gateway::audit::AuditReader::open(&a.audit_db, "")?;
            let streams = r.accounting()?;
            let mut complete = streams.iter().all(|s| s.complete());
            let mut out = serde_json::json!({"streams": streams});
            if let Some(path) = acks {
                let acked = gateway_acks(&path)?;
                let lost = r.acks_without_row(&acked)?;
                complete &= lost.is_empty();
                out["acks_checked"] = acked.len().into();
                out["acks_without_row"] = serde_json::to_value(&lost)?;
            }
            out["complete"] = complete.into();
            println!("{out}");
            if !complete {
                std::process::exit(1);
            }
        }
        AuditCmd::Verify { head } => {
            use ward_teleop_gateway::audit::chain::parse_head;
            let head = head
                .as_deref()
                .map(parse_head)
                .transpose()
                .map_err(|e| anyhow::anyhow!(e))?;
            let r = ward_teleop_gateway::audit::AuditReader::open(&a.audit_db, "")?;
            let v = r.verify(head)?;
            println!("{}", serde_json::to_string(&v)?);
            if !v.ok {
                std::process::exit(1);
            }
        }
    }
    Ok(())
}

/// The distinct (seq, issued_at_s) of the teleop gateway's commands the robot
/// acknowledged, from `ward probe watch` lines (`new_acks`); other lines are skipped.
pub(crate) fn gateway_acks(path: &std::path::Path) -> anyhow::Result<Vec<(u64, f64)>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
    let mut seen = std::collections::BTreeSet::new();
    for line in text.lines().filter(|l| l.starts_with('{')) {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        for a in v["new_acks"].as_array().into_iter().flatten() {
            let (Some(src), Some(seq), Some(at)) = (a[0].as_str(), a[1].as_u64(), a[2].as_f64())
            else {
                continue;
            };
            if src.starts_with("teleop-gateway/") {
                seen.insert((seq, at.to_bits()));
            }
        }
    }
    Ok(seen
        .into_iter()
        .map(|(s, b)| (s, f64::from_bits(b)))
        .collect())
}

pub(crate) fn read_password(env: &Option<String>) -> anyhow::Result<String> {
    if let Some(var) = env {
        return std::env::var(var)
            .with_context(|| format!("environment variable {var} is not set"));
    }
    if std::io::IsTerminal::is_terminal(&std::io::stdin()) {
        let a = rpassword::prompt_password("Password: ")?;
        let b = rpassword::prompt_password("Again: ")?;
        anyhow::ensure!(a == b, "the passwords differ");
        Ok(a)
    } else {
        let mut line = String::new();
        std::io::stdin().read_line(&mut line)?;
        Ok(line.trim_end_matches(['\r', '\n']).to_string())
    }
}

pub(crate) fn user_cmd(a: UserArgs) -> anyhow::Result<()> {
    use ward_teleop_gateway::users::Users;
    let path = &a.users_file;
    let mut users = Users::load(path)?;
    match a.cmd {
        UserCmd::Add {
            name,
            role,
            password_env,
            temporary,
        } => {
            let pw = read_password(&password_env)?;
            let new = users.upsert(&name, role, &pw)?;
            if temporary {
                users.require_change(&name);
            }
            users.save(path)?;
            println!(
                "{} user `{name}` ({role}) in {}{}",
                if new { "added" } else { "updated" },
                path.display(),
                if temporary {
                    "; they choose their own password at their first login"
                } else {
                    ""
                }
            );
        }
        UserCmd::Remove { name } => {
            anyhow::ensure!(
                users.remove(&name),
                "no user `{name}` in {}",
                path.display()
            );
            users.save(path)?;
            println!("removed user `{name}` from {}", path.display());
        }
        UserCmd::List => {
            println!("{:<24} {:<10} password", "user", "role");
            for u in &users.users {
                let pw = if u.must_change {
                    "to be changed"
                } else {
                    "set"
                };
                println!("{:<24} {:<10} {pw}", u.name, u.role.as_str());
            }
        }
    }
    Ok(())
}

#[derive(Subcommand)]
pub(crate) enum KeysCmd {
    /// Make an operator key pair: DIR/NAME.key (private, 0600) for the teleop
    /// gateway's --operator-key, and DIR/NAME.pub for the robots to trust.
    New {
        name: String,
        #[arg(long, default_value = "ward-data/keys")]
        dir: std::path::PathBuf,
    },
    /// Register an operator's public key (or the public half of a key file)
    /// with a robot: copies it to DIR/NAME.pub, the robot's
    /// --trusted-operator-keys folder (read at the robot agent's start).
    Trust {
        key_file: std::path::PathBuf,
        #[arg(long)]
        name: String,
        #[arg(long)]
        dir: std::path::PathBuf,
    },
    /// Print the id (public key, hex) of a key file, as seals name it.
    Show { key_file: std::path::PathBuf },
}

pub(crate) fn keys_cmd(c: KeysCmd) -> anyhow::Result<()> {
    match c {
        KeysCmd::New { name, dir } => {
            let (k, p, public) = ward::keys::write_new(&dir, &name)?;
            println!(
                "operator key {} (private, give it to the teleop gateway) and {} (public, `ward keys trust` it on each robot); id {}",
                k.display(),
                p.display(),
                public.id()
            );
        }
        KeysCmd::Trust {
            key_file,
            name,
            dir,
        } => {
            let (path, public) = ward::keys::trust(&key_file, &dir, &name)?;
            println!(
                "trusted {} as {} (restart the robot agent to take it in)",
                public.id(),
                path.display()
            );
        }
        KeysCmd::Show { key_file } => println!("{}", ward::keys::load_public(&key_file)?.id()),
    }
    Ok(())
}
