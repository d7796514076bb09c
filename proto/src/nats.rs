//! Subjects, messages and connection settings of remote workers over NATS.
//!
//! A run is addressed by a subject prefix `<p>` (default [`DEFAULT_SUBJECT`]; give concurrent runs
//! on one NATS server distinct prefixes):
//!
//! | subject                 | direction              | payload                                   |
//! |-------------------------|------------------------|-------------------------------------------|
//! | `<p>.register`          | worker → coordinator   | request [`Register`] → reply [`Registered`] (JSON) |
//! | `<p>.heartbeat`         | worker → coordinator   | request [`Heartbeat`] → reply [`HeartbeatAck`] (JSON) |
//! | `<p>.stop`              | coordinator → workers  | [`Stop`] (JSON), the run is over          |
//! | the worker's own inbox  | coordinator → worker   | [`Candidate`] (bincode), reply to `<p>.result.<run>` |
//! | `<p>.result.<run>`      | worker → coordinator   | [`Outcome`] (bincode)                     |
//!
//! The worker subscribes to its inbox *before* it registers, so no candidate can arrive at a
//! subject nobody listens to. The handshake is the local pool's ([`crate::check_peer`]): same
//! protocol version, same model hash. A worker without a config of its own receives the
//! coordinator's TOML in [`Registered`] and checks that it hashes to the announced value.

use std::path::PathBuf;
use std::time::Duration;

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
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Heartbeat {
    pub run_id: u64,
    pub worker_id: u32,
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

/// How a process authenticates to the NATS server, shared by `hmas run` and `hmas-worker`.
///
/// Secrets come from the environment (never the command line, where `ps` shows them) or from
/// files. Connecting without any credential is refused unless `--nats-no-auth` is given.
#[derive(Clone, Default, clap::Args)]
pub struct NatsAuth {
    /// NATS user name (with HMAS_NATS_PASSWORD).
    #[arg(long = "nats-user", env = "HMAS_NATS_USER", value_name = "USER")]
    pub user: Option<String>,
    /// NATS password (environment only).
    #[arg(long = "nats-password", env = "HMAS_NATS_PASSWORD", hide = true)]
    pub password: Option<String>,
    /// NATS token (environment only).
    #[arg(long = "nats-token", env = "HMAS_NATS_TOKEN", hide = true)]
    pub token: Option<String>,
    /// File holding an nkey seed (SU...).
    #[arg(long = "nats-nkey", env = "HMAS_NATS_NKEY", value_name = "FILE")]
    pub nkey_file: Option<PathBuf>,
    /// NATS credentials file (JWT + nkey seed, as written by `nsc`).
    #[arg(long = "nats-creds", env = "HMAS_NATS_CREDS", value_name = "FILE")]
    pub creds_file: Option<PathBuf>,
    /// CA certificate (PEM) to verify the server; implies TLS.
    #[arg(long = "nats-tls-ca", env = "HMAS_NATS_TLS_CA", value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// Client certificate (PEM) for mutual TLS, with --nats-tls-key.
    #[arg(
        long = "nats-tls-cert",
        env = "HMAS_NATS_TLS_CERT",
        value_name = "FILE"
    )]
    pub tls_cert: Option<PathBuf>,
    #[arg(long = "nats-tls-key", env = "HMAS_NATS_TLS_KEY", value_name = "FILE")]
    pub tls_key: Option<PathBuf>,
    /// Require TLS even without a CA file (system roots).
    #[arg(long = "nats-tls", env = "HMAS_NATS_TLS")]
    pub require_tls: bool,
    /// Connect without credentials. Only for a NATS server that is itself closed to others.
    #[arg(long = "nats-no-auth")]
    pub no_auth: bool,
}

impl core::fmt::Debug for NatsAuth {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("NatsAuth")
            .field("method", &self.method())
            .field("tls", &self.tls())
            .finish()
    }
}

impl NatsAuth {
    /// The credential in use, for logs (never the secret itself).
    pub fn method(&self) -> String {
        if self.creds_file.is_some() {
            "credentials file".into()
        } else if self.nkey_file.is_some() {
            "nkey".into()
        } else if let Some(u) = &self.user {
            format!("user {u}")
        } else if self.token.is_some() {
            "token".into()
        } else if self.no_auth {
            "none (--nats-no-auth)".into()
        } else {
            "none".into()
        }
    }

    fn tls(&self) -> bool {
        self.require_tls || self.tls_ca.is_some() || self.tls_cert.is_some()
    }

