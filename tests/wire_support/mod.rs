//! Shared helpers of the wire interop tests: the Python peers (via `scripts/py-peers`), socat pty
//! pairs, temporary directories, and a little independent quaternion math.

#![allow(dead_code, clippy::unwrap_used)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The peers' python (creating the venv once); panics with the reason if it cannot.
pub fn peer_python() -> PathBuf {
    // Once per test binary: tests run in parallel and must not create the venv concurrently.
    static PYTHON: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    PYTHON.get_or_init(make_peer_python).clone()
}

fn make_peer_python() -> PathBuf {
    let out = Command::new(root().join("scripts/py-peers"))
        .stderr(Stdio::inherit())
        .output()
        .expect("cannot run scripts/py-peers");
    assert!(
        out.status.success(),
        "scripts/py-peers failed ({}); run .ci/setup",
        out.status
    );
    let path = String::from_utf8(out.stdout).unwrap().trim().to_owned();
    assert!(
        Path::new(&path).exists(),
        "scripts/py-peers printed a missing path {path:?}"
    );
    PathBuf::from(path)
}

/// A fresh, unique directory under the system temp dir, removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> Self {
        let nanos = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap()
            .as_nanos();
        let p =
            std::env::temp_dir().join(format!("posestreamer-{tag}-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A running Python peer whose stdout lines arrive on a channel.
pub struct Peer {
    child: Child,
    lines: Receiver<String>,
}

impl Peer {
    /// Starts `tests/py/<script>` with `args`.
    pub fn start(script: &str, args: &[&str]) -> Self {
        let py = peer_python();
        let mut child = Command::new(py)
            .arg(root().join("tests/py").join(script))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("cannot start the Python peer");
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self { child, lines }
    }

    /// Waits for the peer's `READY [port]` line; returns what follows `READY`.
    pub fn ready(&self) -> String {
        let line = self
            .lines
            .recv_timeout(Duration::from_secs(60))
            .expect("the Python peer did not get ready (see its stderr)");
        let rest = line
            .strip_prefix("READY")
            .unwrap_or_else(|| panic!("peer said {line:?}"));
        rest.trim().to_owned()
    }

    /// Collects the JSON lines until `DONE`; returns (records, summary).
    pub fn finish(mut self) -> (Vec<serde_json::Value>, serde_json::Value) {
        let mut records = Vec::new();
        loop {
            let line = self
                .lines
                .recv_timeout(Duration::from_secs(60))
                .expect("the Python peer stopped without DONE");
            if let Some(summary) = line.strip_prefix("DONE ") {
                let _ = self.child.wait();
                return (records, serde_json::from_str(summary).unwrap());
            }
            records.push(serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line}")));
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A socat pseudo-terminal pair: bytes written to `a` come out of `b`.
pub struct PtyPair {
    child: Child,
    pub a: PathBuf,
    pub b: PathBuf,
}

/// Panics with the fix when socat is not installed (the serial tests must not pass silently).
pub fn require_socat() {
    let ok = Command::new("socat")
        .arg("-V")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "socat is missing: the serial interop tests need it; run .ci/setup (it installs socat)"
    );
}

impl PtyPair {
    /// Starts `socat pty,raw,echo=0,link=DIR/a pty,raw,echo=0,link=DIR/b` and waits for both links.
    pub fn start(dir: &Path) -> Self {
        Self::start_at(dir.join("a"), dir.join("b"))
    }

    /// The same with explicit link paths (to restart a pair in place).
    pub fn start_at(a: PathBuf, b: PathBuf) -> Self {
        require_socat();
        let child = Command::new("socat")
            .arg("-d")
            .arg("-d")
            .arg(format!("pty,raw,echo=0,link={}", a.display()))
            .arg(format!("pty,raw,echo=0,link={}", b.display()))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("cannot start socat");
        let t0 = Instant::now();
        while !(a.exists() && b.exists()) {
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "socat made no pty links"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        Self { child, a, b }
    }

    /// Kills socat (both pty ends go away) and waits until its links are gone.
    pub fn stop(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_file(&self.a);
        let _ = std::fs::remove_file(&self.b);
    }
}

impl Drop for PtyPair {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Hamilton product of quaternions w, x, y, z.
pub fn qmul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    let [aw, ax, ay, az] = a;
    let [bw, bx, by, bz] = b;
    [
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ]
}

/// Conjugate (inverse of a unit quaternion).
pub fn qconj(q: [f64; 4]) -> [f64; 4] {
    [q[0], -q[1], -q[2], -q[3]]
}

/// Rotates `v` by unit quaternion `q`: q · (0, v) · q*.
pub fn qrot(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let r = qmul(qmul(q, [0.0, v[0], v[1], v[2]]), qconj(q));
    [r[1], r[2], r[3]]
}

/// Unit quaternion of aerospace Euler angles (yaw about z, then pitch about y', then roll about x'').
pub fn q_from_rpy(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let qx = [(roll / 2.0).cos(), (roll / 2.0).sin(), 0.0, 0.0];
    let qy = [(pitch / 2.0).cos(), 0.0, (pitch / 2.0).sin(), 0.0];
    let qz = [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()];
    qmul(qmul(qz, qy), qx)
}

/// A JSON number (the peers write NaN as the string "nan").
pub fn num(v: &serde_json::Value) -> f64 {
    match v {
        serde_json::Value::String(s) if s == "nan" => f64::NAN,
        _ => v.as_f64().unwrap_or_else(|| panic!("not a number: {v}")),
    }
}

/// Asserts `|a − b| ≤ tol`, naming the field.
pub fn assert_close(what: &str, a: f64, b: f64, tol: f64) {
    assert!((a - b).abs() <= tol, "{what}: got {a}, want {b} (±{tol})");
}
