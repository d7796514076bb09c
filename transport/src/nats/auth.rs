//! NATS connection settings: credentials, TLS, and what server errors mean.

use std::path::PathBuf;
use std::time::Duration;

/// How a process authenticates to the NATS server, shared by `hmas run` and `hmas worker`
/// (the CLI fills it from its flags and the environment).
///
/// Secrets come from the environment (never the command line, where `ps` shows them) or from
/// files. Connecting without any credential is refused unless `no_auth` is set (`--nats-no-auth`).
#[derive(Clone, Default)]
pub struct NatsAuth {
    /// NATS user name (with HMAS_NATS_PASSWORD).
    pub user: Option<String>,
    /// NATS password (environment only).
    pub password: Option<String>,
    /// NATS token (environment only).
    pub token: Option<String>,
    /// File holding an nkey seed (SU...).
    pub nkey_file: Option<PathBuf>,
    /// NATS credentials file (JWT + nkey seed, as written by `nsc`).
    pub creds_file: Option<PathBuf>,
    /// CA certificate (PEM) to verify the server; implies TLS.
    pub tls_ca: Option<PathBuf>,
    /// Client certificate (PEM) for mutual TLS, with --nats-tls-key.
    pub tls_cert: Option<PathBuf>,
    pub tls_key: Option<PathBuf>,
    /// Require TLS even without a CA file (system roots).
    pub require_tls: bool,
    /// Connect without credentials. Only for a NATS server that is itself closed to others.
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
                // Replies to this client's requests come under its own inbox prefix, which the
                // server's per-user permissions keep private (deploy/nats/nats-server.conf).
                o = o
                    .user_and_password(u.clone(), p.clone())
                    .custom_inbox_prefix(format!("_INBOX_{}", subject_token(u)));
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
    let lower = e.to_ascii_lowercase();
    // A denied publish concerns one message (e.g. a reply to a subject a client chose): it is
    // reported and the run goes on. A denied subscription is this process's own setup.
    if lower.contains("permissions violation") && lower.contains("publish") {
        Ok(format!(
            "the NATS server refused one message of this {role}: {e}"
        ))
    } else if lower.contains("permissions violation") {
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

/// A NATS user name as one subject token (letters, digits, `_`, `-`; anything else becomes
/// `_`): the user's branch of the work subjects and its inbox prefix `_INBOX_<token>`.
pub fn subject_token(user: &str) -> String {
    user.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Credentials in the URL (`nats://user:pass@host`) are refused rather than half-honoured: the
/// URL shows in `ps`, logs and messages, and one server list can carry several. The message
/// names the supported ways.
pub fn refuse_url_credentials(url: &str) -> Result<(), String> {
    let has = url.split(',').any(|u| {
        let rest = u.split_once("://").map_or(u, |(_, r)| r);
        rest.split_once('@')
            .is_some_and(|(cred, _)| !cred.contains('/'))
    });
    if has {
        Err(format!(
            "{}: credentials in the NATS URL are not used (a URL shows in `ps` and logs): give \
             the user with --nats-user (or HMAS_NATS_USER) and the password in \
             HMAS_NATS_PASSWORD, a token in HMAS_NATS_TOKEN, an nkey seed file (--nats-nkey) or \
             a credentials file (--nats-creds), and the URL without them",
            redact_url(url)
        ))
    } else {
        Ok(())
    }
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

    #[test]
    fn url_credentials_are_refused_with_the_supported_ways() {
        let e = refuse_url_credentials("nats://u:secret@h:4222").unwrap_err();
        assert!(
            !e.contains("secret") && e.contains("HMAS_NATS_PASSWORD"),
            "{e}"
        );
        assert!(refuse_url_credentials("nats://a:4222,nats://tok@b:4222").is_err());
        assert!(refuse_url_credentials("nats://h:4222,tls://k:4443").is_ok());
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
