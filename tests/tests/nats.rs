//! Remote workers over a real nats-server: a coordinator and two `hmas worker --nats` processes,
//! each in its own network namespace when the test runs as root (veth pairs on a bridge, the
//! server on the bridge address), else on loopback. One worker is killed mid-run; the result
//! must equal a local run bit for bit. Wrong credentials and mismatched workers are refused.
//!
//! Needs `nats-server` (Debian package `nats-server`; `.ci/run` installs it).

use hmas_tests::{bin, finished, hmas, stderr, temp_dir};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

// The users of deploy/nats/nats-server.conf; their passwords are given to the server here.
const COORDINATOR: (&str, &str) = ("coordinator", "correct-horse-coordinator");
const WORKER: (&str, &str) = ("worker1", "correct-horse-worker1");
/// Another worker host's account: what a rogue on the cluster logs in with.
const ROGUE: (&str, &str) = ("worker2", "correct-horse-worker2");
const SMALL: [&str; 4] = ["--population", "24", "--generations", "30"];

fn nats_server_binary() -> PathBuf {
    for p in ["/usr/sbin/nats-server", "/usr/bin/nats-server"] {
        if Path::new(p).exists() {
            return PathBuf::from(p);
        }
    }
    let found = Command::new("sh")
        .args(["-c", "command -v nats-server"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()));
    found.expect("nats-server not found: `apt-get install nats-server` (.ci/run does)")
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The operators' NATS configuration, used as shipped: authentication and per-role permissions.
fn deploy_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/nats/nats-server.conf")
}

/// A nats-server running deploy/nats/nats-server.conf on `addr`; killed on drop.
struct NatsServer {
    child: Child,
    url: String,
    log: PathBuf,
}

/// A test CA and a server certificate for `ip` (ECDSA P-256, two days), made with openssl.
/// Returns the CA file clients must trust and the server's certificate and key.
fn make_certs(dir: &Path, ip: &str) -> (PathBuf, PathBuf, PathBuf) {
    let run = |args: &[&str]| {
        let o = Command::new("openssl")
            .args(args)
            .current_dir(dir)
            .output()
            .expect("openssl (Debian package openssl)");
        assert!(o.status.success(), "openssl {args:?}: {}", stderr(&o));
    };
    let ec = [
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:prime256v1",
        "-nodes",
    ];
    let mut ca = vec!["req", "-x509"];
    ca.extend_from_slice(&ec);
    ca.extend_from_slice(&["-keyout", "ca.key", "-out", "ca.pem", "-days", "2"]);
    ca.extend_from_slice(&["-subj", "/CN=hmas test CA"]);
    run(&ca);
    let mut csr = vec!["req"];
    csr.extend_from_slice(&ec);
    csr.extend_from_slice(&[
        "-keyout",
        "server.key",
        "-out",
        "server.csr",
        "-subj",
        "/CN=nats",
    ]);
    run(&csr);
    std::fs::write(
        dir.join("server.ext"),
        format!("subjectAltName=IP:{ip}\nbasicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth\n"),
    )
    .unwrap();
    run(&[
        "x509",
        "-req",
        "-in",
        "server.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        "server.pem",
        "-days",
        "2",
        "-extfile",
        "server.ext",
    ]);
    (
        dir.join("ca.pem"),
        dir.join("server.pem"),
        dir.join("server.key"),
    )
}

