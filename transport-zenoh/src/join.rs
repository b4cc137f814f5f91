//! Joining a run from another host: an agent that knows only the coordinator's endpoint,
//! the run's token and its module asks the coordinator's join service
//! (a Zenoh queryable on `srmr/join/*`; the agent asks `srmr/join/<run>`) and gets everything it needs back: the run's
//! configuration, the layout, its endpoint's epoch, and its module's policy and random
//! stream's state.
//!
//! Both messages begin with [`MAGIC`] and the swarm's protocol version, so that a
//! coordinator and an agent of different builds tell each other so in plain words
//! (the rest of the message is only read when the versions agree); a refusal is a plain
//! sentence, the same in every version.

use crate::{keys, open_session, ZenohOptions};
use serde::{Deserialize, Serialize};
use shared::messages::PROTOCOL_VERSION;
use std::sync::Arc;
use std::time::Duration;
use zenoh::query::Queryable;
use zenoh::{Session, Wait};

/// The first bytes of a join request and of its answer.
pub const MAGIC: &[u8; 8] = b"SRMRJOIN";

/// What a joining agent says.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct JoinRequest {
    /// The run it means to join (`None`: whichever run answers at the endpoint).
    pub run_id: Option<String>,
    /// The token the coordinator printed.
    pub token: String,
    /// The module it will run.
    pub module: u32,
    /// Its host's name (for the coordinator's log).
    pub host: String,
}

/// What the coordinator gives a joining agent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JoinOffer {
    pub run_id: String,
    /// Agents in the run's layout.
    pub agents: u32,
    /// Agents talk to each other (`Routes::Mesh`).
    pub mesh: bool,
    /// The run's configuration (`run.toml`).
    pub config: String,
    /// The epoch of the agent's endpoint (newer than any earlier agent of the module).
    pub epoch: u64,
    /// The module's policy (policy file bytes).
    pub policy: Vec<u8>,
    /// The module's random stream's state (`shared::rng::save_state`).
    pub rng: Vec<u8>,
    /// The endpoints to connect to (the coordinator's).
    pub connect: Vec<String>,
    /// The link lease of the run (ms).
    pub lease_ms: u64,
}

/// Why a join failed, on the agent's side.
#[derive(Debug, thiserror::Error)]
pub enum JoinError {
    #[error(transparent)]
    Open(#[from] shared::transport::TransportError),
    #[error("asking {endpoint} to join failed")]
    Ask {
        endpoint: String,
        #[source]
        source: zenoh::Error,
    },
    #[error("no coordinator answered at {endpoint} within {waited:?}{}", run_id.as_ref().map(|r| format!(" for run {r}")).unwrap_or_default())]
    NoAnswer {
        endpoint: String,
        run_id: Option<String>,
        waited: Duration,
    },
    #[error("the coordinator refused the join: {0}")]
    Refused(String),
    #[error("the coordinator speaks protocol version {theirs}, this agent {PROTOCOL_VERSION}: run agents of the coordinator's build")]
    Version { theirs: u16 },
    #[error("the coordinator's answer does not decode: {0}")]
    Garbled(String),
}

fn header(out: &mut Vec<u8>) {
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
}

/// The version of a join message, and what follows it.
fn split(b: &[u8]) -> Option<(u16, &[u8])> {
    let rest = b.strip_prefix(MAGIC.as_slice())?;
    if rest.len() < 2 {
        return None;
    }
    Some((u16::from_le_bytes([rest[0], rest[1]]), &rest[2..]))
}

fn bincode_cfg() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<{ 64 << 20 }>()
}

pub fn encode_request(r: &JoinRequest) -> Vec<u8> {
    let mut out = Vec::new();
    header(&mut out);
    // Encoding our own struct into a Vec cannot fail.
    out.extend(bincode::serde::encode_to_vec(r, bincode_cfg()).unwrap_or_default());
    out
}

/// Why the join service refuses a join; the agent gets it in words.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    #[error("an empty join request")]
    Empty,
    #[error("not a join request")]
    NotARequest,
    #[error("the agent speaks protocol version {theirs}, this coordinator {PROTOCOL_VERSION}: run agents of the coordinator's build")]
    Version { theirs: u16 },
    #[error("the join request does not decode: {0}")]
    Garbled(String),
    #[error("the join request has trailing bytes")]
    Trailing,
    #[error("{who} asked for run {asked}, this is run {run}")]
    OtherRun {
        who: String,
        asked: String,
        run: String,
    },
    #[error("{who}: wrong token")]
    WrongToken { who: String },
    /// The coordinator's own reason ([`Admit`]).
    #[error("{who}: {why}")]
    NotAdmitted { who: String, why: String },
    /// A refusal in words, as [`Admit`] gives it (and as a test sends one).
    #[error("{0}")]
    Said(String),
}

