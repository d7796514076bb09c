//! Subjects, messages and encodings of remote workers over NATS (connections and credentials
//! belong to the NATS transport, `hmas_transport::nats`).
//!
//! A run is addressed by a subject prefix `<p>` (default [`DEFAULT_SUBJECT`]; give concurrent runs
//! on one NATS server distinct prefixes):
//!
//! | subject                 | direction              | payload                                   |
//! |-------------------------|------------------------|-------------------------------------------|
//! | `<p>.register`          | worker → coordinator   | request [`Register`] → reply [`Registered`] (JSON) |
//! | `<p>.heartbeat`         | worker → coordinator   | request [`Heartbeat`] → reply [`HeartbeatAck`] (JSON) |
//! | `<p>.stop`              | coordinator → workers  | [`Stop`] (JSON), the run is over          |
//! | the worker's work subject | coordinator → worker | [`Candidate`] (bincode), reply to `<p>.result.<run>.<secret>` |
//! | `<p>.result.<run>.<secret>` | worker → coordinator | [`Outcome`] (bincode)                   |
//!
//! `<secret>` is the worker's registration secret, sent only in its [`Registered`] reply: an
//! answer is credited to the worker whose secret its subject carries (never to the id the
//! outcome claims), and a heartbeat counts only with it. With one NATS user per worker host and
//! a private inbox prefix (deploy/nats/nats-server.conf), no worker can read another's work,
//! secret or replies, so none can answer in another's name.
//!
//! The worker subscribes to its inbox *before* it registers, so no candidate can arrive at a
//! subject nobody listens to. The handshake is the local pool's ([`crate::check_peer`]): same
//! protocol version, same model hash. A worker without a config of its own receives the
//! coordinator's TOML in [`Registered`] and checks that it hashes to the announced value.

use serde::{Deserialize, Serialize};

use crate::{Candidate, Outcome};

pub const DEFAULT_SUBJECT: &str = "hmas";

pub fn register_subject(prefix: &str) -> String {
    format!("{prefix}.register")
}
pub fn heartbeat_subject(prefix: &str) -> String {
    format!("{prefix}.heartbeat")
}
pub fn stop_subject(prefix: &str) -> String {
    format!("{prefix}.stop")
}
pub fn result_subject(prefix: &str, run_id: u64) -> String {
    format!("{prefix}.result.{run_id:016x}")
}
/// Where one worker's answers go: its registration secret appended to the run's result subject.
pub fn worker_result_subject(prefix: &str, run_id: u64, secret: &str) -> String {
    format!("{}.{secret}", result_subject(prefix, run_id))
}

/// Most evaluation threads one remote worker may announce (its share of the queue).
pub const MAX_WORKER_THREADS: u32 = 256;
/// Most remote workers one run accepts at a time.
pub const MAX_REMOTE_WORKERS: usize = 256;

/// A work subject a worker may ask for: `<prefix>.work.` then one or more tokens of letters,
/// digits, `_` and `-` (no wildcards, no other subject tree), at most 200 characters.
pub fn check_work_subject(prefix: &str, subject: &str) -> Result<(), String> {
    let head = format!("{prefix}.work.");
    let ok = subject.len() <= 200
        && subject.strip_prefix(&head).is_some_and(|rest| {
            !rest.is_empty()
                && rest.split('.').all(|t| {
                    !t.is_empty()
                        && t.chars()
                            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
                })
        });
    if ok {
        Ok(())
    } else {
        Err(format!(
            "work subject {subject:?} is not under {head}<token> (letters, digits, _ and -)"
        ))
    }
}
/// A worker's private work subject; `token` must be unique (the NATS client's nuid inbox).
pub fn work_subject(prefix: &str, token: &str) -> String {
    format!("{prefix}.work.{token}")
}

/// First message of a remote worker.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Register {
    pub protocol_version: u32,
    /// `None`: the worker has no config of its own and asks for the coordinator's.
    pub config_hash: Option<[u8; 32]>,
    /// Where the coordinator sends candidates (see [`work_subject`]).
    pub work_subject: String,
    /// Evaluation threads of the worker.
    pub threads: u32,
    pub host: String,
    pub pid: u32,
}

/// The coordinator's answer to [`Register`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Registered {
    pub accepted: bool,
    /// Why not, naming both sides (empty when accepted).
    pub reason: String,
    pub protocol_version: u32,
    pub config_hash: [u8; 32],
    pub run_id: u64,
    pub worker_id: u32,
    /// The coordinator's config (TOML) when the worker asked for it, else empty.
    pub config_toml: String,
    /// How often the worker must send a heartbeat.
    pub heartbeat_ms: u64,
    /// The worker's registration secret (see the module doc); empty when refused.
    #[serde(default)]
    pub secret: String,
}

