//! The operators' files in deploy/ stay consistent with the code: the Kubernetes ConfigMap holds
//! exactly deploy/nats/nats-server.conf, and every flag the units and manifests pass exists.

use hmas_tests::bin;
use std::path::{Path, PathBuf};
use std::process::Command;

fn deploy() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy")
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(deploy().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

#[test]
fn configmap_embeds_the_nats_config() {
    let conf = read("nats/nats-server.conf");
    let indented: String = conf
        .lines()
        .map(|l| {
            if l.is_empty() {
                "\n".to_owned()
            } else {
                format!("    {l}\n")
            }
        })
        .collect();
    let cm = read("k8s/20-nats-config.yaml");
    let body = cm
        .split_once("  nats-server.conf: |\n")
        .expect("ConfigMap key nats-server.conf")
        .1;
    assert_eq!(
        body.replace("    \n", "\n"),
        indented,
        "deploy/k8s/20-nats-config.yaml is out of date: re-indent deploy/nats/nats-server.conf"
    );
}

fn help(sub: &str) -> String {
    let mut c = Command::new(bin("hmas"));
    c.arg(sub);
    let o = c.arg("--help").output().unwrap();
    assert!(o.status.success());
    String::from_utf8(o.stdout).unwrap()
}

/// Whether `help` documents exactly `flag` (not merely a longer flag that starts with it).
fn has_flag(help: &str, flag: &str) -> bool {
    help.split(|c: char| c.is_whitespace() || matches!(c, ',' | '=' | '[' | ']'))
        .any(|w| w == flag)
}

/// `--flag`s used in `text` after `program`.
fn flags_after(text: &str, program: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in text.lines().filter(|l| !l.trim_start().starts_with('#')) {
        let mut rest = line;
        while let Some(k) = rest.find(program) {
            rest = &rest[k + program.len()..];
            if rest.starts_with('-') {
                continue; // `hmas-worker` when looking for `hmas`
            }
            let seg = rest.split([';', '"', '\'']).next().unwrap_or("");
            out.extend(
                seg.split_whitespace()
                    .filter(|w| w.starts_with("--"))
                    .map(|w| w.trim_end_matches([',', ']']).to_owned()),
            );
        }
    }
    out
}

#[test]
fn units_and_manifests_use_existing_flags() {
    let worker_help = help("worker");
    let run_help = help("run");
    let resume_help = help("resume");
    let worker_files = ["systemd/hmas-worker.service"];
    for f in worker_files {
        let flags = flags_after(&read(f), "hmas worker");
        assert!(!flags.is_empty(), "{f}");
        for flag in flags {
            assert!(
                has_flag(&worker_help, &flag),
                "{f}: hmas worker has no {flag}"
            );
        }
    }
    // The worker Deployment passes its flags as container args.
    let k8s = read("k8s/40-workers.yaml");
    let args = k8s
        .lines()
        .find(|l| l.trim_start().starts_with("args:"))
        .expect("args");
    assert!(
        args.contains("[\"worker\""),
        "40-workers.yaml runs `hmas worker`: {args}"
    );
    for flag in args.split('"').filter(|w| w.starts_with("--")) {
        assert!(has_flag(&worker_help, flag), "40-workers.yaml: no {flag}");
    }
    for f in ["systemd/hmas-run@.service", "k8s/50-coordinator-job.yaml"] {
        let text = read(f);
        for (sub, h) in [("run", &run_help), ("resume", &resume_help)] {
            let flags = flags_after(&text, &format!("hmas {sub}"));
            assert!(!flags.is_empty(), "{f}: hmas {sub}");
            for flag in flags {
                assert!(has_flag(h, &flag), "{f}: hmas {sub} has no {flag}");
            }
        }
    }
}