/// A request, or why it is refused.
pub fn decode_request(b: &[u8]) -> Result<JoinRequest, Refusal> {
    let (v, body) = split(b).ok_or(Refusal::NotARequest)?;
    if v != PROTOCOL_VERSION {
        return Err(Refusal::Version { theirs: v });
    }
    let (r, used) = bincode::serde::decode_from_slice(body, bincode_cfg())
        .map_err(|e| Refusal::Garbled(e.to_string()))?;
    if used != body.len() {
        return Err(Refusal::Trailing);
    }
    Ok(r)
}

pub fn encode_answer(a: &Result<JoinOffer, Refusal>) -> Vec<u8> {
    let mut out = Vec::new();
    header(&mut out);
    match a {
        Ok(offer) => {
            out.push(0);
            out.extend(bincode::serde::encode_to_vec(offer, bincode_cfg()).unwrap_or_default());
        }
        Err(why) => {
            out.push(1);
            out.extend_from_slice(why.to_string().as_bytes());
        }
    }
    out
}

pub fn decode_answer(b: &[u8]) -> Result<JoinOffer, JoinError> {
    let (v, rest) = split(b).ok_or_else(|| JoinError::Garbled("not a join answer".into()))?;
    // A refusal reads the same in every version (the coordinator refuses other versions).
    match rest.split_first() {
        Some((1, why)) => Err(JoinError::Refused(
            String::from_utf8_lossy(why).into_owned(),
        )),
        _ if v != PROTOCOL_VERSION => Err(JoinError::Version { theirs: v }),
        Some((0, body)) => {
            let (offer, used) = bincode::serde::decode_from_slice(body, bincode_cfg())
                .map_err(|e| JoinError::Garbled(e.to_string()))?;
            if used != body.len() {
                return Err(JoinError::Garbled("trailing bytes".into()));
            }
            Ok(offer)
        }
        _ => Err(JoinError::Garbled("no status".into())),
    }
}

/// Compares two tokens in time independent of where they differ.
pub fn same_token(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// A fresh token: 128 bits from the operating system's random source (never from the
/// run's seed), as 32 hex digits.
pub fn new_token() -> std::io::Result<String> {
    use std::io::Read;
    let mut b = [0u8; 16];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut b)?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}

/// The coordinator's join service: checks the version, the run id and the token, then
/// lets `admit` decide (is the module one that may join now?) and answer.
pub struct JoinService {
    _queryable: Queryable<()>,
}

/// Decides on a join whose version, run and token are right: the offer, or the reason
/// to refuse.
pub type Admit = dyn Fn(&JoinRequest) -> Result<JoinOffer, String> + Send + Sync;

impl JoinService {
    pub fn serve(
        session: &Session,
        run_id: &str,
        token: &str,
        admit: Arc<Admit>,
    ) -> Result<JoinService, shared::transport::TransportError> {
        let run = run_id.to_string();
        let token = token.to_string();
        let q = session
            // Every run id's key: a join for another run is refused in words, not unheard.
            .declare_queryable(keys::JOIN_ANY)
            .callback(move |query| {
                let answer = match query.payload().map(|p| p.to_bytes()) {
                    None => Err(Refusal::Empty),
                    Some(b) => decode_request(&b).and_then(|r| check(&r, &run, &token, &*admit)),
                };
                if let Err(why) = &answer {
                    tracing::warn!("refused a join: {why}");
                    eprintln!("coordinator: refused a join: {why}");
                }
                if let Err(e) = query
                    .reply(query.key_expr().clone(), encode_answer(&answer))
                    .wait()
                {
                    tracing::warn!(error = %e, "the answer to a join was not sent");
                }
            })
            .wait()
            .map_err(|e| shared::transport::TransportError::Open {
                what: "the join service".into(),
                source: e.to_string().into(),
            })?;
        Ok(JoinService { _queryable: q })
    }
}

fn check(r: &JoinRequest, run: &str, token: &str, admit: &Admit) -> Result<JoinOffer, Refusal> {
    let who = format!("module {} from host {}", r.module, r.host);
    if let Some(asked) = r.run_id.as_deref().filter(|a| *a != run) {
        return Err(Refusal::OtherRun {
            who,
            asked: asked.to_string(),
            run: run.to_string(),
        });
    }
    if !same_token(&r.token, token) {
        return Err(Refusal::WrongToken { who });
    }
    admit(r).map_err(|why| Refusal::NotAdmitted { who, why })
}