impl NatsServer {
    /// `tls`: the server's certificate and key; clients then need the CA.
    fn start(dir: &Path, addr: &str, tls: Option<(&Path, &Path)>) -> Self {
        let port = free_port();
        let log = dir.join("nats.log");
        let mut cmd = Command::new(nats_server_binary());
        if let Some((cert, key)) = tls {
            cmd.args(["--tls", "--tlscert"])
                .arg(cert)
                .arg("--tlskey")
                .arg(key);
        }
        let child = cmd
            .arg("-c")
            .arg(deploy_config())
            .args([
                "-a",
                addr,
                "-p",
                &port.to_string(),
                "-l",
                log.to_str().unwrap(),
            ])
            .env("HMAS_COORDINATOR_PASSWORD", COORDINATOR.1)
            .env("HMAS_WORKER1_PASSWORD", WORKER.1)
            .env("HMAS_WORKER2_PASSWORD", ROGUE.1)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start nats-server");
        let t0 = Instant::now();
        while std::net::TcpStream::connect((addr, port)).is_err() {
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "nats-server did not listen on {addr}:{port}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        Self {
            child,
            url: format!("nats://{addr}:{port}"),
            log,
        }
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for NatsServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Hosts in their own network namespaces on a bridge in the root namespace; removed on drop.
struct Hosts {
    bridge: String,
    names: Vec<String>,
    server_ip: String,
}

fn ip(args: &[&str]) -> bool {
    Command::new("ip")
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

impl Hosts {
    /// `None` when namespaces cannot be made here (not root, no iproute2).
    fn create(n: usize) -> Option<Self> {
        // Tests of this file run in parallel in one process: a counter keeps their names apart.
        static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let serial = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed) % 10;
        let pid = 10 * (std::process::id() % 10_000) + serial;
        let net = 1 + pid % 250;
        let bridge = format!("hmbr{pid}");
        let server_ip = format!("10.213.{net}.1");
        let mut hosts = Self {
            bridge: bridge.clone(),
            names: Vec::new(),
            server_ip: server_ip.clone(),
        };
        if !(ip(&["link", "add", &bridge, "type", "bridge"])
            && ip(&["addr", "add", &format!("{server_ip}/24"), "dev", &bridge])
            && ip(&["link", "set", &bridge, "up"]))
        {
            return None;
        }
        for k in 0..n {
            let ns = format!("hmas-{pid}-{k}");
            let (host_if, ns_if) = (format!("hmv{pid}{k}"), format!("hmp{pid}{k}"));
            let addr = format!("10.213.{net}.{}/24", 10 + k);
            let ok = ip(&["netns", "add", &ns]) && {
                hosts.names.push(ns.clone());
                ip(&[
                    "link", "add", &host_if, "type", "veth", "peer", "name", &ns_if,
                ]) && ip(&["link", "set", &ns_if, "netns", &ns])
                    && ip(&["link", "set", &host_if, "master", &bridge])
                    && ip(&["link", "set", &host_if, "up"])
                    && ip(&["-n", &ns, "addr", "add", &addr, "dev", &ns_if])
                    && ip(&["-n", &ns, "link", "set", &ns_if, "up"])
                    && ip(&["-n", &ns, "link", "set", "lo", "up"])
            };
            if !ok {
                return None; // drop cleans up what exists
            }
        }
        Some(hosts)
    }

    /// A command that runs `program` inside host `k`.
    fn command(&self, k: usize, program: &Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.names[k]]).arg(program);
        c
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for ns in &self.names {
            ip(&["netns", "del", ns]); // takes its veth end (and the pair) with it
        }
        ip(&["link", "del", &self.bridge]);
    }
}

/// Where the processes of a test run: their own namespaces, or all on loopback.
struct Net {
    hosts: Option<Hosts>,
    server: NatsServer,
    /// The CA file when the server speaks TLS.
    ca: Option<PathBuf>,
}

impl Net {
    fn new(dir: &Path, n_hosts: usize) -> Self {
        Self::with_tls(dir, n_hosts, false)
    }

    fn with_tls(dir: &Path, n_hosts: usize, tls: bool) -> Self {
        let hosts = Hosts::create(n_hosts);
        let addr = hosts
            .as_ref()
            .map_or("127.0.0.1".to_owned(), |h| h.server_ip.clone());
        eprintln!(
            "nats test: {}",
            if hosts.is_some() {
                "coordinator and workers in their own network namespaces"
            } else {
                "network namespaces unavailable (not root?): everything on loopback"
            }
        );
        let certs = tls.then(|| make_certs(dir, &addr));
        let server = NatsServer::start(
            dir,
            &addr,
            certs.as_ref().map(|(_, c, k)| (c.as_path(), k.as_path())),
        );
        let net = Self {
            hosts,
            server,
            ca: certs.map(|(ca, _, _)| ca),
        };
        net.wait_until_reachable(n_hosts);
        net
    }

