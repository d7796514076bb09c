//! Wire types and the handshake of hmas.
//!
//! * [`Candidate`], [`Outcome`]: one weight set to evaluate and its result.
//! * [`Hello`], [`Welcome`], [`check_hello`]: the handshake a worker must pass before it gets work.
//! * [`nats`]: subjects, messages and encodings of remote workers over NATS.
//!
//! All payload types are `#[repr(C)]`, fixed-size and self-contained (no pointers), which is what
//! iceoryx2's `ZeroCopySend` requires (derived with the `iceoryx2` feature, which only the
//! iceoryx2 transport turns on). The work types carry the protocol version in their iceoryx2
//! type name, so a worker built with another layout cannot even open the work services. No maths
//! and no I/O here: the conversion from the evaluator's outcome lives in
//! `hmas_transport::wire`, connections and credentials in the transports.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::*;

pub mod nats;

/// Bump whenever any type of this crate changes layout or meaning.
pub const PROTOCOL_VERSION: u32 = 5;

/// Number of weights per candidate (`hmas_ga::N_WEIGHTS`).
pub const N_WEIGHTS: usize = 15;
/// Slots for design variables beyond the weights (`hmas_ga::MAX_EXTRA`: the filter's knobs).
pub const N_EXTRA: usize = 2;
/// Number of RMS / ratio entries per outcome (`hmas_model::config::N_OUT`).
pub const N_OUTPUTS: usize = 11;
/// Number of actuator forces per outcome (`hmas_model::model::N_U`).
pub const N_FORCES: usize = 4;
/// Number of ISO 2631-1 comfort values per outcome (`hmas_model::config::N_COMFORT`).
pub const N_COMFORT: usize = 4;
/// Capacity of the human readable refusal reason of a [`Welcome`].
pub const REASON_LEN: usize = 256;

/// `Outcome::status` values. 0..=2 are the evaluator's own `hmas_model::evaluator::Status` codes.
pub mod status {
    /// Evaluation succeeded.
    pub const OK: u32 = 0;
    /// The Riccati solve returned no checked stabilising solution.
    pub const CARE_FAILED: u32 = 1;
    /// The closed-loop response could not be computed.
    pub const RESPONSE_FAILED: u32 = 2;
    /// Synthesised by the coordinator: every attempt to evaluate the candidate killed or hung its
    /// worker. Never produced by an evaluator.
    pub const WORKER_LOST: u32 = 100;
}

/// One weight set to evaluate (coordinator -> worker request).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hmas::proto::Candidate.v4")
)]
pub struct Candidate {
    pub run_id: u64,
    pub generation: u32,
    pub index: u32,
    pub weights: [f64; N_WEIGHTS],
    /// The values of the run's tuned design variables beyond the weights, in the order of
    /// `[sensing] tune`; NaN in the slots the run does not tune.
    pub extra: [f64; N_EXTRA],
}

/// Result of one evaluation (worker -> coordinator response).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hmas::proto::Outcome.v4")
)]
pub struct Outcome {
    pub run_id: u64,
    pub generation: u32,
    pub index: u32,
    /// One of [`status`].
    pub status: u32,
    /// Id of the worker slot that evaluated it (`u32::MAX` for [`status::WORKER_LOST`]).
    pub worker_id: u32,
    /// 1 when all constraints hold, else 0.
    pub feasible: u32,
    /// Explicit padding (always 0), so the layout has no hidden holes.
    pub reserved: u32,
    pub rms: [f64; N_OUTPUTS],
    pub ratios: [f64; N_OUTPUTS],
    pub force_rms: [f64; N_FORCES],
    pub comfort: [f64; N_COMFORT],
    pub comfort_ratios: [f64; N_COMFORT],
    pub force_peak: [f64; N_FORCES],
    /// NaN unless the run's actuator limits need them.
    pub force_rate_rms: [f64; N_FORCES],
    pub power_pos: [f64; N_FORCES],
    /// The multiloop disk margin α (the smallest over the conditions); NaN unless the run's
    /// fitness asks for a margin.
    pub margin: f64,
    pub h: f64,
    pub violation: f64,
    pub fitness: f64,
    /// Wall time of the evaluation inside the worker.
    pub eval_ns: u64,
}

