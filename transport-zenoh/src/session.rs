//! How an endpoint joins the Zenoh network of a run: its options, the session's
//! configuration (peer mode, no multicast scouting, exactly the endpoints given) and its
//! opening.

use shared::transport::TransportError;
use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;
use zenoh::{Session, Wait};

/// How an endpoint joins the Zenoh network of a run. Processes of a run may differ in
/// these (but not in the layout).
#[derive(Clone, Debug)]
pub struct ZenohOptions {
    /// Endpoints to connect to (`tcp/HOST:PORT`, `tls/HOST:PORT`): the coordinator's.
    pub connect: Vec<String>,
    /// Endpoints to listen on (`tcp/127.0.0.1:0`: a free port of the loopback). Empty:
    /// listen nowhere (other endpoints reach this one over the links it opens).
    pub listen: Vec<String>,
    /// This endpoint's epoch: greater than the epoch of any earlier endpoint of the same
    /// peer in the run. `None`: the time now in nanoseconds since the Unix epoch.
    pub epoch: Option<u64>,
    /// How long a send waits for room in the receiver's inbox before failing with
    /// [`TransportError::ReceiverFull`].
    pub send_timeout: Duration,
    /// How long a send to a peer not seen yet waits for it to appear before failing with
    /// [`TransportError::NotConnected`] (its news travels over the network).
    pub connect_grace: Duration,
    /// How long opening waits for the connect endpoints.
    pub open_timeout: Duration,
    /// A link silent this long is taken for dropped (its peer's tokens vanish).
    pub lease: Duration,
    /// A Zenoh configuration file (JSON5) to start from: TLS certificates, buffer sizes.
    /// The mode, the endpoints and the scouting are set on top of it.
    pub config_file: Option<PathBuf>,
}

impl Default for ZenohOptions {
    fn default() -> Self {
        ZenohOptions {
            connect: Vec::new(),
            listen: Vec::new(),
            epoch: None,
            send_timeout: Duration::from_secs(1),
            connect_grace: Duration::from_secs(2),
            open_timeout: Duration::from_secs(10),
            lease: Duration::from_secs(3),
            config_file: None,
        }
    }
}

/// The time now in nanoseconds since the Unix epoch (an endpoint's default epoch).
pub fn epoch_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(1)
}

pub(crate) fn open_err(what: impl Into<String>, e: impl std::fmt::Display) -> TransportError {
    TransportError::Open {
        what: what.into(),
        source: e.to_string().into(),
    }
}

/// The Zenoh configuration of an endpoint: peer mode, no multicast scouting, gossip to
/// the next hop only (so every endpoint learns the listening endpoints of the others
/// from the one it connects to), exactly the endpoints given.
pub fn session_config(o: &ZenohOptions) -> Result<zenoh::Config, TransportError> {
    let mut c = match &o.config_file {
        Some(p) => zenoh::Config::from_file(p)
            .map_err(|e| open_err(format!("the Zenoh configuration {}", p.display()), e))?,
        None => zenoh::Config::default(),
    };
    let list = |v: &[String]| -> String {
        let quoted: Vec<String> = v.iter().map(|e| format!("{e:?}")).collect();
        format!("[{}]", quoted.join(","))
    };
    let lease = o.lease.as_millis().max(100);
    let settings = [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", list(&o.listen)),
        ("connect/endpoints", list(&o.connect)),
        (
            "connect/timeout_ms",
            o.open_timeout.as_millis().max(1).to_string(),
        ),
        ("connect/exit_on_failure", "true".into()),
        ("listen/exit_on_failure", "true".into()),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "true".into()),
        ("scouting/gossip/multihop", "false".into()),
        ("scouting/gossip/autoconnect", "[\"peer\"]".into()),
        ("transport/link/tx/lease", lease.to_string()),
        ("timestamping/enabled", "false".into()),
    ];
    for (k, v) in settings {
        c.insert_json5(k, &v)
            .map_err(|e| open_err(format!("the Zenoh setting {k} = {v}"), e))?;
    }
    Ok(c)
}

/// Opens a session with `o`'s settings.
pub fn open_session(o: &ZenohOptions) -> Result<Session, TransportError> {
    let cfg = session_config(o)?;
    zenoh::open(cfg).wait().map_err(|e| {
        open_err(
            format!(
                "a Zenoh session (connect {:?}, listen {:?})",
                o.connect, o.listen
            ),
            e,
        )
    })
}

pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// What the world's newest-state queryable answers before the world published a state.
pub(crate) const NO_STATE_YET: &str = "no state yet";