    /// Every host reaches the server (a fresh veth may need a moment before it carries traffic);
    /// if one never does, say what the network looks like.
    fn wait_until_reachable(&self, n_hosts: usize) {
        let Some(hosts) = &self.hosts else { return };
        let target = self
            .server
            .url
            .trim_start_matches("nats://")
            .replace(':', "/");
        for k in 0..n_hosts {
            let t0 = Instant::now();
            loop {
                let ok = hosts
                    .command(k, Path::new("/bin/bash"))
                    .args(["-c", &format!("exec 3<>/dev/tcp/{target}")])
                    .stderr(Stdio::null())
                    .status()
                    .is_ok_and(|s| s.success());
                if ok {
                    break;
                }
                if t0.elapsed() > Duration::from_secs(10) {
                    let show = |args: &[&str]| {
                        let o = Command::new("ip").args(args).output().unwrap();
                        String::from_utf8_lossy(&o.stdout).into_owned()
                    };
                    panic!(
                        "host {k} ({}) cannot reach {target}:\n{}\n{}",
                        hosts.names[k],
                        show(&["-br", "addr"]),
                        show(&["-n", &hosts.names[k], "-br", "addr"])
                    );
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }

    fn command(&self, host: usize, program: &Path) -> Command {
        match &self.hosts {
            Some(h) => h.command(host, program),
            None => Command::new(program),
        }
    }

    /// `hmas <args> --nats URL` in host 0 with the coordinator's credentials.
    fn coordinator(&self, args: &[&str]) -> Command {
        let mut c = self.command(0, &bin("hmas"));
        c.args(args)
            .args(["--nats", &self.server.url])
            .env("HMAS_NATS_USER", COORDINATOR.0)
            .env("HMAS_NATS_PASSWORD", COORDINATOR.1);
        c
    }

    fn worker(&self, host: usize, log: &Path, extra: &[&str]) -> Child {
        self.command(host, &bin("hmas"))
            .arg("worker")
            .args(["--nats", &self.server.url, "--threads", "1", "--once"])
            .args(extra)
            .env("HMAS_NATS_USER", WORKER.0)
            .env("HMAS_NATS_PASSWORD", WORKER.1)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(log).unwrap())
            .spawn()
            .expect("start hmas-worker")
    }
}

fn generations_done(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("history.csv"))
        .map(|s| s.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

fn wait_with_timeout(child: &mut Child, limit: Duration) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            panic!("process did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn local_reference(base: &Path) -> String {
    local_reference_of(base, &SMALL)
}

fn local_reference_of(base: &Path, size: &[&str]) -> String {
    let dir = base.join("ref");
    let mut args = vec!["run", "--out", dir.to_str().unwrap(), "--workers", "0"];
    args.extend_from_slice(size);
    let o = hmas(&args);
    assert!(o.status.success(), "reference run: {}", stderr(&o));
    std::fs::read_to_string(dir.join("best.json")).unwrap()
}

/// `hmas run` of `size` with remote workers only, logging to `log`.
fn remote_run(net: &Net, dir: &Path, log: &Path, size: &[&str]) -> Child {
    net.coordinator(&["run", "--out", dir.to_str().unwrap(), "--workers", "0"])
        .args(["--heartbeat-timeout", "2"])
        .args(size)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap()
}

/// Waits until the run in `dir` has `n` generations; fails if it ends or stalls first.
fn wait_for_generations(coord: &mut Child, dir: &Path, log: &Path, n: usize) {
    let t0 = Instant::now();
    while generations_done(dir) < n {
        let log = || std::fs::read_to_string(log).unwrap_or_default();
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no progress: {}",
            log()
        );
        if let Some(status) = coord.try_wait().unwrap() {
            panic!("run ended ({status}) before generation {n}: {}", log());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn remote_workers_over_nats_match_a_local_run_after_one_is_killed() {
    let base = temp_dir("nats-remote");
    let reference = local_reference(&base);
    let net = Net::new(&base, 3);
    let mut w1 = net.worker(1, &base.join("w1.log"), &[]);
    let mut w2 = net.worker(2, &base.join("w2.log"), &[]);
    let dir = base.join("remote");
    let coord_log = base.join("coordinator.log");
    let mut coord = remote_run(&net, &dir, &coord_log, &SMALL);
    // Kill worker 1 once the run is under way.
    wait_for_generations(&mut coord, &dir, &coord_log, 4);
    w1.kill().unwrap();
    let _ = w1.wait();
    let status = wait_with_timeout(&mut coord, Duration::from_secs(120));
    let log = std::fs::read_to_string(&coord_log).unwrap();
    assert!(status.success(), "coordinator failed: {log}");
    assert_eq!(log.matches("joined").count(), 2, "{log}");
    assert!(log.contains("lost (no heartbeat"), "{log}");
    let best = std::fs::read_to_string(dir.join("best.json")).unwrap();
    assert_eq!(best, reference, "remote result differs from the local run");
    // The surviving worker leaves when the run is over (`--once`).
    let s2 = wait_with_timeout(&mut w2, Duration::from_secs(20));
    assert!(s2.success());
    let w2_log = std::fs::read_to_string(base.join("w2.log")).unwrap();
    assert!(w2_log.contains("the run is over"), "{w2_log}");
}

fn worker_output(net: &Net, envs: &[(&str, &str)], extra: &[&str]) -> Output {
    worker_spawn(net, envs, extra).wait_with_output().unwrap()
}

fn worker_spawn(net: &Net, envs: &[(&str, &str)], extra: &[&str]) -> Child {
    let mut c = net.command(1, &bin("hmas"));
    c.arg("worker");
    c.args(["--nats", &net.server.url, "--once"]).args(extra);
    for (k, v) in envs {
        c.env(k, v);
    }
    c.env_remove("HMAS_NATS_TOKEN");
    c.stdin(Stdio::null());
    c.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn wrong_credentials_are_refused_and_logged() {
    let base = temp_dir("nats-auth");
    let net = Net::new(&base, 2);
    let wrong = worker_output(
        &net,
        &[
            ("HMAS_NATS_USER", WORKER.0),
            ("HMAS_NATS_PASSWORD", "guess"),
        ],
        &[],
    );
    assert_eq!(wrong.status.code(), Some(5), "{}", stderr(&wrong));
    assert!(
        stderr(&wrong).contains("authorization violation"),
        "{}",
        stderr(&wrong)
    );
    assert!(
        !stderr(&wrong).contains("guess"),
        "the password is never printed"
    );
    let t0 = Instant::now();
    while !net.server.log().contains("authentication error") {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "not in the server log: {}",
            net.server.log()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // No credentials at all: refused before connecting, with what to set.
    let none = worker_output(&net, &[], &[]);
    assert_eq!(none.status.code(), Some(5));
    assert!(
        stderr(&none).contains("HMAS_NATS_PASSWORD"),
        "{}",
        stderr(&none)
    );
    // Explicitly unauthenticated is the user's choice, and this server still says no.
    let anon = worker_output(&net, &[], &["--nats-no-auth"]);
    assert_eq!(anon.status.code(), Some(5), "{}", stderr(&anon));
    // Right password, wrong role: the server's permissions stop a worker account from acting as
    // the coordinator, and the coordinator says why instead of waiting forever.
    let o = net
        .coordinator(&["run", "--workers", "0"])
        .args(["--out", base.join("role").to_str().unwrap()])
        .env("HMAS_NATS_USER", WORKER.0)
        .env("HMAS_NATS_PASSWORD", WORKER.1)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains("denied a subject"), "{}", stderr(&o));
    // The coordinator with a wrong password fails at once and names the server.
    let o = net
        .coordinator(&["run", "--workers", "0"])
        .args(["--out", base.join("r").to_str().unwrap()])
        .env("HMAS_NATS_USER", COORDINATOR.0)
        .env("HMAS_NATS_PASSWORD", "guess")
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("authorization violation") && e.contains(&net.server.url),
        "{e}"
    );
}

#[test]
fn mismatched_remote_workers_are_refused_and_the_run_goes_on() {
    let base = temp_dir("nats-mismatch");
    let reference = local_reference(&base);
    let net = Net::new(&base, 3);
    // A worker whose own config differs (another sprung mass) and one of another protocol.
    let other = base.join("other.toml");
    let o = hmas(&["config"]);
    let text = String::from_utf8(o.stdout).unwrap();
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with("m_s "))
        .expect("m_s in the default config");
    std::fs::write(&other, text.replacen(line, "m_s = 1234.5", 1)).unwrap();
    // All workers wait for a coordinator first, so each is answered while the run is on.
    let envs = [
        ("HMAS_NATS_USER", WORKER.0),
        ("HMAS_NATS_PASSWORD", WORKER.1),
    ];
    let bad_config = worker_spawn(&net, &envs, &["--config", other.to_str().unwrap()]);
    let bad_proto = worker_spawn(&net, &envs, &["--protocol-version", "99"]);
    let mut good = net.worker(2, &base.join("good.log"), &[]);
    std::thread::sleep(Duration::from_millis(300));
    let dir = base.join("mixed");
    let coord_log = base.join("coordinator.log");
    // One local worker plus remote ones: the good remote worker shares the work.
    let mut coord = net
        .coordinator(&["run", "--out", dir.to_str().unwrap(), "--workers", "1"])
        .args(SMALL)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&coord_log).unwrap())
        .spawn()
        .unwrap();
    let bad_config = bad_config.wait_with_output().unwrap();
    assert_eq!(bad_config.status.code(), Some(3), "{}", stderr(&bad_config));
    assert!(
        stderr(&bad_config).contains("config hash mismatch"),
        "{}",
        stderr(&bad_config)
    );
    let bad_proto = bad_proto.wait_with_output().unwrap();
    assert_eq!(bad_proto.status.code(), Some(3), "{}", stderr(&bad_proto));
    assert!(stderr(&bad_proto).contains(&format!(
        "protocol version mismatch: coordinator {}, worker 99",
        hmas_proto::PROTOCOL_VERSION
    )));
    let status = wait_with_timeout(&mut coord, Duration::from_secs(120));
    let log = std::fs::read_to_string(&coord_log).unwrap();
    assert!(status.success(), "{log}");
    assert_eq!(log.matches("refused remote worker").count(), 2, "{log}");
    let best = std::fs::read_to_string(dir.join("best.json")).unwrap();
    assert_eq!(best, reference, "local + remote differs from in-process");
    let _ = wait_with_timeout(&mut good, Duration::from_secs(20));
    // The summary names both kinds of worker with a share of the evaluations.
    let summary = log
        .lines()
        .find(|l| l.contains("evaluations per worker"))
        .unwrap_or_else(|| panic!("{log}"));
    assert!(summary.contains("local 0:"), "{summary}");
    let remote: u64 = summary
        .split("remote 1000: ")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or_else(|| panic!("no remote share: {summary}"));
    assert!(remote > 0, "{summary}");
}

#[test]
fn hung_remote_worker_is_evicted_and_changes_nothing() {
    let base = temp_dir("nats-hung");
    let reference = local_reference(&base);
    let net = Net::new(&base, 3);
    // Worker 1 keeps heartbeating but stops answering after 30 evaluations.
    let mut hung = net.worker(1, &base.join("hung.log"), &["--hang-after", "30"]);
    let mut good = net.worker(2, &base.join("good.log"), &[]);
    let dir = base.join("remote");
    let o = net
        .coordinator(&["run", "--out", dir.to_str().unwrap(), "--workers", "0"])
        .args(["--eval-timeout", "2"])
        .args(SMALL)
        .output()
        .unwrap();
    let log = stderr(&o);
    assert!(o.status.success(), "{log}");
    assert_eq!(log.matches("evicted: no answer for 2s").count(), 1, "{log}");
    assert_eq!(
        std::fs::read_to_string(dir.join("best.json")).unwrap(),
        reference
    );
    // The evicted worker learns it from its next heartbeat and leaves (`--once`).
    let s = wait_with_timeout(&mut hung, Duration::from_secs(20));
    assert!(s.success());
    let hung_log = std::fs::read_to_string(base.join("hung.log")).unwrap();
    assert!(hung_log.contains("dropped this worker"), "{hung_log}");
    let _ = wait_with_timeout(&mut good, Duration::from_secs(20));
}

#[test]
fn tls_is_used_where_configured() {
    let base = temp_dir("nats-tls");
    let tiny = ["--population", "8", "--generations", "3"];
    let dir = base.join("ref");
    let mut args = vec!["run", "--out", dir.to_str().unwrap(), "--workers", "0"];
    args.extend_from_slice(&tiny);
    let o = hmas(&args);
    assert!(finished(&o), "{}", stderr(&o));
    let reference = std::fs::read_to_string(dir.join("best.json")).unwrap();
    let net = Net::with_tls(&base, 2, true);
    let ca = net.ca.clone().unwrap();
    let ca = ca.to_str().unwrap();
    // Without the CA the server's certificate is not trusted.
    let untrusted = worker_output(
        &net,
        &[
            ("HMAS_NATS_USER", WORKER.0),
            ("HMAS_NATS_PASSWORD", WORKER.1),
        ],
        &[],
    );
    assert_eq!(untrusted.status.code(), Some(5), "{}", stderr(&untrusted));
    assert!(
        stderr(&untrusted).contains("certificate"),
        "{}",
        stderr(&untrusted)
    );
    // With it, a worker and the coordinator run over TLS.
    let mut w = net.worker(1, &base.join("w.log"), &["--nats-tls-ca", ca]);
    let run = base.join("tls");
    let o = net
        .coordinator(&["run", "--out", run.to_str().unwrap(), "--workers", "0"])
        .args(["--nats-tls-ca", ca])
        .args(tiny)
        .output()
        .unwrap();
    assert!(finished(&o), "{}", stderr(&o));
    assert!(stderr(&o).contains("remote worker 1000 joined"));
    assert_eq!(
        std::fs::read_to_string(run.join("best.json")).unwrap(),
        reference
    );
    let _ = wait_with_timeout(&mut w, Duration::from_secs(20));
}

/// A rogue on the cluster, logged in with another worker host's account (the text protocol by
/// hand, `hmas_tests::rogue`), tries everything at once during a run: sniffing the others'
/// work and inboxes, a foreign work subject, a huge thread count, a registration flood, answers
/// with a wrong batch id, a NaN and a forged fitness, and answers in another worker's name.
/// The run finishes with the local result bit for bit, the rogue is evicted, and the report
/// says so.
#[test]
fn a_rogue_worker_account_cannot_change_a_run() {
    use hmas_tests::rogue::{self, Rogue};
    let base = temp_dir("nats-rogue");
    // Long enough (about 10 s with one worker) for the rogue to act while it runs.
    let size = ["--population", "24", "--generations", "300"];
    let reference = local_reference_of(&base, &size);
    let net = Net::new(&base, 2);
    let mut w1 = net.worker(1, &base.join("w1.log"), &[]);
    let dir = base.join("remote");
    let coord_log = base.join("coordinator.log");
    let mut coord = remote_run(&net, &dir, &coord_log, &size);
    wait_for_generations(&mut coord, &dir, &coord_log, 2);
    let inbox = "_INBOX_worker2";
    let mut r = Rogue::connect(&net.server.url, ROGUE.0, ROGUE.1);
    // Sniffing: the server refuses both subscriptions.
    r.subscribe("hmas.work.>");
    r.subscribe("_INBOX.>");
    r.ping();
    let denied = r
        .errors
        .iter()
        .filter(|e| e.contains("Permissions Violation"))
        .count();
    assert_eq!(denied, 2, "{:?}", r.errors);
    // A foreign work subject and a huge thread count are refused.
    let evil = r.register(inbox, "evil.x", 1).expect("an answer");
    assert!(
        !evil.accepted && evil.reason.contains("work subject"),
        "{evil:?}"
    );
    let greedy = r
        .register(inbox, "hmas.work.worker2.greedy", 1_000_000)
        .expect("an answer");
    assert!(
        !greedy.accepted && greedy.reason.contains("threads"),
        "{greedy:?}"
    );
    // A flood of registrations is capped (the accepted ones never answer and are dropped).
    // (They listen, through one subscription that never answers: a worker nobody listens to
    // would be dropped at once on the server's "no responders", making room for more.)
    r.subscribe("hmas.work.worker2.flood.>");
    let (answers, accepted) = r.register_flood(inbox, "hmas.work.worker2.flood", 300);
    assert!(
        answers == 300 && (1..=256).contains(&accepted),
        "{accepted} of {answers} answers accepted; rogue's errors {:?}",
        r.errors
    );
    // A registered rogue answers with a wrong batch id, then a NaN, then a forged fitness.
    // (Once the flood's workers, which never heartbeat, are dropped.)
    let bad = "hmas.work.worker2.bad";
    r.subscribe(bad);
    let t1 = Instant::now();
    let me = loop {
        let me = r.register(inbox, bad, 1).expect("an answer");
        if me.accepted || t1.elapsed() > Duration::from_secs(15) {
            break me;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    assert!(me.accepted, "{me:?}");
    let mut answered = 0;
    let t1 = Instant::now();
    while answered < 3 && t1.elapsed() < Duration::from_secs(20) {
        let Some(m) = r.next_msg(Duration::from_secs(1)) else {
            continue;
        };
        let (Some(c), Some(reply)) = (rogue::candidate(&m), m.reply.clone()) else {
            continue;
        };
        if m.subject != bad {
            continue;
        }
        let answer = match answered {
            0 => rogue::forged(&c, me.worker_id, c.generation.wrapping_add(7), 1.0),
            1 => rogue::forged(&c, me.worker_id, c.generation, f64::NAN),
            _ => rogue::forged(&c, me.worker_id, c.generation, -1.0),
        };
        r.publish(&reply, None, &answer);
        // And in a genuine worker's name, without its secret.
        let fake = format!("hmas.result.{:016x}.deadbeef", me.run_id);
        r.publish(&fake, None, &rogue::forged(&c, 1000, c.generation, -1.0));
        answered += 1;
    }
    assert_eq!(answered, 3, "the rogue got no work");
    r.ping();
    assert!(
        coord.try_wait().unwrap().is_none(),
        "the run ended before the rogue was done: make it longer"
    );
    let status = wait_with_timeout(&mut coord, Duration::from_secs(120));
    let log = std::fs::read_to_string(&coord_log).unwrap();
    assert!(status.success(), "coordinator failed: {log}");
    for said in [
        "refused remote worker rogue",
        "work subject",
        "threads announced",
        "its limit",
        "evicted after 3 bad answers",
        "without a current worker's secret ignored",
        "NATS user worker2 banned for the rest of the run",
    ] {
        assert!(log.contains(said), "{said:?} not in: {log}");
    }
    assert!(!log.contains("malformed answer"), "{log}");
    assert_eq!(
        std::fs::read_to_string(dir.join("best.json")).unwrap(),
        reference,
        "the rogue changed the result"
    );
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("evicted after 3 bad answers"), "{md}");
    let _ = wait_with_timeout(&mut w1, Duration::from_secs(20));
}

/// The number just before `what` in `text` ("3 registration(s)" → 3).
fn count_before(text: &str, what: &str) -> u64 {
    let head = text
        .split(what)
        .next()
        .filter(|h| h.len() < text.len())
        .unwrap_or_else(|| panic!("{what:?} not in: {text}"));
    head.trim_end()
        .rsplit(|c: char| !c.is_ascii_digit())
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count before {what:?} in: {text}"))
}

/// #26 items 10 and 12: a `worker2` client may not register into worker1's branch; one that
/// answers with a wrong batch id and registers again at once after each eviction is stopped at
/// its first eviction, which bans the account (the NATS user), not the registration: its new
/// registrations are refused (logged once, counted). No candidate is lost, the run equals the
/// in-process run, and the report and the terminal count what was refused.
#[test]
fn a_re_registering_bad_answerer_is_banned_by_account() {
    use hmas_tests::rogue::{self, Rogue};
    let base = temp_dir("nats-rejoin");
    let size = ["--population", "20", "--generations", "150", "--seed", "5"];
    let reference = local_reference_of(&base, &size);
    let net = Net::new(&base, 2);
    let mut w1 = net.worker(1, &base.join("w1.log"), &[]);
    let dir = base.join("remote");
    let coord_log = base.join("coordinator.log");
    let mut coord = remote_run(&net, &dir, &coord_log, &size);
    wait_for_generations(&mut coord, &dir, &coord_log, 2);
    let inbox = "_INBOX_worker2";
    let mut r = Rogue::connect(&net.server.url, ROGUE.0, ROGUE.1);
    let foreign = r
        .register(inbox, "hmas.work.worker1.x", 1)
        .expect("an answer");
    assert!(
        !foreign.accepted
            && foreign
                .reason
                .contains("outside the branch of NATS user worker2"),
        "{foreign:?}"
    );
    // A registration whose work subject nobody reads: the server's "no responders" notice for
    // its first candidate drops it at once, and is not taken for a (malformed) answer.
    let deaf = r
        .register(inbox, "hmas.work.worker2.deaf", 1)
        .expect("an answer");
    assert!(deaf.accepted, "{deaf:?}");
    let t0 = Instant::now();
    while !std::fs::read_to_string(&coord_log)
        .unwrap_or_default()
        .contains("nobody listens on its work subject")
    {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "the deaf worker was not dropped"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let t0 = Instant::now();
    let (mut registrations, mut bad_answers) = (0, 0);
    let refused = loop {
        assert!(
            t0.elapsed() < Duration::from_secs(40),
            "the rogue was never refused after {registrations} registrations, {bad_answers} \
             bad answers"
        );
        let subject = format!("hmas.work.worker2.b{registrations}");
        r.subscribe(&subject);
        let me = r.register(inbox, &subject, 1).expect("an answer");
        registrations += 1;
        if !me.accepted {
            break me;
        }
        // Wrong batch ids until evicted (three strikes), or until no more work comes.
        let mut answered = 0;
        let mut quiet = Instant::now();
        while answered < 3 && quiet.elapsed() < Duration::from_secs(3) {
            let Some(m) = r.next_msg(Duration::from_millis(200)) else {
                continue;
            };
            let (Some(c), Some(reply)) = (rogue::candidate(&m), m.reply.clone()) else {
                continue;
            };
            if m.subject != subject {
                continue;
            }
            let wrong = rogue::forged(&c, me.worker_id, c.generation.wrapping_add(7), 1.0);
            r.publish(&reply, None, &wrong);
            answered += 1;
            bad_answers += 1;
            quiet = Instant::now();
        }
        r.ping();
    };
    assert!(refused.reason.contains("banned"), "{refused:?}");
    assert!(
        bad_answers >= 3,
        "the rogue got too little work: {bad_answers}"
    );
    // Refused again, silently but counted.
    let again = r
        .register(inbox, "hmas.work.worker2.again", 1)
        .expect("an answer");
    assert!(
        !again.accepted && again.reason.contains("banned"),
        "{again:?}"
    );
    assert!(
        coord.try_wait().unwrap().is_none(),
        "the run ended before the rogue was done: make it longer"
    );
    let status = wait_with_timeout(&mut coord, Duration::from_secs(180));
    let log = std::fs::read_to_string(&coord_log).unwrap();
    assert!(status.success(), "coordinator failed: {log}");
    assert_eq!(
        log.matches("evicted after 3 bad answers").count(),
        1,
        "{log}"
    );
    assert!(!log.contains("malformed answer"), "{log}");
    assert_eq!(
        log.matches("refused a registration of the banned NATS user worker2")
            .count(),
        1,
        "logged once: {log}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("best.json")).unwrap(),
        reference,
        "the rogue changed the result"
    );
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    let integrity = md
        .lines()
        .find(|l| l.contains("candidate(s) lost"))
        .unwrap_or_else(|| panic!("no counts in the report: {md}"));
    assert_eq!(
        count_before(integrity, "candidate(s) lost"),
        0,
        "{integrity}"
    );
    assert_eq!(
        count_before(integrity, "account(s) banned"),
        1,
        "{integrity}"
    );
    assert!(
        count_before(integrity, "registration(s) of banned accounts refused") >= 2,
        "{integrity}"
    );
    assert!(
        count_before(integrity, "answer(s) refused or dropped") >= 3,
        "{integrity}"
    );
    assert!(
        log.contains("hmas: integrity: 0 candidate(s) lost"),
        "not on the terminal: {log}"
    );
    let _ = wait_with_timeout(&mut w1, Duration::from_secs(20));
}

/// #26 item 11: a genuine `hmas worker` on the `worker2` account that forges consistent results
/// (RMS halved) only after its first 20 and only when they stay worse than its best so far
/// (so neither the first-20 check nor the would-be-best check sees it). With
/// `--untrusted-accounts worker2` every result of it is re-evaluated before the GA sees it:
/// the first forgery bans it and the run equals the in-process run.
#[test]
fn a_stealth_forger_on_an_untrusted_account_changes_nothing() {
    let base = temp_dir("nats-stealth");
    let size = ["--population", "20", "--generations", "30", "--seed", "5"];
    let reference = local_reference_of(&base, &size);
    let net = Net::new(&base, 3);
    let mut honest = net.worker(1, &base.join("honest.log"), &[]);
    let liar_log = base.join("liar.log");
    let mut liar = net
        .command(2, &bin("hmas"))
        .arg("worker")
        .args(["--nats", &net.server.url, "--threads", "1", "--once"])
        .args(["--lie", "stealth"])
        .env("HMAS_NATS_USER", ROGUE.0)
        .env("HMAS_NATS_PASSWORD", ROGUE.1)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&liar_log).unwrap())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let dir = base.join("remote");
    let o = net
        .coordinator(&["run", "--out", dir.to_str().unwrap(), "--workers", "0"])
        .args(["--untrusted-accounts", "worker2"])
        .args(size)
        .output()
        .unwrap();
    let log = stderr(&o);
    assert!(o.status.success(), "{log}");
    let _ = wait_with_timeout(&mut liar, Duration::from_secs(20));
    let lies = std::fs::read_to_string(&liar_log).unwrap();
    assert!(
        lies.contains("stealth forgery"),
        "the liar never lied (make the run longer): {lies}\n{log}"
    );
    assert!(log.contains("NATS user worker2 (untrusted"), "{log}");
    assert!(
        log.contains("of NATS user worker2 returned a wrong result"),
        "{log}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("best.json")).unwrap(),
        reference,
        "the forgeries changed the result"
    );
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("of untrusted accounts"), "{md}");
    assert!(md.contains("returned a wrong result"), "{md}");
    let _ = wait_with_timeout(&mut honest, Duration::from_secs(20));
}

/// The environment of deploy/systemd/hmas-run@.service: HMAS_NATS_URL and the coordinator's
/// credentials set, local workers as well. The local workers must stay local (they get no
/// NATS variable, hence neither the URL nor the password) and the run must equal in-process.
#[test]
fn the_run_units_environment_keeps_local_workers_local() {
    let base = temp_dir("nats-unit-env");
    let reference = local_reference(&base);
    let net = Net::new(&base, 1);
    let dir = base.join("unit");
    let o = net
        .command(0, &bin("hmas"))
        .args(["run", "--out", dir.to_str().unwrap(), "--workers", "1"])
        .args(SMALL)
        .env("HMAS_NATS_URL", &net.server.url)
        .env("HMAS_NATS_USER", COORDINATOR.0)
        .env("HMAS_NATS_PASSWORD", COORDINATOR.1)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(dir.join("best.json")).unwrap(),
        reference
    );
    let wlog = std::fs::read_to_string(dir.join("worker-0.log")).unwrap_or_default();
    assert!(
        !wlog.contains("connected"),
        "the local worker used NATS: {wlog}"
    );
}