impl Outcome {
    /// An outcome with every numeric field zeroed and status OK, identity copied from `c`.
    pub fn empty_for(c: &Candidate) -> Self {
        Self {
            run_id: c.run_id,
            generation: c.generation,
            index: c.index,
            status: status::OK,
            worker_id: 0,
            feasible: 0,
            reserved: 0,
            rms: [0.0; N_OUTPUTS],
            ratios: [0.0; N_OUTPUTS],
            force_rms: [0.0; N_FORCES],
            comfort: [0.0; N_COMFORT],
            comfort_ratios: [0.0; N_COMFORT],
            force_peak: [0.0; N_FORCES],
            force_rate_rms: [0.0; N_FORCES],
            power_pos: [0.0; N_FORCES],
            margin: 0.0,
            h: 0.0,
            violation: 0.0,
            fitness: 0.0,
            eval_ns: 0,
        }
    }

    /// Outcome the coordinator reports when a candidate exhausted its attempts.
    pub fn worker_lost(run_id: u64, generation: u32, index: u32) -> Self {
        Self {
            run_id,
            generation,
            index,
            status: status::WORKER_LOST,
            worker_id: u32::MAX,
            feasible: 0,
            reserved: 0,
            rms: [f64::NAN; N_OUTPUTS],
            ratios: [f64::NAN; N_OUTPUTS],
            force_rms: [f64::NAN; N_FORCES],
            comfort: [f64::NAN; N_COMFORT],
            comfort_ratios: [f64::NAN; N_COMFORT],
            force_peak: [f64::NAN; N_FORCES],
            force_rate_rms: [f64::NAN; N_FORCES],
            power_pos: [f64::NAN; N_FORCES],
            margin: f64::NAN,
            h: f64::NAN,
            violation: f64::INFINITY,
            fitness: f64::NAN,
            eval_ns: 0,
        }
    }
}

/// First message of a worker (worker -> coordinator request on the hello service).
///
/// `Hello` and `Welcome` must never change layout (their type names are unversioned): they are
/// what lets two different protocol versions talk long enough to refuse each other cleanly.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hmas::proto::Hello")
)]
pub struct Hello {
    pub protocol_version: u32,
    pub config_hash: [u8; 32],
    pub worker_id: u32,
    pub pid: u32,
}

impl Hello {
    /// Hello for this process with the current [`PROTOCOL_VERSION`].
    pub fn new(config_hash: [u8; 32], worker_id: u32) -> Self {
        Self {
            protocol_version: PROTOCOL_VERSION,
            config_hash,
            worker_id,
            pid: std::process::id(),
        }
    }
}

/// Answer to [`Hello`]. It carries the coordinator's own version and hash so that the worker can
/// print both sides of a mismatch, plus a NUL-padded UTF-8 reason.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hmas::proto::Welcome")
)]
pub struct Welcome {
    pub accepted: u32,
    pub protocol_version: u32,
    pub config_hash: [u8; 32],
    pub run_id: u64,
    pub reason: [u8; REASON_LEN],
}

impl Welcome {
    pub fn new(
        accepted: bool,
        protocol_version: u32,
        config_hash: [u8; 32],
        run_id: u64,
        reason: &str,
    ) -> Self {
        let mut buf = [0u8; REASON_LEN];
        // truncate on a char boundary
        let mut end = reason.len().min(REASON_LEN);
        while !reason.is_char_boundary(end) {
            end -= 1;
        }
        buf[..end].copy_from_slice(&reason.as_bytes()[..end]);
        Self {
            accepted: u32::from(accepted),
            protocol_version,
            config_hash,
            run_id,
            reason: buf,
        }
    }

