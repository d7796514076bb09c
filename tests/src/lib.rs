//! Helpers for the integration tests that run the real binaries.

pub mod rogue;

use std::path::PathBuf;
use std::process::{Command, Output};

/// Path of a workspace binary built in the same profile as the running test
/// (`cargo test --workspace` builds the binaries of every package with integration tests).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target/<profile>/deps");
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} not found: build it with `cargo build --release --workspace --bins`",
        p.display()
    );
    p
}

/// Runs `hmas` with arguments.
pub fn hmas(args: &[&str]) -> Output {
    Command::new(bin("hmas"))
        .args(args)
        .output()
        .expect("run hmas")
}

/// `hmas run` of a small search in-process (`--workers 0`: the result is the same for any
/// worker count): `config` or the embedded defaults, into `out`.
pub fn small_run(
    config: Option<&std::path::Path>,
    out: &std::path::Path,
    population: usize,
    generations: usize,
) -> Output {
    let (pop, gens) = (population.to_string(), generations.to_string());
    let mut args = vec!["run", "--out", out.to_str().unwrap(), "--workers", "0"];
    if let Some(c) = config {
        args.extend(["--config", c.to_str().unwrap()]);
    }
    args.extend(["--population", &pop, "--generations", &gens]);
    hmas(&args)
}

/// A search that ended normally, its files written: exit 0 (a feasible best design) or 2 (the
/// best design is infeasible: a small test search often ends there).
pub fn finished(o: &Output) -> bool {
    matches!(o.status.code(), Some(0) | Some(2))
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A fresh temporary directory under the target directory.
pub fn temp_dir(tag: &str) -> PathBuf {
    let base = std::env::temp_dir().join(format!("hmas-test-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    std::fs::create_dir_all(&base).unwrap();
    base
}

/// The Python of the tests that need NumPy, SciPy, FMPy or python-control: `$HMAS_PYTHON`, else
/// the venv that `.ci/run` makes (`target/pyenv`), else `python3`; it must import `modules`, or
/// the test fails saying how to get them.
pub fn python(modules: &str) -> PathBuf {
    let py: PathBuf = if let Some(p) = std::env::var_os("HMAS_PYTHON") {
        p.into()
    } else {
        let venv =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/pyenv/bin/python");
        if venv.exists() {
            venv
        } else {
            "python3".into()
        }
    };
    let probe = Command::new(&py)
        .args(["-c", &format!("import {modules}")])
        .output();
    assert!(
        probe.as_ref().is_ok_and(|o| o.status.success()),
        "{} cannot import {modules}: make a venv with them (`python3 -m venv target/pyenv && \
         target/pyenv/bin/pip install fmpy numpy scipy control`, as .ci/run does) or set HMAS_PYTHON",
        py.display()
    );
    py
}
