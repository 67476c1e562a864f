//! Another language joins the main job: `ward up` with its defaults listens
//! for Zenoh clients on `tcp/127.0.0.1:7447`, and the Python client of
//! `proto/README.md`, run exactly as written there (`eclipse-zenoh` and
//! `cbor2` from PyPI in a venv), reads the robot's telemetry and gets the
//! robot's ack for the command it sends. The same run checks that a normal
//! start and stop of `ward up` logs no warning and no error.

use std::io::Read;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The Rust side's zenoh release: the Python client is pinned to it.
const ZENOH_PY: &str = "eclipse-zenoh==1.10.2";

/// The first ```python block after the "A Python client" heading.
fn readme_client() -> String {
    let readme = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../proto/README.md");
    let text = std::fs::read_to_string(&readme).expect("proto/README.md");
    let section = &text[text.find("## A Python client").expect("client section")..];
    let start = section.find("```python\n").expect("python block") + "```python\n".len();
    let len = section[start..].find("```").expect("block end");
    section[start..start + len].to_string()
}

/// The child's exit status within `limit`, or None (and the child killed).
fn wait_or_kill(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(st) = child.try_wait().expect("child") {
            return Some(st);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            return None;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn the_readme_python_client_reads_telemetry_and_gets_an_ack_from_ward_up() {
    let python =
        ward_testkit::python_venv("zenoh-py-venv", &[ZENOH_PY, "cbor2"], "WARD_ZENOH_PYTHON")
            .unwrap_or_else(|e| {
                panic!("no Python with eclipse-zenoh (set WARD_ZENOH_PYTHON or allow PyPI): {e}")
            });
    let dir = std::env::temp_dir().join(format!("ward-pyclient-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("work dir");
    let script = dir.join("client.py");
    std::fs::write(&script, readme_client()).expect("write client");

    let stderr = std::fs::File::create(dir.join("ward-up.log")).expect("log file");
    let mut up = Command::new(env!("CARGO_BIN_EXE_ward"))
        .args(["up", "--no-dashboard", "--delay", "1"])
        .current_dir(&dir)
        .env_remove("RUST_LOG")
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .expect("start ward up");
    let deadline = Instant::now() + Duration::from_secs(30);
    while std::net::TcpStream::connect("127.0.0.1:7447").is_err() {
        if let Ok(Some(st)) = up.try_wait() {
            let log = std::fs::read_to_string(dir.join("ward-up.log")).unwrap_or_default();
            panic!("ward up exited ({st}) before listening on 7447:\n{log}");
        }
        assert!(
            Instant::now() < deadline,
            "ward up never listened on 127.0.0.1:7447"
        );
        std::thread::sleep(Duration::from_millis(100));
    }

    let mut client = Command::new(&python)
        .arg(&script)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the Python client");
    let status = wait_or_kill(&mut client, Duration::from_secs(60));
    let (mut out, mut err) = (String::new(), String::new());
    client
        .stdout
        .take()
        .expect("stdout")
        .read_to_string(&mut out)
        .expect("read");
    client
        .stderr
        .take()
        .expect("stderr")
        .read_to_string(&mut err)
        .expect("read");

    // Stop ward up as Ctrl-C would, and let it shut down cleanly.
    let _ = Command::new("kill")
        .args(["-INT", &up.id().to_string()])
        .status();
    let up_status = wait_or_kill(&mut up, Duration::from_secs(20));
    let log = std::fs::read_to_string(dir.join("ward-up.log")).expect("ward up log");

    println!("client:\n{out}");
    assert!(
        status.is_some_and(|s| s.success()),
        "the README client failed ({status:?}):\n{out}\n{err}\nward up log:\n{log}"
    );
    assert!(
        out.contains("telemetry: robot at ("),
        "no telemetry read:\n{out}"
    );
    assert!(
        out.contains("ack: applied at Ward clock"),
        "no ack applied:\n{out}"
    );
    assert!(
        up_status.is_some_and(|s| s.success()),
        "ward up did not stop cleanly on SIGINT within 20 s ({up_status:?}):\n{log}"
    );
    assert!(log.contains("stopped cleanly"), "ward up log:\n{log}");
    let bad: Vec<&str> = log
        .lines()
        .filter(|l| l.contains(" WARN ") || l.contains(" ERROR "))
        .collect();
    assert!(
        bad.is_empty(),
        "ward up logged at a normal start and stop:\n{}",
        bad.join("\n")
    );
    let _ = std::fs::remove_dir_all(&dir);
}
