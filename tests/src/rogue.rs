//! A rogue NATS client for the tests: the text protocol spoken by hand over TCP (no client
//! library between the test and the wire), logged in with a worker account, so that it can do
//! what a buggy or hostile worker host could: register with made-up fields, flood, sniff,
//! and answer with wrong or forged results.

use hmas_proto::nats::{self, Register, Registered};
use hmas_proto::{Candidate, Outcome};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

/// A message received on a subscription.
#[derive(Debug)]
pub struct Msg {
    pub subject: String,
    pub reply: Option<String>,
    pub payload: Vec<u8>,
}

pub struct Rogue {
    reader: BufReader<TcpStream>,
    writer: TcpStream,
    next_sid: u32,
    pending: std::collections::VecDeque<Msg>,
    /// `-ERR` lines the server sent (permission violations, ...).
    pub errors: Vec<String>,
}

impl Rogue {
    /// Connects to `url` (`nats://host:port`) as `user`.
    pub fn connect(url: &str, user: &str, pass: &str) -> Self {
        let addr = url.trim_start_matches("nats://");
        let s = TcpStream::connect(addr).expect("rogue: connect");
        s.set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
        let mut r = Rogue {
            reader: BufReader::new(s.try_clone().unwrap()),
            writer: s,
            next_sid: 1,
            pending: std::collections::VecDeque::new(),
            errors: Vec::new(),
        };
        let info = r.line(Duration::from_secs(5)).expect("rogue: INFO");
        assert!(info.starts_with("INFO"), "{info}");
        let connect = serde_json::json!({
            "verbose": false, "pedantic": false, "user": user, "pass": pass,
            "name": "rogue", "lang": "raw", "version": "0", "protocol": 1,
        });
        r.send(format!("CONNECT {connect}\r\nPING\r\n").as_bytes());
        loop {
            let l = r.line(Duration::from_secs(5)).expect("rogue: PONG");
            if l == "PONG" {
                break;
            }
            assert!(!l.starts_with("-ERR"), "rogue login refused: {l}");
        }
        r
    }

    fn send(&mut self, b: &[u8]) {
        self.writer.write_all(b).expect("rogue: write");
    }

    /// One protocol line other than MSG (whose payload is read and queued), answering PINGs
    /// and collecting -ERRs on the way; `None` on timeout.
    fn line(&mut self, within: Duration) -> Option<String> {
        let t0 = Instant::now();
        let mut buf = Vec::new();
        loop {
            match self.reader.read_until(b'\n', &mut buf) {
                Ok(0) => return None,
                Ok(_) if buf.ends_with(b"\r\n") => {
                    let l = String::from_utf8_lossy(&buf).trim_end().to_string();
                    buf.clear();
                    if l == "PING" {
                        self.send(b"PONG\r\n");
                        continue;
                    }
                    if l.starts_with("MSG ") {
                        let m = self.payload_of(&l);
                        self.pending.push_back(m);
                        continue;
                    }
                    if l.starts_with("-ERR") {
                        self.errors.push(l.clone());
                    }
                    return Some(l);
                }
                Ok(_) => {}
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(e) => panic!("rogue: read: {e}"),
            }
            if t0.elapsed() > within {
                return None;
            }
        }
    }

    /// Reads the payload announced by a `MSG subject sid [reply] len` line.
    fn payload_of(&mut self, l: &str) -> Msg {
        let parts: Vec<&str> = l.split_whitespace().collect();
        let (subject, reply, len) = match parts.len() {
            4 => (parts[1], None, parts[3]),
            5 => (parts[1], Some(parts[3].to_string()), parts[4]),
            _ => panic!("rogue: bad MSG line {l}"),
        };
        let n: usize = len.parse().unwrap();
        let mut payload = vec![0u8; n + 2];
        let t1 = Instant::now();
        let mut got = 0;
        while got < payload.len() {
            match self.reader.read(&mut payload[got..]) {
                Ok(0) => panic!("rogue: connection closed"),
                Ok(k) => got += k,
                Err(_) if t1.elapsed() < Duration::from_secs(5) => {}
                Err(e) => panic!("rogue: payload: {e}"),
            }
        }
        payload.truncate(n);
        Msg {
            subject: subject.to_string(),
            reply,
            payload,
        }
    }

    pub fn subscribe(&mut self, subject: &str) -> u32 {
        let sid = self.next_sid;
        self.next_sid += 1;
        self.send(format!("SUB {subject} {sid}\r\n").as_bytes());
        sid
    }