    /// Options for `async_nats`. `url_has_user` tells whether the URL itself carries
    /// `user:password@`, which also counts as a credential.
    pub fn connect_options(
        &self,
        name: &str,
        url_has_user: bool,
    ) -> Result<async_nats::ConnectOptions, String> {
        let mut o = async_nats::ConnectOptions::new()
            .name(name)
            .connection_timeout(Duration::from_secs(5))
            // Our own timeouts govern work; requests (register, heartbeat) time out quickly.
            .request_timeout(Some(Duration::from_secs(2)));
        let mut methods = 0;
        if let Some(path) = &self.creds_file {
            let text = std::fs::read_to_string(path)
                .map_err(|e| format!("cannot read NATS credentials {}: {e}", path.display()))?;
            o = o
                .credentials(&text)
                .map_err(|e| format!("invalid NATS credentials {}: {e}", path.display()))?;
            methods += 1;
        }
        if let Some(path) = &self.nkey_file {
            let seed = std::fs::read_to_string(path)
                .map_err(|e| format!("cannot read nkey seed {}: {e}", path.display()))?;
            o = o.nkey(seed.trim().to_owned());
            methods += 1;
        }
        match (&self.user, &self.password) {
            (Some(u), Some(p)) => {
                o = o.user_and_password(u.clone(), p.clone());
                methods += 1;
            }
            (Some(u), None) => {
                return Err(format!(
                    "NATS user {u} without a password: set HMAS_NATS_PASSWORD"
                ))
            }
            (None, Some(_)) => {
                return Err("HMAS_NATS_PASSWORD without a user: set HMAS_NATS_USER".into())
            }
            (None, None) => {}
        }
        if let Some(t) = &self.token {
            o = o.token(t.clone());
            methods += 1;
        }
        if url_has_user {
            methods += 1;
        }
        if methods > 1 {
            return Err(format!(
                "more than one NATS credential given ({}): keep exactly one",
                self.method()
            ));
        }
        if methods == 0 && !self.no_auth {
            return Err(
                "no NATS credentials: set HMAS_NATS_USER and HMAS_NATS_PASSWORD, \
                 HMAS_NATS_TOKEN, --nats-nkey FILE or --nats-creds FILE (or pass --nats-no-auth \
                 for a server without authentication)"
                    .into(),
            );
        }
        if let Some(ca) = &self.tls_ca {
            o = o.add_root_certificates(ca.clone());
        }
        match (&self.tls_cert, &self.tls_key) {
            (Some(c), Some(k)) => o = o.add_client_certificate(c.clone(), k.clone()),
            (None, None) => {}
            _ => return Err("--nats-tls-cert and --nats-tls-key go together".into()),
        }
        if self.tls() {
            o = o.require_tls(true);
        }
        Ok(o)
    }
}

/// Server errors that the client library reports only as events (a denied subscribe or publish
/// is not an error of the call): they arrive on the returned channel, so a process with the
/// wrong role fails loudly instead of waiting forever.
pub fn server_errors(
    o: async_nats::ConnectOptions,
) -> (
    async_nats::ConnectOptions,
    tokio::sync::mpsc::UnboundedReceiver<String>,
) {
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    let o = o.event_callback(move |event| {
        let tx = tx.clone();
        async move {
            if let async_nats::Event::ServerError(e) = event {
                let _ = tx.send(e.to_string());
            }
        }
    });
    (o, rx)
}

/// What a server error means for an operator: `Err` (fatal) for a denied subject, which this
/// process will never be allowed, `Ok` with a message to log for anything else.
pub fn classify_server_error(e: &str, role: &str) -> Result<String, String> {
    if e.to_ascii_lowercase().contains("permissions violation") {
        Err(format!(
            "the NATS server denied a subject to this {role}: {e}; use the {role}'s credentials \
             and a subject prefix that the server's permissions allow (deploy/nats/nats-server.conf)"
        ))
    } else {
        Ok(format!("NATS server error: {e}"))
    }
}

/// Whether a NATS URL (or comma-separated list) carries `user[:password]@`.
pub fn url_has_user(url: &str) -> bool {
    url.split(',').any(|u| {
        let rest = u.split_once("://").map_or(u, |(_, r)| r);
        let authority = rest.split('/').next().unwrap_or("");
        authority.contains('@')
    })
}

/// The URL with any password replaced by `***`, for logs.
pub fn redact_url(url: &str) -> String {
    url.split(',')
        .map(|u| {
            let (scheme, rest) = u.split_once("://").map_or(("", u), |(s, r)| (s, r));
            let out = match rest.split_once('@') {
                Some((cred, host)) if !cred.contains('/') => {
                    let user = cred.split(':').next().unwrap_or("");
                    format!("{user}:***@{host}")
                }
                _ => rest.to_owned(),
            };
            if scheme.is_empty() {
                out
            } else {
                format!("{scheme}://{out}")
            }
        })
        .collect::<Vec<_>>()
        .join(",")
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
        };
        assert_eq!(decode_candidate(&encode_candidate(&c)).unwrap(), c);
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
        };
        let b = encode_candidate(&c);
        assert!(decode_candidate(&b[..b.len() - 1]).is_err());
        let mut long = b.clone();
        long.push(0);
        assert!(decode_candidate(&long).unwrap_err().contains("trailing"));
        assert!(decode_json::<Register>(b"{", "register").is_err());
    }

    #[test]
    fn credentials_are_required_unless_waived() {
        let none = NatsAuth::default();
        let e = none.connect_options("t", false).unwrap_err();
        assert!(
            e.contains("no NATS credentials") && e.contains("--nats-no-auth"),
            "{e}"
        );
        assert!(none.connect_options("t", true).is_ok());
        let waived = NatsAuth {
            no_auth: true,
            ..NatsAuth::default()
        };
        assert!(waived.connect_options("t", false).is_ok());
        let half = NatsAuth {
            user: Some("u".into()),
            ..NatsAuth::default()
        };
        assert!(half
            .connect_options("t", false)
            .unwrap_err()
            .contains("HMAS_NATS_PASSWORD"));
        let two = NatsAuth {
            user: Some("u".into()),
            password: Some("p".into()),
            token: Some("t".into()),
            ..NatsAuth::default()
        };
        assert!(two
            .connect_options("t", false)
            .unwrap_err()
            .contains("more than one"));
        assert!(
            !format!("{two:?}").contains("\"p\""),
            "Debug never shows a secret"
        );
    }

    #[test]
    fn urls_are_redacted() {
        assert!(url_has_user("nats://u:secret@10.0.0.1:4222"));
        assert!(!url_has_user("nats://10.0.0.1:4222,nats://h2:4222"));
        assert_eq!(
            redact_url("nats://u:secret@h:4222,nats://h2"),
            "nats://u:***@h:4222,nats://h2"
        );
        assert_eq!(redact_url("localhost:4222"), "localhost:4222");
    }
}