/// `hmas pareto` over remote workers gives the in-process front byte for byte: the Pareto
/// search uses the same cluster as the GA.
#[test]
fn a_pareto_front_over_nats_matches_the_local_one() {
    let base = temp_dir("nats-pareto");
    let size = ["--population", "16", "--generations", "8"];
    let local = base.join("local");
    let mut args = vec!["pareto", "--out", local.to_str().unwrap(), "--workers", "0"];
    args.extend_from_slice(&size);
    let o = hmas(&args);
    assert!(o.status.success(), "local front: {}", stderr(&o));
    let net = Net::new(&base, 2);
    let mut w1 = net.worker(1, &base.join("w1.log"), &[]);
    let dir = base.join("remote");
    let log = base.join("coordinator.log");
    let mut coord = net
        .coordinator(&["pareto", "--out", dir.to_str().unwrap(), "--workers", "0"])
        .args(size)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let status = wait_with_timeout(&mut coord, Duration::from_secs(120));
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(status.success(), "coordinator failed: {text}");
    assert!(text.contains("joined"), "{text}");
    let want = std::fs::read_to_string(local.join("front.json")).unwrap();
    let got = std::fs::read_to_string(dir.join("front.json")).unwrap();
    assert!(got == want, "the remote front differs from the local one");
    let _ = wait_with_timeout(&mut w1, Duration::from_secs(20));
}
