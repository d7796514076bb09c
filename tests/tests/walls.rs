//! The walls of the design, enforced: the physics crate's dependency tree holds no transport,
//! CLI, progress, plotting or network crate, and its source touches no files, environment,
//! processes or clocks; the wire types and the GA stay free of them too.

use std::path::Path;
use std::process::Command;

fn normal_tree(package: &str) -> Vec<String> {
    normal_tree_with(package, &[])
}

/// The crates of `cargo tree -e normal -p <package> <extra>`, one name per line.
fn normal_tree_with(package: &str, extra: &[&str]) -> Vec<String> {
    let o = Command::new(env!("CARGO"))
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .args([
            "tree",
            "--offline",
            "-e",
            "normal",
            "--prefix",
            "none",
            "-p",
            package,
        ])
        .args(extra)
        .output()
        .expect("run cargo tree");
    assert!(
        o.status.success(),
        "cargo tree -p {package}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .collect()
}

const FORBIDDEN: &[&str] = &[
    "iceoryx2",
    "async-nats",
    "tokio",
    "clap",
    "indicatif",
    "plotters",
    "ctrlc",
];

fn assert_free(package: &str, forbidden: &[&str]) {
    let tree = normal_tree(package);
    assert!(
        tree.len() > 3,
        "{package}: suspiciously small tree {tree:?}"
    );
    for f in forbidden {
        assert!(
            !tree.iter().any(|c| c == f),
            "{package} depends on {f}: {tree:?}"
        );
    }
}

#[test]
fn the_physics_crate_depends_on_no_shell_crate() {
    assert_free("hmas-model", FORBIDDEN);
}

#[test]
fn the_ga_and_the_wire_types_depend_on_no_shell_crate() {
    assert_free("hmas-ga", FORBIDDEN);
    assert_free("hmas-proto", FORBIDDEN);
    // The GA sees no physics: it knows outcomes only through its `Scored` trait.
    assert!(!normal_tree("hmas-ga")
        .iter()
        .any(|c| c == "hmas-model" || c == "faer"));
}

/// The run configuration (shared by the executable and the Python module) holds no shell crate.
#[test]
fn the_run_configuration_depends_on_no_shell_crate() {
    assert_free("hmas-runconfig", FORBIDDEN);
    let tree = normal_tree("hmas-runconfig");
    for c in [
        "hmas-transport",
        "hmas-worker",
        "hmas-proto",
        "hmas-coordinator",
    ] {
        assert!(
            !tree.iter().any(|t| t == c),
            "hmas-runconfig depends on {c}"
        );
    }
}

/// The Python module (python/, a cargo project of its own) wraps the model and the run
/// configuration only: no transport, worker, CLI or process crate enters the wheel.
#[test]
fn the_python_module_holds_no_transport() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let o = Command::new(env!("CARGO"))
        .current_dir(&root)
        .args([
            "tree",
            "--manifest-path",
            "python/Cargo.toml",
            "--locked",
            "-e",
            "normal",
            "--prefix",
            "none",
        ])
        .output()
        .expect("run cargo tree");
    assert!(
        o.status.success(),
        "cargo tree --manifest-path python/Cargo.toml: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let tree: Vec<String> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .collect();
    assert!(
        tree.iter().any(|c| c == "hmas-model") && tree.iter().any(|c| c == "pyo3"),
        "{tree:?}"
    );
    for f in FORBIDDEN.iter().chain(&[
        "hmas-transport",
        "hmas-worker",
        "hmas-proto",
        "hmas-coordinator",
    ]) {
        assert!(
            !tree.iter().any(|c| c == f),
            "the Python module depends on {f}"
        );
    }
}

/// `name version` of every package of a Cargo.lock.
fn locked(path: &Path) -> Vec<(String, String)> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut out = Vec::new();
    let mut name = None;
    for l in text.lines() {
        if let Some(n) = l.strip_prefix("name = ") {
            name = Some(n.trim_matches('"').to_owned());
        } else if let (Some(v), Some(n)) = (l.strip_prefix("version = "), name.take()) {
            out.push((n, v.trim_matches('"').to_owned()));
        }
    }
    out
}

/// The Python module has a Cargo.lock of its own: every crate it shares with the workspace is
/// locked at a version the workspace uses, so that the module computes with the same code as
/// `hmas evaluate` (update it with `cargo update --manifest-path python/Cargo.toml -p NAME
/// --precise VERSION`).
#[test]
fn the_python_module_locks_the_workspace_versions() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let ws = locked(&root.join("Cargo.lock"));
    let py = locked(&root.join("python/Cargo.lock"));
    assert!(py.iter().any(|(n, _)| n == "faer"), "{py:?}");
    for (n, v) in &py {
        let theirs: Vec<&String> = ws.iter().filter(|(m, _)| m == n).map(|(_, w)| w).collect();
        assert!(
            theirs.is_empty() || theirs.contains(&v),
            "python/Cargo.lock has {n} {v}, the workspace {theirs:?}: cargo update \
             --manifest-path python/Cargo.toml -p {n} --precise {}",
            theirs[0]
        );
    }
}

/// Each transport owns its dependencies: without its feature, its crates are not built.
#[test]
fn transports_bring_their_own_dependencies() {
    let tree = normal_tree_with(
        "hmas-transport",
        &["--no-default-features", "--features", "ipc"],
    );
    assert!(tree.iter().any(|c| c == "iceoryx2"), "{tree:?}");
    assert!(
        !tree.iter().any(|c| c == "async-nats" || c == "tokio"),
        "{tree:?}"
    );
}

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn the_physics_source_touches_no_files_environment_processes_or_clocks() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../model/src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    assert!(files.len() > 10);
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        for bad in [
            "std::fs",
            "std::env",
            "std::process",
            "Instant",
            "SystemTime",
            "std::net",
        ] {
            assert!(!text.contains(bad), "{} uses {bad}", f.display());
        }
    }
}