    pub fn is_accepted(&self) -> bool {
        self.accepted != 0
    }

    pub fn reason_str(&self) -> String {
        let end = self
            .reason
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(REASON_LEN);
        String::from_utf8_lossy(&self.reason[..end]).into_owned()
    }
}

/// Lower-case hex of a hash, for messages.
pub fn hex(bytes: &[u8]) -> String {
    use std::fmt::Write;
    bytes
        .iter()
        .fold(String::with_capacity(bytes.len() * 2), |mut s, b| {
            let _ = write!(s, "{b:02x}");
            s
        })
}

/// Parse a 64-digit hex string into a 32-byte hash.
pub fn parse_hash(s: &str) -> Option<[u8; 32]> {
    let s = s.trim();
    if s.len() != 64 || !s.is_ascii() {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, b) in out.iter_mut().enumerate() {
        *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(out)
}

/// Check a worker's hello against the coordinator's expectation; `Err` carries a message that
/// names both sides.
pub fn check_hello(hello: &Hello, expected_hash: &[u8; 32]) -> Result<(), String> {
    check_peer(
        hello.protocol_version,
        Some(&hello.config_hash),
        expected_hash,
    )
}

/// The handshake rule of every transport: same protocol version and, when the worker brings a
/// config of its own (`Some`), the same evaluation identity (the model hash and the bits of one
/// evaluation: `hmas_model::evaluator::evaluation_identity`).
pub fn check_peer(
    protocol_version: u32,
    config_hash: Option<&[u8; 32]>,
    expected_hash: &[u8; 32],
) -> Result<(), String> {
    let mut problems = Vec::new();
    if protocol_version != PROTOCOL_VERSION {
        problems.push(format!(
            "protocol version mismatch: coordinator {PROTOCOL_VERSION}, worker {protocol_version}"
        ));
    }
    if let Some(h) = config_hash.filter(|h| *h != expected_hash) {
        problems.push(format!(
            "config hash mismatch: coordinator {}, worker {}",
            hex(expected_hash),
            hex(h)
        ));
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(problems.join("; "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hash_hex_roundtrip() {
        let h: [u8; 32] = core::array::from_fn(|i| u8::try_from(i * 7).unwrap());
        assert_eq!(parse_hash(&hex(&h)), Some(h));
        assert_eq!(parse_hash("zz"), None);
    }

    #[test]
    fn welcome_reason_truncates_on_char_boundary() {
        let long = "é".repeat(REASON_LEN);
        let w = Welcome::new(false, 1, [0; 32], 0, &long);
        assert!(!w.is_accepted());
        let r = w.reason_str();
        assert_eq!(r.len(), REASON_LEN);
        assert!(r.chars().all(|c| c == 'é'));
    }

    #[test]
    fn check_hello_names_both_sides() {
        let mut h = Hello::new([1; 32], 0);
        assert!(check_hello(&h, &[1; 32]).is_ok());
        h.protocol_version = PROTOCOL_VERSION + 1;
        let e = check_hello(&h, &[2; 32]).unwrap_err();
        assert!(e.contains(&format!(
            "coordinator {PROTOCOL_VERSION}, worker {}",
            PROTOCOL_VERSION + 1
        )));
        assert!(e.contains(&format!(
            "coordinator {}, worker {}",
            hex(&[2; 32]),
            hex(&[1; 32])
        )));
        assert!(e.len() < REASON_LEN, "fits the welcome: {}", e.len());
    }

    #[test]
    fn worker_lost_is_not_an_evaluator_status() {
        let evaluator_codes = [status::OK, status::CARE_FAILED, status::RESPONSE_FAILED];
        assert!(!evaluator_codes.contains(&status::WORKER_LOST));
        let o = Outcome::worker_lost(1, 2, 3);
        assert_eq!(
            (o.generation, o.index, o.status),
            (2, 3, status::WORKER_LOST)
        );
    }
}