/// Asks the coordinator at `endpoint` to join (the run `req.run_id`, or whichever
/// answers there), waiting up to `patience` for the answer. `opts` are the session's
/// settings (its connect endpoints are set to `endpoint`).
pub fn join(
    endpoint: &str,
    req: &JoinRequest,
    opts: &ZenohOptions,
    patience: Duration,
) -> Result<JoinOffer, JoinError> {
    let o = ZenohOptions {
        connect: vec![endpoint.to_string()],
        listen: Vec::new(),
        ..opts.clone()
    };
    let session = open_session(&o)?;
    let key = match &req.run_id {
        Some(r) => keys::join(&keys::run_chunk(r)),
        None => keys::JOIN_ANY.to_string(),
    };
    let ask = |session: &Session| -> Result<Option<Vec<u8>>, JoinError> {
        let replies = session
            .get(&key)
            .payload(encode_request(req))
            .timeout(patience)
            .wait()
            .map_err(|source| JoinError::Ask {
                endpoint: endpoint.to_string(),
                source,
            })?;
        let Ok(reply) = replies.recv() else {
            return Ok(None);
        };
        Ok(reply
            .result()
            .ok()
            .map(|s| s.payload().to_bytes().into_owned()))
    };
    // The coordinator's queryable may not be known to the new session at once.
    let start = std::time::Instant::now();
    let answer = loop {
        if let Some(b) = ask(&session)? {
            break Ok(b);
        }
        if start.elapsed() >= patience {
            break Err(JoinError::NoAnswer {
                endpoint: endpoint.to_string(),
                run_id: req.run_id.clone(),
                waited: start.elapsed(),
            });
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    if let Err(e) = session.close().wait() {
        tracing::debug!(error = %e, "the join session did not close cleanly");
    }
    decode_answer(&answer?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn offer() -> JoinOffer {
        JoinOffer {
            run_id: "r".into(),
            agents: 6,
            mesh: false,
            config: "seed = 1".into(),
            epoch: 42,
            policy: vec![1, 2, 3],
            rng: vec![4; 16],
            connect: vec!["tcp/127.0.0.1:7447".into()],
            lease_ms: 3000,
        }
    }

    #[test]
    fn messages_round_trip_and_other_versions_are_named() {
        let r = JoinRequest {
            run_id: Some("r".into()),
            token: "t".into(),
            module: 4,
            host: "h".into(),
        };
        assert_eq!(decode_request(&encode_request(&r)), Ok(r.clone()));
        let mut other = encode_request(&r);
        other[8] = other[8].wrapping_add(1);
        let why = decode_request(&other).expect_err("another version");
        assert!(why.to_string().contains("protocol version"), "{why}");
        assert!(decode_request(b"GET / HTTP/1.1").is_err());
        assert_eq!(
            decode_answer(&encode_answer(&Ok(offer()))).ok(),
            Some(offer())
        );
        let refused = encode_answer(&Err(Refusal::Said("wrong token".into())));
        assert!(
            matches!(decode_answer(&refused), Err(JoinError::Refused(w)) if w == "wrong token")
        );
        let mut newer = encode_answer(&Ok(offer()));
        newer[8] = newer[8].wrapping_add(1);
        assert!(matches!(
            decode_answer(&newer),
            Err(JoinError::Version { .. })
        ));
    }

    #[test]
    fn tokens_are_random_and_compared_whole() {
        let a = new_token().expect("urandom");
        let b = new_token().expect("urandom");
        assert_eq!(a.len(), 32);
        assert_ne!(a, b);
        assert!(same_token(&a, &a.clone()));
        assert!(!same_token(&a, &b));
        assert!(!same_token(&a, &a[..31]));
    }

    #[test]
    fn the_service_checks_run_token_and_module() {
        let listen = ZenohOptions {
            listen: vec!["tcp/127.0.0.1:0".into()],
            ..ZenohOptions::default()
        };
        let s = open_session(&listen).expect("session");
        let at = s.info().locators().wait()[0].to_string();
        let admit: Arc<Admit> = Arc::new(|r: &JoinRequest| {
            if r.module == 4 {
                Ok(offer())
            } else {
                Err(format!("module {} is not remote", r.module))
            }
        });
        let _svc = JoinService::serve(&s, "r", "sesame", admit).expect("serve");
        let ask = |run: Option<&str>, token: &str, module| {
            let req = JoinRequest {
                run_id: run.map(str::to_string),
                token: token.into(),
                module,
                host: "test".into(),
            };
            join(&at, &req, &ZenohOptions::default(), Duration::from_secs(5))
        };
        assert_eq!(ask(Some("r"), "sesame", 4).expect("joins"), offer());
        assert_eq!(ask(None, "sesame", 4).expect("joins any run"), offer());
        let e = ask(Some("r"), "open", 4).expect_err("wrong token");
        assert!(e.to_string().contains("wrong token"), "{e}");
        let e = ask(Some("x"), "sesame", 4).expect_err("wrong run");
        assert!(
            e.to_string().contains("asked for run x, this is run r"),
            "{e}"
        );
        let e = ask(Some("r"), "sesame", 2).expect_err("not remote");
        assert!(e.to_string().contains("module 2 is not remote"), "{e}");
        let _ = s.close().wait();
    }
}