/// A worker's sign of life; it counts only with the worker's registration secret.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Heartbeat {
    pub run_id: u64,
    pub worker_id: u32,
    #[serde(default)]
    pub secret: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct HeartbeatAck {
    /// `false`: the coordinator no longer counts this worker (declared lost or evicted as hung);
    /// the worker drops its queue and registers again.
    pub known: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stop {
    pub run_id: u64,
}

fn bincode_cfg() -> impl bincode::config::Config {
    bincode::config::standard()
        .with_little_endian()
        .with_fixed_int_encoding()
}

/// Candidates and outcomes travel as fixed-layout little-endian bincode: the f64 bits arrive
/// unchanged, which is what makes a remote result bit-identical to a local one.
pub fn encode_candidate(c: &Candidate) -> Vec<u8> {
    bincode::serde::encode_to_vec(c, bincode_cfg()).expect("a candidate always encodes")
}
pub fn decode_candidate(b: &[u8]) -> Result<Candidate, String> {
    decode(b, "candidate")
}
pub fn encode_outcome(o: &Outcome) -> Vec<u8> {
    bincode::serde::encode_to_vec(o, bincode_cfg()).expect("an outcome always encodes")
}
pub fn decode_outcome(b: &[u8]) -> Result<Outcome, String> {
    decode(b, "outcome")
}

fn decode<T: serde::de::DeserializeOwned>(b: &[u8], what: &str) -> Result<T, String> {
    match bincode::serde::decode_from_slice::<T, _>(b, bincode_cfg()) {
        Ok((v, n)) if n == b.len() => Ok(v),
        Ok((_, n)) => Err(format!("{what}: {} trailing bytes", b.len() - n)),
        Err(e) => Err(format!("{what}: {e}")),
    }
}

pub fn encode_json<T: Serialize>(v: &T) -> Vec<u8> {
    serde_json::to_vec(v).expect("handshake messages always encode")
}
pub fn decode_json<T: serde::de::DeserializeOwned>(b: &[u8], what: &str) -> Result<T, String> {
    serde_json::from_slice(b).map_err(|e| format!("malformed {what}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{N_OUTPUTS, N_WEIGHTS};

    #[test]
    fn candidate_and_outcome_round_trip_bit_exactly() {
        let c = Candidate {
            run_id: 0x0123_4567_89ab_cdef,
            generation: 7,
            index: 99,
            weights: core::array::from_fn(|i| 10f64.powf(i as f64 - 0.3) * (1.0 + 1e-16)),
            extra: [0.1 + 1e-17, f64::NAN],
        };
        let back = decode_candidate(&encode_candidate(&c)).unwrap();
        assert_eq!((back.weights, back.extra[0]), (c.weights, c.extra[0]));
        assert!(back.extra[1].is_nan());
        let mut o = Outcome::empty_for(&c);
        o.rms = core::array::from_fn(|i| (i as f64).sqrt() + f64::EPSILON);
        o.ratios[3] = f64::NAN;
        o.h = -0.0;
        o.eval_ns = u64::MAX;
        let back = decode_outcome(&encode_outcome(&o)).unwrap();
        assert_eq!(back.ratios[3].to_bits(), o.ratios[3].to_bits());
        assert_eq!(back.h.to_bits(), (-0.0f64).to_bits());
        assert_eq!(back.rms, o.rms);
        assert_eq!(N_WEIGHTS, c.weights.len());
        assert_eq!(N_OUTPUTS, back.rms.len());
    }

    #[test]
    fn truncated_or_padded_payloads_are_refused() {
        let c = Candidate {
            run_id: 1,
            generation: 2,
            index: 3,
            weights: [1.0; N_WEIGHTS],
            extra: [f64::NAN; crate::N_EXTRA],
        };
        let b = encode_candidate(&c);
        assert!(decode_candidate(&b[..b.len() - 1]).is_err());
        let mut long = b.clone();
        long.push(0);
        assert!(decode_candidate(&long).unwrap_err().contains("trailing"));
        assert!(decode_json::<Register>(b"{", "register").is_err());
    }

    #[test]
    fn work_subjects_stay_in_the_runs_tree() {
        assert!(check_work_subject("hmas", "hmas.work.abc123").is_ok());
        assert!(check_work_subject("hmas", "hmas.work.worker1.Xy_z-9").is_ok());
        for bad in [
            "evil.x",
            "hmas.work.",
            "hmas.work.>",
            "hmas.work.*",
            "hmas.work.a..b",
            "hmas.work.a b",
            "hmas.register",
            "other.work.a",
        ] {
            assert!(check_work_subject("hmas", bad).is_err(), "{bad}");
        }
    }
}