    pub fn publish(&mut self, subject: &str, reply: Option<&str>, payload: &[u8]) {
        let head = match reply {
            Some(r) => format!("PUB {subject} {r} {}\r\n", payload.len()),
            None => format!("PUB {subject} {}\r\n", payload.len()),
        };
        let mut b = head.into_bytes();
        b.extend_from_slice(payload);
        b.extend_from_slice(b"\r\n");
        self.send(&b);
    }

    /// Round trip to the server: everything sent before is processed (errors arrive first).
    pub fn ping(&mut self) {
        self.send(b"PING\r\n");
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(5) {
            if let Some(l) = self.line(Duration::from_secs(5)) {
                if l == "PONG" {
                    return;
                }
            }
        }
        panic!("rogue: no PONG");
    }

    /// The next message within `within`.
    pub fn next_msg(&mut self, within: Duration) -> Option<Msg> {
        let t0 = Instant::now();
        loop {
            if let Some(m) = self.pending.pop_front() {
                return Some(m);
            }
            if t0.elapsed() >= within {
                return None;
            }
            let _ = self.line(within.saturating_sub(t0.elapsed()));
        }
    }

    /// A request: subscribe a private inbox of this user, publish, wait for the reply.
    pub fn request(&mut self, inbox_prefix: &str, subject: &str, payload: &[u8]) -> Option<Msg> {
        let inbox = format!("{inbox_prefix}.r{}", self.next_sid);
        self.subscribe(&inbox);
        self.publish(subject, Some(&inbox), payload);
        // Other messages that arrive meanwhile stay queued for `next_msg`.
        let t0 = Instant::now();
        let mut others = Vec::new();
        let mut found = None;
        while found.is_none() && t0.elapsed() < Duration::from_secs(5) {
            match self.next_msg(Duration::from_millis(200)) {
                Some(m) if m.subject == inbox => found = Some(m),
                Some(m) => others.push(m),
                None => {}
            }
        }
        for m in others.into_iter().rev() {
            self.pending.push_front(m);
        }
        found
    }

    /// A registration as `hmas worker` would send it, with the fields the test chooses.
    pub fn register(
        &mut self,
        inbox_prefix: &str,
        work_subject: &str,
        threads: u32,
    ) -> Option<Registered> {
        let reg = Register {
            protocol_version: hmas_proto::PROTOCOL_VERSION,
            config_hash: None,
            work_subject: work_subject.to_string(),
            threads,
            host: "rogue".into(),
            pid: 1,
        };
        let m = self.request(
            inbox_prefix,
            &nats::register_subject(nats::DEFAULT_SUBJECT),
            &nats::encode_json(&reg),
        )?;
        nats::decode_json(&m.payload, "registration reply").ok()
    }
}

impl Rogue {
    /// `n` registrations sent at once (work subjects `<base>.f<i>`), then their answers:
    /// (answers, accepted).
    pub fn register_flood(&mut self, inbox_prefix: &str, base: &str, n: usize) -> (usize, usize) {
        let inbox = format!("{inbox_prefix}.flood");
        self.subscribe(&format!("{inbox}.*"));
        for i in 0..n {
            let reg = Register {
                protocol_version: hmas_proto::PROTOCOL_VERSION,
                config_hash: None,
                work_subject: format!("{base}.f{i}"),
                threads: 1,
                host: "rogue".into(),
                pid: 1,
            };
            self.publish(
                &nats::register_subject(nats::DEFAULT_SUBJECT),
                Some(&format!("{inbox}.{i}")),
                &nats::encode_json(&reg),
            );
        }
        let (mut answers, mut accepted) = (0, 0);
        let t0 = Instant::now();
        while answers < n && t0.elapsed() < Duration::from_secs(20) {
            let Some(m) = self.next_msg(Duration::from_secs(1)) else {
                continue;
            };
            if !m.subject.starts_with(&inbox) {
                continue;
            }
            answers += 1;
            if nats::decode_json::<Registered>(&m.payload, "reply").is_ok_and(|r| r.accepted) {
                accepted += 1;
            }
        }
        (answers, accepted)
    }
}

/// A candidate of a work message.
pub fn candidate(m: &Msg) -> Option<Candidate> {
    nats::decode_candidate(&m.payload).ok()
}

/// An answer that claims `worker_id`, with `fitness` and otherwise zero values.
pub fn forged(c: &Candidate, worker_id: u32, generation: u32, fitness: f64) -> Vec<u8> {
    let mut o = Outcome::empty_for(c);
    o.generation = generation;
    o.worker_id = worker_id;
    o.fitness = fitness;
    o.h = fitness;
    o.feasible = 1;
    nats::encode_outcome(&o)
}
